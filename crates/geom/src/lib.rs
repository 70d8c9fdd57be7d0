//! Geometry of rightplace on plain arrays: normal baking of scans and database images, candidate
//! rendering by z-buffered point projection (InLoc's reference mode and the scan-graph merge), and
//! the image-scan graph. No files, no database, no caching live here.

pub mod graph;
pub mod normals;
pub mod prepared;
pub mod render;
pub mod render_config;
pub mod synthetic;

pub use graph::{
    DbView, Edge, OverlapCounts, ScanGraphConfig, build_edges, db_depth_map, nearest_scans, overlap_factor,
    scan_overlap, scan_overlap_counts, scan_overlap_counts_subsampled, subsampled_intrinsics,
};
pub use normals::{
    MAX_WINDOW, NormalsConfig, ScanWindow, WindowUnit, bake_image_normals, bake_scan_normals, bake_scan_normals_in,
};
pub use prepared::{Block, PointStorage, PreparedScan};
pub use render::{
    BackfaceCulling, MergeRule, NO_SOURCE, OcclusionTest, Projection, Render, RenderConfig, points_in_visible_blocks,
    render,
};

use rp_core::{Grid, Iso3};

/// Largest accepted deviation of a pose's quaternion norm from 1.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// What can go wrong in this crate; every bad input ends here, never in a panic.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeomError {
    #[error("invalid intrinsics: {0}")]
    Intrinsics(#[from] rp_core::camera::IntrinsicsError),
    #[error("pose has a non-finite entry")]
    NonFinitePose,
    #[error("pose rotation is not a rotation (quaternion norm {norm})")]
    NotRotation { norm: f64 },
    #[error("scan has no valid point")]
    EmptyScan,
    #[error("{what}: expected {expected}, got {got}")]
    Shape { what: &'static str, expected: String, got: String },
    #[error("too many points: {0} do not fit 32-bit point ids")]
    TooManyPoints(usize),
    #[error("too many scans in one render: {0} (at most 65535)")]
    TooManyScans(usize),
    #[error("no scans to render")]
    NoScans,
    #[error("bad configuration: {0}")]
    BadConfig(String),
    #[error("scan centre {0} is not finite")]
    BadScanCenter(usize),
}

/// Checks that a pose is finite and its rotation is a unit quaternion.
pub fn check_pose(pose: &Iso3) -> Result<(), GeomError> {
    let q = pose.rotation.quaternion();
    if q.coords.iter().chain(pose.translation.vector.iter()).any(|v| !v.is_finite()) {
        return Err(GeomError::NonFinitePose);
    }
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(GeomError::NotRotation { norm });
    }
    Ok(())
}

/// Checks that a grid has three channels (an xyz or normal map).
pub(crate) fn xyz_channels(g: &Grid<f32>, what: &'static str) -> Result<(), GeomError> {
    if g.channels != 3 || g.data.len() != g.width * g.height * 3 {
        return Err(GeomError::Shape {
            what,
            expected: format!("{}x{}x3", g.height, g.width),
            got: format!("{}x{}x{} ({} values)", g.height, g.width, g.channels, g.data.len()),
        });
    }
    Ok(())
}
