//! How candidates are rendered: the options of [`crate::render`] (projection precision, merge
//! rule, back-face culling, the occlusion test), read from `[render]`, shared with the prepared
//! scans ([`crate::prepared`]), which are laid out for them.

use serde::{Deserialize, Serialize};

use crate::GeomError;

/// When points whose normal faces away from the camera are dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackfaceCulling {
    /// Never (InLoc's single-scan rendering).
    Never,
    /// Only when more than one scan is rendered together (the scan-graph merge).
    MultiScan,
    /// Always.
    Always,
}

/// When the merge's occlusion test runs (see [`RenderConfig::occlusion`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OcclusionTest {
    /// Never: one pixel per point, nearest wins, holes let farther points through (InLoc).
    Never,
    /// Only when more than one scan is rendered together (the scan-graph merge).
    MultiScan,
    /// Always.
    Always,
}

/// Which scan's point a merged render shows where several scans see the same surface (see
/// [`RenderConfig::merge`]). Every rule shows the same front surface, the nearest point that
/// survives back-face culling and the occlusion test; they differ only in whose point of that
/// surface a pixel takes: the scans whose own nearest point at the pixel lies within
/// `merge_margin_m + merge_margin_rel · d` of the front depth `d` all see it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MergeRule {
    /// The nearest point of any scan, whichever scan it comes from: where two scans sample one
    /// surface, range noise decides pixel by pixel, so their points interleave.
    Nearest,
    /// The candidate's own scan (the first one rendered) wherever it sees the front surface; other
    /// scans fill its holes and show surfaces in front of it by more than the margin.
    OwnFirst,
    /// The scan that sees the front surface best: the largest sampling density `cos θ / ρ²` (θ the
    /// angle between the point's normal and its direction to the scan's scanner, ρ its distance
    /// from it; a point without normal counts as seen edge-on); equal densities go to the earlier
    /// scan (the own scan first).
    BestView,
}

impl OcclusionTest {
    /// Whether the test (or the step using this setting) runs for a render of `scans` scans.
    pub fn applies(self, scans: usize) -> bool {
        match self {
            OcclusionTest::Never => false,
            OcclusionTest::MultiScan => scans > 1,
            OcclusionTest::Always => true,
        }
    }
}

/// The arithmetic of the projection pass (see [`RenderConfig::projection`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Projection {
    /// `f32` throughout, from the prepared world-frame `f32` points: camera z, x, y, then
    /// `u = fx·x·(1/z) + cx + ½`; kept for `0 < u < width` (alike for v); on equal depth the lower
    /// scan index, then the earlier point, wins.
    F32,
    /// InLoc's reference arithmetic in `f64`: the world point from the scan-frame `f32`
    /// coordinates and `world_from_scan`, then the homogeneous pixel `(K·[R t])·[X; 1]` with the
    /// camera matrix multiplied out first and continuous pixel coordinates (`K`'s centre at
    /// `cx + ½`), `u = h₀/h₂`, `v = h₁/h₂`; kept for `0 ≤ u < width`, `0 ≤ v < height`; pixel
    /// `(⌊v⌋, ⌊u⌋)`; on equal depth the later point (later scan, then later in storage order) wins.
    /// Scans must be prepared with this mode (they then keep their scan-frame coordinates).
    F64,
}

