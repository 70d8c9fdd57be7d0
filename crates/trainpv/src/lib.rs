//! TrainPV (paper §4): learned pose verification — dense features → cosine similarity map → score CNN.
//!
//! A pure library: arrays in, arrays out. The only file access is
//! [`ResNet18Conv4::from_safetensors_file`]; trained models (de)serialise to
//! bytes with [`TrainedModel::to_safetensors_bytes`] / [`TrainedModel::from_safetensors_bytes`].
//!
//! The score network trains and scores on the hand-written f32 path of [`fast`] by default
//! ([`TrainConfig::backend`]); the candle [`ScoreNet`] is the reference it is tested against, and both
//! read and write the same weights.

pub mod config;
pub mod error;
pub mod fast;
pub mod features;
pub mod loss;
pub mod model;
pub mod reproj;
pub mod similarity;
pub mod train;

pub use config::{Backend, InvalidPixels, NetSpec, SelectionMetric, TrainConfig};
pub use error::{Result, TrainPvError};
pub use fast::{Adam, FastLayer, FastNet, MapInput, QueryInput};
pub use features::{DenseGrid, FeatureExtractor, PrecomputedDescriptors, ResNet18Conv4, similarity_from_features};
pub use loss::{cross_entropy, cross_entropy_tensor, target_distribution, top1_correct};
pub use model::{ScoreNet, maps_to_tensors};
pub use reproj::{Intrinsics, mean_reprojection_error_px};
pub use similarity::{SimilarityMap, cosine_similarity_map};
pub use train::{Candidate, EpochReport, ModelMetadata, QueryExample, TrainSet, TrainedModel, score, train};

/// Re-export of the candle types that appear in this crate's API.
pub use candle_core::{DType, Device, Tensor};
