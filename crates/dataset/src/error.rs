//! Errors of the native format; every one names the file it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{}: missing file", path.display())]
    Missing { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: invalid JSON manifest: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    #[error("{}: cannot decode image: {source}", path.display())]
    Image { path: PathBuf, source: image::ImageError },
    #[error("{}: expected a {expected} PNG, found {found}", path.display())]
    ImageKind { path: PathBuf, expected: &'static str, found: String },
    #[error("{}: bad .npy file: {message}", path.display())]
    Npy { path: PathBuf, message: String },
    #[error("{}: pose of {entity} is not a rigid rotation: {source}", path.display())]
    Pose { path: PathBuf, entity: String, source: rp_core::PoseError },
    #[error("{}: intrinsics of {entity}: {source}", path.display())]
    Intrinsics { path: PathBuf, entity: String, source: rp_core::camera::IntrinsicsError },
    #[error("{}: size {found_w}x{found_h} does not match {expected_w}x{expected_h} of {entity}", path.display())]
    SizeMismatch { path: PathBuf, entity: String, expected_w: usize, expected_h: usize, found_w: usize, found_h: usize },
    #[error("{}: label {value} is outside 0..={max}", path.display())]
    BadLabel { path: PathBuf, value: u16, max: u16 },
    #[error("{}: duplicate {kind} name {name:?}", path.display())]
    DuplicateName { path: PathBuf, kind: &'static str, name: String },
    #[error("{}: line {line}: unknown {kind} {name:?}", path.display())]
    UnknownName { path: PathBuf, line: usize, kind: &'static str, name: String },
    #[error("{}: line {line}: bad number {text:?} in field {field}", path.display())]
    BadNumber { path: PathBuf, line: usize, field: &'static str, text: String },
    #[error("{}: line {line}: {message}", path.display())]
    BadLine { path: PathBuf, line: usize, message: String },
}

pub type Result<T> = std::result::Result<T, DatasetError>;

pub(crate) fn io_err(path: &std::path::Path, source: std::io::Error) -> DatasetError {
    if source.kind() == std::io::ErrorKind::NotFound {
        DatasetError::Missing { path: path.to_path_buf() }
    } else {
        DatasetError::Io { path: path.to_path_buf(), source }
    }
}