/// How candidates are rendered and scans prepared.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Side of the square scanner-grid blocks that are culled as a whole.
    pub block_size_cells: usize,
    /// Points must lie strictly in front of this camera depth (InLoc: z > 0).
    pub min_depth_m: f64,
    /// Points deeper than this are dropped; `None` = no limit (InLoc).
    pub max_depth_m: Option<f64>,
    pub backface_culling: BackfaceCulling,
    /// A point is dropped as back-facing when the angle between its normal and the direction to the
    /// camera exceeds this.
    pub max_backface_angle_deg: f64,
    /// Under back-face culling, keep points that have no normal.
    pub keep_points_without_normal: bool,
    /// Occlusion test of the merge. One pixel per point leaves holes between the points of a
    /// surface when the scan is sparser than the image; merged with other scans, surfaces behind it
    /// (another room through a wall) show through those holes. The test splats every point as a
    /// small disc of its surface (its plane, sized by its sampling spacing) into an occluder depth
    /// buffer and drops winners deeper than it: holes stay holes instead of showing hidden scans.
    pub occlusion: OcclusionTest,
    /// Radius of a point's splat disc, in units of its sampling spacing (≥ 1/√2 leaves no gaps
    /// between the discs of a regular grid of samples).
    pub occlusion_splat_radius: f64,
    /// Largest splat half-width, pixels (points very near the camera).
    pub occlusion_max_splat_px: usize,
    /// A winner is hidden when deeper than the occluder depth `d` by more than
    /// `occlusion_tolerance_m + occlusion_tolerance_rel · d`.
    pub occlusion_tolerance_m: f64,
    pub occlusion_tolerance_rel: f64,
    /// Arithmetic of the projection pass: [`Projection::F64`] reproduces InLoc's single-scan
    /// rendering pixel for pixel (up to the order of points within exact depth ties).
    pub projection: Projection,
    /// Whose point a merged render shows where several scans see the front surface.
    pub merge: MergeRule,
    /// Hole filling: a pixel no surviving point landed in takes the nearest surface splat that
    /// covers it (the occlusion pass's discs, see [`RenderConfig::occlusion`]): its depth along
    /// the pixel's ray and that point's colour, normal and label. One pixel per point leaves a
    /// speckle of holes where a scan is sparser than the image (a neighbouring scan far away or
    /// at a grazing angle); DensePV masks the photo with the render's holes, so a speckled render
    /// shares the speckle's structure with the masked photo whatever the content.
    pub fill_holes: OcclusionTest,
    /// A scan sees the front surface at depth `d` where its nearest point lies within
    /// `merge_margin_m + merge_margin_rel · d` behind it.
    pub merge_margin_m: f64,
    pub merge_margin_rel: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            block_size_cells: 32,
            min_depth_m: 0.0,
            max_depth_m: None,
            backface_culling: BackfaceCulling::MultiScan,
            max_backface_angle_deg: 90.0,
            keep_points_without_normal: true,
            occlusion: OcclusionTest::MultiScan,
            occlusion_splat_radius: 0.75,
            occlusion_max_splat_px: 16,
            occlusion_tolerance_m: 0.05,
            occlusion_tolerance_rel: 0.03,
            projection: Projection::F64,
            merge: MergeRule::Nearest,
            fill_holes: OcclusionTest::Never,
            merge_margin_m: 0.05,
            merge_margin_rel: 0.03,
        }
    }
}

impl RenderConfig {
    /// Checks that the numbers make sense.
    pub fn validate(&self) -> Result<(), GeomError> {
        let bad = |m: &str| Err(GeomError::BadConfig(format!("render: {m}")));
        if self.block_size_cells == 0 || self.block_size_cells > u16::MAX as usize {
            return bad("block_size_cells must be in 1..=65535");
        }
        if !(self.min_depth_m.is_finite() && self.min_depth_m >= 0.0) {
            return bad("min_depth_m must be finite and non-negative");
        }
        if let Some(m) = self.max_depth_m
            && (m.is_nan() || m <= self.min_depth_m)
        {
            return bad("max_depth_m must exceed min_depth_m");
        }
        if !(self.max_backface_angle_deg.is_finite() && (0.0..=180.0).contains(&self.max_backface_angle_deg)) {
            return bad("max_backface_angle_deg must be in [0, 180]");
        }
        if !(self.occlusion_splat_radius.is_finite() && self.occlusion_splat_radius >= 0.0) {
            return bad("occlusion_splat_radius must be finite and non-negative");
        }
        if self.occlusion_max_splat_px > 256 {
            return bad("occlusion_max_splat_px must be at most 256");
        }
        if !(self.occlusion_tolerance_m.is_finite()
            && self.occlusion_tolerance_m >= 0.0
            && self.occlusion_tolerance_rel.is_finite()
            && self.occlusion_tolerance_rel >= 0.0)
        {
            return bad("occlusion tolerances must be finite and non-negative");
        }
        if !(self.merge_margin_m.is_finite()
            && self.merge_margin_m >= 0.0
            && self.merge_margin_rel.is_finite()
            && self.merge_margin_rel >= 0.0)
        {
            return bad("merge margins must be finite and non-negative");
        }
        Ok(())
    }
}
