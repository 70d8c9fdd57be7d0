//! The records of a localisation dataset as the stages see them, independent of where they came
//! from (the built-in generator, the native on-disk format or the InLoc layout).

use crate::{Grid, Intrinsics, Iso3};

/// What a scan's grid is: how its rows and columns were captured.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ScanProjection {
    /// A panorama from a terrestrial scanner (InLoc's scans, the built-in building): rows are
    /// elevations, columns azimuths over the full turn, so the first and last columns are
    /// neighbours.
    #[default]
    Panoramic,
    /// A perspective depth frame (an RGB-D camera): grid point (row r, column c) is pixel
    /// (u = c, v = r) of a pinhole camera with these intrinsics (`width = cols`,
    /// `height = rows`), back-projected with its depth; the scan frame is that camera's frame
    /// (x right, y down, z forward) and the columns do not wrap.
    Perspective { intrinsics: Intrinsics },
}

impl ScanProjection {
    /// Whether the first and last grid columns are neighbours (panoramas only).
    pub fn wraps_columns(&self) -> bool {
        matches!(self, ScanProjection::Panoramic)
    }

    pub fn is_panoramic(&self) -> bool {
        matches!(self, ScanProjection::Panoramic)
    }

    /// The depth camera of a perspective scan.
    pub fn intrinsics(&self) -> Option<&Intrinsics> {
        match self {
            ScanProjection::Panoramic => None,
            ScanProjection::Perspective { intrinsics } => Some(intrinsics),
        }
    }

    /// Checks that a perspective camera is usable and has the grid's size (`rows × cols`).
    pub fn check_grid(&self, rows: usize, cols: usize) -> Result<(), String> {
        let Some(k) = self.intrinsics() else { return Ok(()) };
        k.validate().map_err(|e| format!("perspective scan camera: {e}"))?;
        if (k.width, k.height) != (cols, rows) {
            return Err(format!(
                "perspective scan camera is {}x{} but the grid is {cols}x{rows} (cols x rows)",
                k.width, k.height
            ));
        }
        Ok(())
    }
}

/// An RGB-D scan in scanner (grid) order: `rows × cols` points in the scan frame, from a
/// panoramic scanner or a perspective depth camera (`projection`).
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    /// Unique name, e.g. `DUC1_024`.
    pub name: String,
    /// Floor (building level) the scan belongs to, e.g. `DUC1`.
    pub floor: String,
    /// Scan frame → world frame (InLoc's `P_after`).
    pub world_from_scan: Iso3,
    /// `rows × cols × 3` point coordinates in the scan frame, metres; NaN where the scanner got
    /// no return.
    pub xyz: Grid<f32>,
    /// `rows × cols × 3` colour at scan time.
    pub rgb: Grid<u8>,
    /// Panorama or perspective depth frame.
    pub projection: ScanProjection,
}

impl Scan {
    /// Number of points with a finite position.
    pub fn valid_points(&self) -> usize {
        self.xyz.data.chunks_exact(3).filter(|p| p[0].is_finite() && p[1].is_finite() && p[2].is_finite()).count()
    }
}

/// A perspective database image cut out of a scan, with per-pixel 3D points.
#[derive(Clone, Debug, PartialEq)]
pub struct DbImage {
    /// Unique name, e.g. `DUC1_024_yaw030_pitch000`.
    pub name: String,
    /// Name of the scan it was cut out of.
    pub scan: String,
    pub intrinsics: Intrinsics,
    pub camera_from_world: Iso3,
    pub rgb: Grid<u8>,
    /// `height × width × 3` points in the *scan* frame (as InLoc's `XYZcut`), NaN = no point.
    pub xyz: Grid<f32>,
    /// ADE20K labels (0..=150) predicted for this image, if a segmentation was run.
    pub labels: Option<Grid<u16>>,
}

/// Which arrays of a database image a reader loads (a stage that needs only the points or only
/// the labels skips decoding the rest; what is not loaded is an empty grid, or `None` labels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DbParts {
    pub rgb: bool,
    pub xyz: bool,
    pub labels: bool,
}

impl DbParts {
    /// Everything.
    pub const ALL: DbParts = DbParts { rgb: true, xyz: true, labels: true };
}

/// Which query set a query belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    /// Used to train TrainPV (the paper's DUC1 training sequences).
    Train,
    /// Held out for evaluation (the paper's query set).
    Test,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }

    pub fn parse(s: &str) -> Option<Split> {
        match s {
            "train" => Some(Split::Train),
            "test" => Some(Split::Test),
            _ => None,
        }
    }
}

/// A query photo with what a segmentation and a normal network predicted for it.
#[derive(Clone, Debug, PartialEq)]
pub struct Query {
    pub name: String,
    pub split: Split,
    pub intrinsics: Intrinsics,
    pub rgb: Grid<u8>,
    /// Reference pose, when known (always for the built-in dataset).
    pub gt_camera_from_world: Option<Iso3>,
    /// Predicted ADE20K labels (0..=150), same size as `rgb`.
    pub labels: Option<Grid<u16>>,
    /// Predicted unit normals in the camera frame, `height × width × 3`; zero vector = no prediction.
    pub normals: Option<Grid<f32>>,
}

/// One pose a localiser proposed for a query, from one retrieved database image.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub query: String,
    /// 0-based rank in the localiser's own order.
    pub rank: usize,
    pub db_image: String,
    /// `None` where the localiser failed (InLoc writes NaN poses); such candidates are skipped.
    pub camera_from_world: Option<Iso3>,
    /// The localiser's score (DensePE: number of inliers).
    pub score: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_json_is_tagged_and_checks_the_grid() {
        let k = Intrinsics::centered(64, 48, 50.0);
        let p = ScanProjection::Perspective { intrinsics: k };
        let text = serde_json::to_string(&p).unwrap();
        assert!(text.starts_with(r#"{"kind":"perspective","intrinsics":{"width":64"#), "{text}");
        assert_eq!(serde_json::from_str::<ScanProjection>(&text).unwrap(), p);
        assert_eq!(
            serde_json::from_str::<ScanProjection>(r#"{"kind":"panoramic"}"#).unwrap(),
            ScanProjection::Panoramic
        );
        assert!(serde_json::from_str::<ScanProjection>(r#"{"kind":"fisheye"}"#).is_err());
        assert!(p.check_grid(48, 64).is_ok());
        assert!(p.check_grid(64, 48).unwrap_err().contains("64x48"));
        assert!(!p.wraps_columns() && ScanProjection::Panoramic.wraps_columns());
        assert!(ScanProjection::Panoramic.check_grid(1, 1).is_ok());
    }
}
