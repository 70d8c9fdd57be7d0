//! What a model predicts and how its time is reported: shared by the builds with and without the
//! ONNX runtime.

use crate::NUM_CLASSES;

/// What a model predicts, and so how many output channels it must have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// ADE20K class scores: 150 channels.
    Segmentation,
    /// Surface normals: 3 channels.
    Normals,
}

impl ModelKind {
    pub fn channels(self) -> usize {
        match self {
            ModelKind::Segmentation => NUM_CLASSES,
            ModelKind::Normals => 3,
        }
    }
    #[cfg(feature = "onnx")]
    pub(crate) fn what(self) -> &'static str {
        match self {
            ModelKind::Segmentation => "ADE20K classes",
            ModelKind::Normals => "normal components",
        }
    }
}

/// The time one node of the optimised graph took in `Model::run_raw_timed` (feature `onnx`).
#[derive(Clone, Debug)]
pub struct NodeTime {
    /// The node's name (ONNX node names, with suffixes tract adds when it splits or fuses nodes).
    pub node: String,
    /// The operator tract runs there (after optimisation, e.g. `OptMatMul`, `Conv`).
    pub op: String,
    pub time: std::time::Duration,
}
