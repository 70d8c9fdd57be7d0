//! TrainPV (paper §4): learned pose verification — dense features → cosine similarity map → score CNN.
//!
//! A pure library: arrays in, arrays out. The only file access is
//! [`ResNet18Conv4::from_safetensors_file`]; trained models (de)serialise to
//! bytes with [`TrainedModel::to_safetensors_bytes`] / [`TrainedModel::from_safetensors_bytes`].
//!
//! The score network trains and scores on the hand-written f32 path of [`fast`]; it needs no
//! tensor library. The candle `ScoreNet` it is tested against, the candle backend
//! (`[trainpv] backend = "candle"`) and the ResNet-18 feature extractor are the reference, built
//! only with the cargo feature `candle-reference` (the tests turn it on; the default build carries
//! no candle). Both implementations read and write the same weights.

pub mod config;
pub mod error;
pub mod fast;
pub mod features;
pub mod loss;
#[cfg(feature = "candle-reference")]
pub mod model;
pub mod net;
pub mod reproj;
#[cfg(feature = "candle-reference")]
mod resnet;
pub mod similarity;
pub mod train;

pub use config::{Backend, InvalidPixels, NetSpec, SelectionMetric, TrainConfig};
pub use error::{Result, TrainPvError};
pub use fast::{Adam, FastLayer, FastNet, MapInput, QueryInput};
#[cfg(feature = "candle-reference")]
pub use features::ResNet18Conv4;
pub use features::{DenseGrid, FeatureExtractor, PrecomputedDescriptors, similarity_from_features};
#[cfg(feature = "candle-reference")]
pub use loss::cross_entropy_tensor;
pub use loss::{cross_entropy, target_distribution, top1_correct};
#[cfg(feature = "candle-reference")]
pub use model::{ScoreNet, maps_to_tensors};
pub use net::HostTensor;
pub use reproj::{Intrinsics, mean_reprojection_error_px};
pub use similarity::{SimilarityMap, cosine_similarity_map};
pub use train::{Candidate, EpochReport, ModelMetadata, QueryExample, TrainSet, TrainedModel, score, train};

/// Re-export of the candle types that appear in the reference API (feature `candle-reference`).
#[cfg(feature = "candle-reference")]
pub use candle_core::{DType, Device, Tensor};

/// Whether this build has the candle reference (`[trainpv] backend = "candle"`).
pub const CANDLE_REFERENCE: bool = cfg!(feature = "candle-reference");
