//! `InlocOptions`: what the InLoc files do not say (grid shapes, intrinsics, query folders,
//! resizing, where the poses and candidates are), with InLoc's values as defaults.

use crate::cutout::Pinhole;
use crate::layout::PointOrder;
use rp_core::dataset::Split;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Which query set a folder holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitName {
    Train,
    Test,
}

impl SplitName {
    pub fn split(self) -> Split {
        match self {
            SplitName::Train => Split::Train,
            SplitName::Test => Split::Test,
        }
    }
    pub fn from_split(s: Split) -> Self {
        match s {
            Split::Train => SplitName::Train,
            Split::Test => SplitName::Test,
        }
    }
}

/// A folder of query JPEGs (relative to the dataset root, or absolute).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuerySet {
    pub dir: PathBuf,
    pub split: SplitName,
}

/// How a query record is named.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QueryNaming {
    /// The file name with its extension (`IMG_0731.JPG`), as InLoc's ImgList and the public
    /// benchmark's submissions name queries.
    #[default]
    FileName,
    /// The file name without extension (`IMG_0731`); what an export of a native dataset needs
    /// to get its query names back.
    Stem,
}

/// Options of [`crate::InlocDataset::open`]; the defaults describe the released InLoc dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InlocOptions {
    /// Name of the scan variable in `*.ptx.mat`.
    pub scan_variable: String,
    /// Scanner grid `[rows, cols]` for scans without a `<stem>.grid.txt` sidecar; `None`: such
    /// scans are one row of N points.
    pub scan_grid: Option<[usize; 2]>,
    /// Point order for `scan_grid` (PTX files are column-major).
    pub scan_order: PointOrder,
    /// Cut-out intrinsics when a `.jpg.mat` has no `Kcut`; `None`: fitted from `XYZcut`.
    pub cutout_intrinsics: Option<Pinhole>,
    /// Largest RMS reprojection residual (px) of `XYZcut` onto its own pixels.
    pub max_cutout_residual_px: f64,
    /// Take a cut-out's pixels from the lossless `RGBcut` when present (else decode the JPEG).
    pub prefer_rgbcut: bool,
    /// Query folders; a folder that does not exist is skipped.
    pub query_sets: Vec<QuerySet>,
    pub query_naming: QueryNaming,
    /// Query focal length in pixels over the image width (InLoc: 28/36, iPhone 7).
    pub query_focal_over_width: f64,
    /// Resize queries (and their label/normal maps, and intrinsics) by this factor; InLoc's
    /// DensePV works at 0.125.
    pub query_scale: Option<f64>,
    /// Text list of the training queries' file names (one a line; they get split `train` in
    /// whatever folder they are); `None`: `query/train.txt` when it exists.
    pub train_queries: Option<PathBuf>,
    /// Ground-truth poses `name qw qx qy qz tx ty tz` (camera_from_world); `None`: use
    /// `query/poses.txt` when it exists.
    pub query_poses: Option<PathBuf>,
    /// Candidate list: ImgList `.mat` or the native text format; `None`: `candidates.mat`, then
    /// `candidates.txt` in the root, when they exist.
    pub candidates: Option<PathBuf>,
    /// Name of the struct-array variable of an ImgList `.mat`.
    pub imglist_variable: String,
}

impl Default for InlocOptions {
    fn default() -> Self {
        InlocOptions {
            scan_variable: "A".into(),
            scan_grid: None,
            scan_order: PointOrder::ColumnMajor,
            cutout_intrinsics: None,
            max_cutout_residual_px: 1.0,
            prefer_rgbcut: true,
            query_sets: vec![
                QuerySet { dir: "query/iphone7".into(), split: SplitName::Test },
                QuerySet { dir: "query/train".into(), split: SplitName::Train },
            ],
            query_naming: QueryNaming::FileName,
            query_focal_over_width: rp_core::camera::IPHONE7_FOCAL_OVER_WIDTH,
            query_scale: None,
            train_queries: None,
            query_poses: None,
            candidates: None,
            imglist_variable: "ImgList".into(),
        }
    }
}

impl InlocOptions {
    /// The options under which an export of a native dataset reads back to the same records.
    pub fn for_native_export() -> Self {
        InlocOptions { query_naming: QueryNaming::Stem, query_scale: Some(0.125), ..InlocOptions::default() }
    }
}
