//! Error type of the TrainPV library: every failure is a value, never a panic.

/// Errors returned by `rp-trainpv`.
#[derive(Debug, thiserror::Error)]
pub enum TrainPvError {
    /// An array does not have the length or shape the call requires.
    #[error("shape mismatch for {what}: expected {expected}, got {got}")]
    Shape { what: String, expected: String, got: String },
    /// An input value is unusable (empty query, negative reprojection error, ...).
    #[error("invalid input: {0}")]
    Invalid(String),
    /// A `TrainConfig` field is out of range.
    #[error("invalid TrainPV config: {0}")]
    Config(String),
    /// A weights file lacks a tensor the model needs.
    #[error("missing tensor `{key}` in weights {source_name}")]
    MissingKey { key: String, source_name: String },
    /// A tensor in a weights file has the wrong shape.
    #[error("tensor `{key}` in weights {source_name} has shape {got:?}, expected {expected:?}")]
    WeightShape { key: String, source_name: String, expected: Vec<usize>, got: Vec<usize> },
    /// Serialized model bytes are not a TrainPV model of a format this code reads.
    #[error("bad serialized model: {0}")]
    Format(String),
    /// Reading a weights file failed.
    #[error("reading {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// The safetensors container could not be parsed or written.
    #[error("safetensors: {0}")]
    SafeTensors(String),
    /// A tensor operation failed inside candle (the reference implementation).
    #[cfg(feature = "candle-reference")]
    #[error("tensor op: {0}")]
    Candle(#[from] candle_core::Error),
    /// Config JSON (de)serialisation failed.
    #[error("config json: {0}")]
    Json(#[from] serde_json::Error),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, TrainPvError>;

pub(crate) fn shape_err(what: &str, expected: impl ToString, got: impl ToString) -> TrainPvError {
    TrainPvError::Shape { what: what.to_string(), expected: expected.to_string(), got: got.to_string() }
}
