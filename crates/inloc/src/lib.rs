//! rp-inloc: the InLoc dataset layout (`database/scans`, `cutouts`, `alignments`, query photos,
//! ImgList candidate lists), read into rp-core records and written from a native dataset.
//! See README.md for the conventions (cut-out pose from its name, intrinsics, grid shape).

pub mod cutout;
pub mod dataset;
pub mod error;
pub mod export;
pub mod images;
pub mod imglist;
pub mod layout;
pub mod options;
pub mod ptx;

pub use cutout::Pinhole;
pub use dataset::{CutoutEntry, InlocDataset, QueryEntry, ScanEntry, ValidationReport};
pub use error::{InlocError, Result};
pub use export::{ExportReport, export_native_as_inloc};
pub use imglist::{ImgListCandidate, ImgListQuery, read_imglist, write_imglist};
pub use layout::{GridShape, PointOrder, cutout_camera_from_scan};
pub use options::{InlocOptions, QueryNaming, QuerySet, SplitName};
pub use ptx::{PtxWriteOptions, read_ptx, write_ptx};
