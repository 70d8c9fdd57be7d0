//! `dataset.json`: the manifest of a native dataset (format name, version, entities, file paths).

use rp_core::dataset::ScanProjection;
use rp_core::{Intrinsics, Iso3};
use serde::{Deserialize, Serialize};

pub const FORMAT_NAME: &str = "rightplace-native";
/// Version 2 added `rgb_scale` (a query's `rgb` may be its full-resolution photo); version-1
/// manifests are still read.
pub const FORMAT_VERSION: u32 = 2;
/// Versions [`crate::NativeDataset::open`] reads.
pub const READABLE_VERSIONS: [u32; 2] = [1, 2];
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
    pub xyz: String,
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
    pub xyz: String,
    pub labels: Option<String>,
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
