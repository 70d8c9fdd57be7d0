//! Errors of the evaluation library: bad input is reported, never a panic.

/// Why an evaluation, oracle, table or submission could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("no ground-truth poses given: the percentage of localised queries is undefined")]
    EmptyGroundTruth,
    #[error("ground-truth pose of query {query:?} has a non-finite entry")]
    NonFiniteGroundTruth { query: String },
    #[error("pose chosen by {method:?} for query {query:?} has a non-finite entry")]
    NonFinitePose { method: String, query: String },
    #[error("method {method:?} has more than one choice for query {query:?}")]
    DuplicateChoice { method: String, query: String },
    #[error("threshold ({position_m} m, {orientation_deg} deg) must be finite and non-negative")]
    InvalidThreshold { position_m: f64, orientation_deg: f64 },
    #[error("method {0:?} is not among the evaluated methods")]
    UnknownMethod(String),
    #[error("method {0:?} is listed twice")]
    DuplicateMethod(String),
    #[error("the oracle needs at least one member method")]
    NoOracleMembers,
    #[error("a submission holds one method, got {first:?} and {second:?}")]
    MixedMethods { first: String, second: String },
    #[error("query name {0:?} is empty or contains whitespace, which the submission format cannot hold")]
    InvalidQueryName(String),
    #[error(
        "curve range is invalid: max distance {max_position_m} m, {steps} steps, rotation bound {max_orientation_deg} deg"
    )]
    InvalidCurve { max_position_m: f64, steps: usize, max_orientation_deg: f64 },
}

/// Why a plot could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    #[error("nothing to plot: no series with at least one point")]
    Empty,
    #[error("series {series:?} has a non-finite point")]
    NonFinite { series: String },
    #[error("plot size {width}x{height} is outside {min}..={max} pixels per side")]
    Size { width: u32, height: u32, min: u32, max: u32 },
    #[error("drawing failed: {0}")]
    Draw(String),
    #[error("PNG encoding failed: {0}")]
    Png(String),
}
