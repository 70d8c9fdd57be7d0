//! `SynthConfig`: the seed and every size, noise level and probability of the generator, plus the
//! `tiny` / `demo` / `inloc` presets from `presets.toml`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The preset tables, each a complete `SynthConfig`.
pub const PRESETS_TOML: &str = include_str!("../presets.toml");

/// Everything the generator needs; the same config and seed give byte-identical output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthConfig {
    pub seed: u64,
    pub building: BuildingConfig,
    pub scans: ScanConfig,
    pub cutouts: CutoutConfig,
    pub queries: QueryConfig,
    pub changes: ChangeConfig,
    pub lighting: LightingConfig,
    pub semantics: SemanticsConfig,
    pub normals: NormalsConfig,
    pub candidates: CandidateConfig,
}

/// Layout of the building.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildingConfig {
    /// Floor names, in order; the first is the training floor, the others the test floors.
    pub floors: Vec<String>,
    /// Rooms per floor, alternating north and south of the corridor.
    pub rooms_per_floor: usize,
    /// Number of distinct room templates (1..=3); rooms reuse them, making look-alikes.
    pub templates: usize,
    pub corridor_width_m: f64,
    pub room_depth_m: f64,
    pub ceiling_height_m: f64,
    /// Vertical distance between floors.
    pub floor_separation_m: f64,
    pub wall_thickness_m: f64,
    /// Amplitude of the faint albedo noise on walls, floors and ceilings.
    pub wall_noise: f64,
    /// Probability that a look-alike room differs in the colour of each recolourable object.
    pub recolour_probability: f64,
}

/// Panoramic RGB-D scans.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanConfig {
    pub rows: usize,
    pub cols: usize,
    /// Scans per room (1..=3, at template positions).
    pub per_room: usize,
    /// Distance between corridor scans.
    pub corridor_spacing_m: f64,
    pub height_m: f64,
    /// Returns beyond this range are NaN.
    pub max_range_m: f64,
    /// Standard deviation of the range noise.
    pub range_noise_m: f64,
    /// Fraction of scans whose stored `world_from_scan` is wrong.
    pub misregistered_fraction: f64,
    pub misregistration_m: f64,
    pub misregistration_deg: f64,
    /// How the dataset stores a scan's points: `xyz` (three `f32` per cell) or `range_mm` (a
    /// 16-bit range image on the scanner grid, millimetres; see `storage`).
    pub storage: ScanStorage,
}

/// How a scan's points are stored on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScanStorage {
    /// `scans/<scan>.xyz.npy`: `f32` rows × cols × 3 (12 bytes per cell).
    Xyz,
    /// `scans/<scan>.range.png`: 16-bit range in millimetres on the equirectangular grid.
    RangeMm,
}

/// How a cut-out's points are stored on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CutoutXyzStorage {
    /// `db/<image>.xyz.npy`: `f32` H × W × 3.
    Stored,
    /// Not stored: the reader resamples them from the scan (`storage::resample_cutout_xyz`).
    FromScan,
}

/// Perspective database cut-outs (InLoc: 12 yaws × 3 pitches per scan).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CutoutConfig {
    pub width: usize,
    pub height: usize,
    pub hfov_deg: f64,
    pub yaws: usize,
    pub pitches_deg: Vec<f64>,
    /// `stored` (an xyz file per cut-out) or `from_scan` (none: resampled from the scan).
    pub xyz_storage: CutoutXyzStorage,
}

/// Query photos.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueryConfig {
    pub test: usize,
    pub train: usize,
    pub width: usize,
    pub height: usize,
    pub camera_height_m: [f64; 2],
    pub pitch_sigma_deg: f64,
    pub roll_sigma_deg: f64,
    /// Fraction of queries taken in corridors rather than rooms.
    pub corridor_fraction: f64,
    /// Reject views whose mean depth is smaller.
    pub min_mean_depth_m: f64,
    /// Reject views of which a smaller fraction of pixels is seen by some scan.
    pub min_scan_coverage: f64,
    /// Pose attempts per query before giving up.
    pub max_attempts: usize,
    /// Keep-out distance of the camera from walls and furniture.
    pub clearance_m: f64,
    pub blur_sigma_px: f64,
    /// Standard deviation of the pixel noise, in 8-bit levels.
    pub noise_sigma: f64,
    /// Sample grid (columns × rows) for coverage, overlap and hole statistics.
    pub sample_grid: [usize; 2],
    /// The full-resolution photo is `full_resolution_factor ×` the working size (each rendered
    /// pixel replicated), and the query's working image is `imresize(photo, 1/factor)`, as InLoc
    /// reads a full-resolution photo and shrinks it by 1/8; 1: no full-resolution photo.
    pub full_resolution_factor: usize,
}

/// What differs in the building between scan time and query time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChangeConfig {
    pub moved_probability: f64,
    pub moved_distance_m: [f64; 2],
    pub vanished_probability: f64,
    /// New transient objects (boxes, plants, chairs, bins) per zone.
    pub appeared_per_zone: [usize; 2],
    pub people_per_zone: [usize; 2],
    pub poster_replaced_probability: f64,
}

/// Lighting and camera response at scan time and query time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightingConfig {
    pub ambient: f64,
    pub lamp_power: f64,
    /// Distance at which a lamp's irradiance halves.
    pub lamp_falloff_m: f64,
    pub scan_gain: f64,
    pub scan_gamma: f64,
    /// Global gain of all lamps at query time.
    pub query_lamp_gain: f64,
    /// Probability that one lamp of a zone is off at query time.
    pub light_off_probability: f64,
    /// Per-query camera exposure gain range.
    pub query_exposure: [f64; 2],
    pub query_gamma: [f64; 2],
    /// Per-query colour temperature shift range (−1 = cold/blue, +1 = warm/orange).
    pub query_colour_temperature: [f64; 2],
    /// Strength of a unit colour temperature shift on the red and blue channels.
    pub colour_temperature_strength: f64,
}

