//! `dataset.json`: the manifest of a native dataset (format name, version, entities, file paths).

use rp_core::dataset::ScanProjection;
use rp_core::{Intrinsics, Iso3};
use serde::{Deserialize, Serialize};

pub const FORMAT_NAME: &str = "rightplace-native";
/// Version 2 added `rgb_scale` (a query's `rgb` may be its full-resolution photo); version 3 the
/// compact forms (a scan's `range` image instead of `xyz`; a cut-out without `xyz`, resampled from
/// its scan). A writer writes version 3 only when it uses a compact form, else version 2, so
/// datasets without them are byte-identical to before; versions 1 and 2 are still read.
pub const FORMAT_VERSION: u32 = 2;
/// The version a manifest using the compact forms declares.
pub const COMPACT_FORMAT_VERSION: u32 = 3;
/// Versions [`crate::NativeDataset::open`] reads.
pub const READABLE_VERSIONS: [u32; 3] = [1, 2, 3];
pub const MANIFEST_FILE: &str = "dataset.json";
pub const CANDIDATES_FILE: &str = "candidates.txt";

/// A pose as a unit quaternion `(w, x, y, z)` and a translation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseJson {
    pub q_wxyz: [f64; 4],
    pub t: [f64; 3],
}

impl PoseJson {
    pub fn from_iso(p: &Iso3) -> Self {
        let (q_wxyz, t) = rp_core::pose::qt_from_iso(p);
        PoseJson { q_wxyz, t }
    }

    pub fn to_iso(&self) -> Result<Iso3, rp_core::PoseError> {
        rp_core::pose::iso_from_qt(self.q_wxyz, self.t)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanEntry {
    pub name: String,
    pub floor: String,
    pub rows: usize,
    pub cols: usize,
    pub world_from_scan: PoseJson,
    /// `f32` rows × cols × 3 points (`.npy`); exactly one of `xyz` and `range`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub xyz: Option<String>,
    /// 16-bit range image in millimetres on the equirectangular grid (`.png`, 0 = no return;
    /// version 3, panoramic scans only): points = `rp_synth::storage::range_mm_to_xyz`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<String>,
    pub rgb: String,
    /// `{"kind": "perspective", "intrinsics": {...}}` for a depth frame; absent = panoramic
    /// (and not written for panoramas, so older manifests and outputs stay as they were).
    #[serde(default, skip_serializing_if = "ScanProjection::is_panoramic")]
    pub projection: ScanProjection,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DbImageEntry {
    pub name: String,
    pub scan: String,
    pub intrinsics: Intrinsics,
    pub camera_from_world: PoseJson,
    pub rgb: String,
    /// The cut-out's points (`.npy`); absent or null (version 3) = resampled from its panoramic
    /// scan, pixel by pixel the cell nearest its viewing ray (`rp_synth::storage`).
    #[serde(default)]
    pub xyz: Option<String>,
    pub labels: Option<String>,
}

impl ScanEntry {
    /// The file holding the scan's points (its `xyz` or its `range`).
    pub fn points_file(&self) -> &str {
        self.xyz.as_deref().or(self.range.as_deref()).unwrap_or_default()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueryEntry {
    pub name: String,
    pub split: String,
    pub intrinsics: Intrinsics,
    pub camera_from_world: Option<PoseJson>,
    /// The photo; with `rgb_scale`, a full-resolution photo whose `imresize(·, rgb_scale)`
    /// (rp_synth::imresize) is the working image of `intrinsics`' size.
    pub rgb: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rgb_scale: Option<f64>,
    pub labels: Option<String>,
    pub normals: Option<String>,
}

/// The whole manifest; entity lists are sorted by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub floors: Vec<String>,
    pub scans: Vec<ScanEntry>,
    pub db_images: Vec<DbImageEntry>,
    pub queries: Vec<QueryEntry>,
    pub candidates: String,
}
