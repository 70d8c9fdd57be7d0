//! Errors of the kapture reader; each is one line naming the file (and the line where there is
//! one).

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum KaptureError {
    #[error("{}: missing file", path.display())]
    Missing { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}:{line}: {message}", path.display())]
    Line { path: PathBuf, line: usize, message: String },
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("{}: cannot decode image: {source}", path.display())]
    Image { path: PathBuf, source: image::ImageError },
}

pub type Result<T> = std::result::Result<T, KaptureError>;

pub(crate) fn io_err(path: &std::path::Path, source: std::io::Error) -> KaptureError {
    if source.kind() == std::io::ErrorKind::NotFound {
        KaptureError::Missing { path: path.to_path_buf() }
    } else {
        KaptureError::Io { path: path.to_path_buf(), source }
    }
}

pub(crate) fn line_err(path: &std::path::Path, line: usize, message: impl Into<String>) -> KaptureError {
    KaptureError::Line { path: path.to_path_buf(), line, message: message.into() }
}
