//! `rp-mat`: a focused reader and writer for MATLAB Level-5 MAT files (v6 and v7), the format
//! the InLoc dataset ships in (`*.ptx.mat` scans, `*.jpg.mat` cut-outs, `ImgList` candidates).
//!
//! Values are a typed tree ([`Value`]) with dims and data in MATLAB's column-major order.
//! Reading streams each variable's data straight into its destination vector (decompressing
//! on the fly for v7), skips unwanted variables by seeking, and can convert doubles to f32
//! while streaming ([`ReadOptions::doubles_as_f32`], [`read_numeric_as_f32`]). Complex,
//! sparse, object and v7.3 (HDF5) data give clear errors instead of being skipped.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let list = rp_mat::read_variable("candidates.mat", "ImgList")?;
//! let list = list.as_struct()?;
//! for q in 0..list.len() {
//!     let query = list.get(q, "queryname")?.to_string_value()?;
//!     let names = list.get(q, "topNname")?.to_string_vec()?;
//!     let scores = list.get(q, "topNscore")?.to_f64_vec()?;
//!     let first_pose = list.get(q, "P")?.cell(0)?.to_f64_with_dims(&[3, 4])?;
//!     # let _ = (query, names, scores, first_pose);
//! }
//! let columns = rp_mat::read_cell_columns_as_f32("scan.ptx.mat", "A")?; // x, y, z, i, r, g, b
//! # let _ = columns;
//! # Ok(()) }
//! ```

pub mod error;
pub mod format;
pub mod read;
pub mod value;
pub mod write;

pub use error::{ErrorKind, Location, MatError, ValueError};
pub use format::{Class, Endian, NumericClass};
pub use read::{
    CompressedElement, MatReader, ReadOptions, VariableInfo, list_variables, read_all, read_cell_columns_as_f32,
    read_numeric_as_f32, read_variable, read_variable_with, read_variables,
};
pub use value::{
    CellArray, CharArray, ImageHwc, LogicalArray, NumericArray, NumericData, StructArray, Value,
    column_major_hwc_to_row_major,
};
pub use write::{MatWriter, WriteOptions, write_file, write_to};
