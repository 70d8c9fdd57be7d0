//! Evaluation of rightplace: localisation errors, the paper's Table 1 and Figure 3, the oracle,
//! benchmark submission files and per-query error listings.
//!
//! A pure library: the caller passes choices and ground truth in and writes the strings and PNG
//! bytes returned; nothing here reads a database or a configuration file.

pub mod curves;
mod error;
pub mod metrics;
pub mod oracle;
pub mod plot;
pub mod submission;
pub mod table;

pub use curves::{accuracy_curves, accuracy_plot};
pub use error::{EvalError, PlotError};
pub use metrics::{
    Chosen, ChosenError, Evaluation, GroundTruth, MethodChoice, MethodEvaluation, PAPER_THRESHOLDS, QueryResult,
    errors_csv, evaluate,
};
pub use oracle::{PAPER_ORACLE_MEMBERS, candidate_recall, oracle, percent_better};
pub use plot::{Panel, Series, line_plot, panels_plot};
pub use submission::submission;
pub use table::{RowSpec, Table, build_table};
