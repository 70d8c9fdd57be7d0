//! Errors of the InLoc layout reader and writer; every one names the file (or entity) concerned.

use std::path::PathBuf;

/// Something in an InLoc-layout dataset (or an export) is missing, damaged or inconsistent.
#[derive(Debug, thiserror::Error)]
pub enum InlocError {
    #[error("{}: missing {what}", path.display())]
    Missing { path: PathBuf, what: &'static str },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A MAT-file error from rp-mat (truncated, missing variable, wrong class…); names the file.
    #[error(transparent)]
    Mat(#[from] rp_mat::MatError),
    /// A MAT-file value of the wrong class or shape.
    #[error("{}: variable `{variable}`: {message}", path.display())]
    Variable { path: PathBuf, variable: String, message: String },
    /// A `*.ptx.mat` scan that cannot be streamed (truncated, corrupt, unexpected layout).
    #[error("{}: {message}", path.display())]
    Ptx { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Layout { path: PathBuf, message: String },
    #[error("{}: {what} is not a rigid transform: {source}", path.display())]
    NotRigid { path: PathBuf, what: String, source: rp_core::PoseError },
    #[error("{}: cannot decode image: {source}", path.display())]
    Image { path: PathBuf, source: image::ImageError },
    #[error("{}: size {found_w}x{found_h} does not match {expected_w}x{expected_h} ({what})", path.display())]
    SizeMismatch { path: PathBuf, what: String, expected_w: usize, expected_h: usize, found_w: usize, found_h: usize },
    /// A cut-out whose `XYZcut` does not project onto its own pixels.
    #[error("{}: {message}", path.display())]
    Cutout { path: PathBuf, message: String },
    #[error("{}: {place}: unknown {kind} {name:?}", path.display())]
    UnknownName { path: PathBuf, place: String, kind: &'static str, name: String },
    #[error("{}: line {line}: {message}", path.display())]
    BadLine { path: PathBuf, line: usize, message: String },
    /// An error of the native format (candidate text files, `.npy` normal maps, the native input
    /// of an export); names the file.
    #[error(transparent)]
    Native(#[from] rp_dataset::DatasetError),
    /// A native record that the InLoc layout cannot represent.
    #[error("cannot export {entity} in the InLoc layout: {message}")]
    Unrepresentable { entity: String, message: String },
}

pub type Result<T> = std::result::Result<T, InlocError>;

pub(crate) fn io_err(path: &std::path::Path, source: std::io::Error) -> InlocError {
    if source.kind() == std::io::ErrorKind::NotFound {
        InlocError::Missing { path: path.to_path_buf(), what: "file" }
    } else {
        InlocError::Io { path: path.to_path_buf(), source }
    }
}

pub(crate) fn layout(path: &std::path::Path, message: impl Into<String>) -> InlocError {
    InlocError::Layout { path: path.to_path_buf(), message: message.into() }
}
