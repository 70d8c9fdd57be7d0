//! Error types: every file-level error carries the file (or stream) name and what is wrong.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::format::Class;

/// Where in a file something went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// A byte offset in the file itself.
    File(u64),
    /// A byte offset in the data decompressed from the `miCOMPRESSED` element whose tag is at
    /// file offset `element`.
    Compressed { element: u64, offset: u64 },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File(o) => write!(f, "byte offset {o}"),
            Location::Compressed { element, offset } => write!(
                f,
                "byte offset {offset} of the data decompressed from the compressed element at \
                 file byte offset {element}"
            ),
        }
    }
}

/// A MAT-file error, naming the file it concerns.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", file.display())]
pub struct MatError {
    /// The file (or, for readers and writers over streams, the name given to the stream).
    pub file: PathBuf,
    /// What went wrong.
    #[source]
    pub kind: ErrorKind,
}

impl MatError {
    pub(crate) fn new(file: &Path, kind: ErrorKind) -> MatError {
        MatError { file: file.to_path_buf(), kind }
    }
}

/// What went wrong, without the file name (see [`MatError`]).
#[derive(Debug, thiserror::Error)]
pub enum ErrorKind {
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),

    #[error("truncated file: needed {needed} more bytes at {at}")]
    Truncated { at: Location, needed: u64 },

    #[error("bad header: {0}")]
    BadHeader(String),

    #[error(
        "MATLAB v7.3 (HDF5-based) MAT files are not supported; re-save the data in MATLAB with \
         `save(filename, varnames..., '-v7')` (or `-v6` for uncompressed), or in Python with \
         scipy.io.savemat"
    )]
    UnsupportedV73,

    #[error("malformed data at {at}: {what}")]
    Malformed { at: Location, what: String },

    #[error("corrupt compressed element at file byte offset {element}: {source}")]
    Decompress {
        element: u64,
        #[source]
        source: std::io::Error,
    },

    #[error("variable `{name}` not found (variables in the file: {})", list_names(available))]
    VariableNotFound { name: String, available: Vec<String> },

    #[error("variable `{variable}`: unsupported {what}")]
    Unsupported { variable: String, what: String },

    #[error("variable `{variable}`: {source}")]
    Value {
        variable: String,
        #[source]
        source: ValueError,
    },

    #[error("cannot write: {0}")]
    Write(String),
}

fn list_names(names: &[String]) -> String {
    if names.is_empty() {
        "none".to_string()
    } else {
        names.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ")
    }
}

impl ErrorKind {
    /// Attach the file name.
    pub fn in_file(self, file: impl AsRef<Path>) -> MatError {
        MatError::new(file.as_ref(), self)
    }
}

/// An error from a [`crate::Value`] accessor: the value is not of the shape or class asked for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValueError {
    #[error("expected {expected}, found {found}")]
    UnexpectedClass { expected: String, found: Class },

    #[error("dims mismatch: expected {expected}, found {found:?}")]
    DimsMismatch { expected: String, found: Vec<usize> },

    #[error("struct has no field `{field}` (fields: {})", list_names(available))]
    FieldNotFound { field: String, available: Vec<String> },

    #[error("index {index} out of range for {len} elements")]
    IndexOutOfRange { index: usize, len: usize },

    #[error("invalid array: {0}")]
    Invalid(String),
}

impl ValueError {
    /// Attach the variable and file names, giving a file-level error.
    pub fn in_variable(self, file: impl AsRef<Path>, variable: &str) -> MatError {
        ErrorKind::Value { variable: variable.to_string(), source: self }.in_file(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_file_and_problem() {
        let e = ErrorKind::Truncated { at: Location::File(1234), needed: 8 }.in_file("/data/scan.ptx.mat");
        let s = e.to_string();
        assert!(s.contains("/data/scan.ptx.mat"), "{s}");
        assert!(s.contains("byte offset 1234"), "{s}");

        let e = ErrorKind::UnsupportedV73.in_file("x.mat").to_string();
        assert!(e.contains("-v7") && e.contains("x.mat"), "{e}");

        let e = ValueError::FieldNotFound { field: "P".into(), available: vec!["queryname".into()] }
            .in_variable("list.mat", "ImgList")
            .to_string();
        assert!(e.contains("list.mat") && e.contains("ImgList") && e.contains("`P`"), "{e}");
    }
}