/// Simulated segmentation network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemanticsConfig {
    /// Amplitude of the smooth wobble of class boundaries, pixels.
    pub boundary_wobble_px: f64,
    /// Period of that wobble, pixels.
    pub wobble_period_px: f64,
    /// Probability that an object's class is confused with a similar class.
    pub confusion_probability: f64,
    /// Objects smaller than this many pixels may be missed.
    pub small_object_px: usize,
    pub miss_small_probability: f64,
}

/// Simulated normal network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalsConfig {
    pub smooth_radius_px: usize,
    /// Size of the per-image rotation bias.
    pub bias_deg: f64,
    pub noise_sigma: f64,
}

/// Simulated localiser output (see the crate README).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CandidateConfig {
    pub per_query: usize,
    /// Largest number of right-place candidates.
    pub right_place_max: usize,
    /// Largest number of look-alike candidates.
    pub lookalike_max: usize,
    /// A database image whose overlap with the query is at least this is a "true" image.
    pub min_overlap: f64,
    /// Right-place position errors are log-uniform in this range.
    pub position_error_m: [f64; 2],
    /// Right-place orientation errors are log-uniform in this range.
    pub orientation_error_deg: [f64; 2],
    /// Inliers of a perfect match.
    pub inlier_scale: f64,
    /// Position error at which right-place inliers fall by a factor e.
    pub inlier_error_scale_m: f64,
    /// Log-normal noise on every score.
    pub score_log_sigma: f64,
    /// Similarity of a look-alike database image relative to the true one, uniform range.
    pub lookalike_similarity: [f64; 2],
    /// Similarity of an unrelated database image, uniform range.
    pub unrelated_similarity: [f64; 2],
    /// Extra pose noise of look-alike and unrelated candidates.
    pub wrong_pose_noise_m: f64,
    /// Probability that a candidate's pose failed (written as NaN).
    pub failure_probability: f64,
}

/// A preset name that `presets.toml` does not define, or a config that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("unknown synth preset {0:?} (known: tiny, demo, inloc)")]
    UnknownPreset(String),
    #[error("presets.toml does not parse: {0}")]
    Presets(#[from] toml::de::Error),
    #[error("invalid synth config: {0}")]
    Invalid(String),
}

impl SynthConfig {
    /// A preset from `presets.toml` by name.
    pub fn preset(name: &str) -> Result<SynthConfig, ConfigError> {
        let mut all: BTreeMap<String, SynthConfig> = toml::from_str(PRESETS_TOML)?;
        all.remove(name).ok_or_else(|| ConfigError::UnknownPreset(name.to_string()))
    }

    /// Checks the numbers the generator relies on.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: &str| Err(ConfigError::Invalid(m.to_string()));
        let b = &self.building;
        if b.floors.len() < 2 {
            return bad("building.floors needs at least two floors (train and test)");
        }
        if b.rooms_per_floor == 0 || !(1..=3).contains(&b.templates) {
            return bad("building.rooms_per_floor must be > 0 and building.templates in 1..=3");
        }
        if !(1..=3).contains(&self.scans.per_room) {
            return bad("scans.per_room must be in 1..=3");
        }
        if self.scans.rows < 2 || self.scans.cols < 4 {
            return bad("scans.rows >= 2 and scans.cols >= 4");
        }
        let c = &self.cutouts;
        if c.width == 0 || c.height == 0 || c.yaws == 0 || c.pitches_deg.is_empty() {
            return bad("cutouts need a size, yaws and pitches");
        }
        if !(c.hfov_deg > 1.0 && c.hfov_deg < 170.0) {
            return bad("cutouts.hfov_deg must be in (1, 170)");
        }
        let q = &self.queries;
        if q.width == 0 || q.height == 0 || q.sample_grid[0] == 0 || q.sample_grid[1] == 0 || q.max_attempts == 0 {
            return bad("queries need a size, a sample grid and attempts");
        }
        if q.full_resolution_factor == 0 {
            return bad("queries.full_resolution_factor must be at least 1");
        }
        let k = &self.candidates;
        if k.per_query == 0 || k.position_error_m[0] <= 0.0 || k.orientation_error_deg[0] <= 0.0 {
            return bad("candidates.per_query > 0 and positive error ranges");
        }
        for (name, p) in [
            ("scans.misregistered_fraction", self.scans.misregistered_fraction),
            ("changes.moved_probability", self.changes.moved_probability),
            ("changes.vanished_probability", self.changes.vanished_probability),
            ("changes.poster_replaced_probability", self.changes.poster_replaced_probability),
            ("lighting.light_off_probability", self.lighting.light_off_probability),
            ("queries.corridor_fraction", q.corridor_fraction),
            ("candidates.failure_probability", k.failure_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(ConfigError::Invalid(format!("{name} must be a probability, got {p}")));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_validate() {
        for name in ["tiny", "demo", "inloc"] {
            let cfg = SynthConfig::preset(name).unwrap();
            cfg.validate().unwrap();
        }
        assert!(matches!(SynthConfig::preset("huge"), Err(ConfigError::UnknownPreset(_))));
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let mut text = String::from("[tiny]\nbogus = 1\n");
        text.push_str(PRESETS_TOML.split("[tiny]").nth(1).unwrap().split("\n[demo]").next().unwrap());
        let parsed: Result<BTreeMap<String, SynthConfig>, _> = toml::from_str(&text);
        assert!(parsed.is_err());
    }
}
