//! Shared vocabulary of rightplace: poses named by frame, pinhole intrinsics, dense grids and the
//! dataset records every stage passes around. No I/O, no caching, no parallelism lives here.

pub mod ade20k;
pub mod camera;
pub mod dataset;
pub mod grid;
pub mod pose;
pub mod range;

pub use camera::Intrinsics;
pub use grid::Grid;
pub use pose::{Iso3, PoseError};
pub use range::RangeGrid;
