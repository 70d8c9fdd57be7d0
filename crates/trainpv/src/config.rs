//! `TrainConfig`: every hyper-parameter of TrainPV, defaults = the paper's values.

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainPvError};

/// How pixels where the render has no valid point enter the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum InvalidPixels {
    /// Invalid pixels get similarity 0 ("no evidence either way") and the final
    /// average pooling runs over all pixels, as a plain PyTorch model fed a
    /// zero-filled map would. The default.
    #[default]
    ZeroSimilarity,
    /// Invalid pixels get similarity 0 as above, and the final average pooling
    /// runs only over valid pixels (a masked mean), so the amount of render
    /// coverage does not scale the score.
    MaskedAverage,
}

/// Which validation number picks the kept epoch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SelectionMetric {
    /// Lowest validation cross-entropy (ties: earlier epoch). The default.
    #[default]
    ValLoss,
    /// Highest validation top-1 accuracy (ties: lower validation loss, then earlier epoch).
    ValTop1,
}

/// Which implementation of the score network trains and scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// Hand-written f32 forward/backward (im2col + GEMM) and Adam (`crate::fast`). The default.
    #[default]
    Fast,
    /// candle's conv2d with autograd and `AdamW` (`crate::model::ScoreNet`): the reference, ~40×
    /// slower on CPU; only in a build with the cargo feature `candle-reference`.
    Candle,
}

/// The one-line error of `backend = "candle"` in a build without the candle reference.
pub fn candle_not_built() -> TrainPvError {
    TrainPvError::Config(
        "backend = \"candle\" needs the candle reference, which this build leaves out: build with the cargo \
         feature candle-reference (cargo build --release --features candle-reference), or use backend = \"fast\""
            .into(),
    )
}

/// Hyper-parameters of TrainPV training and of the score-regression network.
///
/// `Default` gives the paper's values (§4 "Implementation details"): four 5×5
/// convolutions with padding 2 and 32 channels, ReLU after each, Adam with
/// learning rate 1e-5, 10 epochs. Values the paper does not state (batch size,
/// Adam betas/eps, seed, target epsilon) use PyTorch's defaults or are marked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of weight initialisation, of the validation split and of the per-epoch shuffle.
    pub seed: u64,
    /// Number of passes over the training queries (paper: 10).
    pub epochs: usize,
    /// Adam learning rate (paper: 1e-5).
    pub learning_rate: f64,
    /// Adam β1 (PyTorch default 0.9).
    pub adam_beta1: f64,
    /// Adam β2 (PyTorch default 0.999).
    pub adam_beta2: f64,
    /// Adam ε (PyTorch default 1e-8).
    pub adam_eps: f64,
    /// Decoupled weight decay (AdamW); 0 = plain Adam as in the paper.
    pub weight_decay: f64,
    /// Queries per optimiser step; the loss is the mean over these queries.
    /// Not stated in the paper; 1 query (all its candidates) per step.
    pub batch_queries: usize,
    /// Channels of the hidden convolutions (paper: 32).
    pub channels: usize,
    /// Square kernel size, odd; padding is `kernel_size / 2` (paper: 5, padding 2).
    pub kernel_size: usize,
    /// Number of convolutions, ≥ 1 (paper: 4). With 1 layer it maps 1 → 1 channel.
    pub layers: usize,
    /// ReLU after the last convolution too (paper: "each followed by ReLU").
    pub relu_after_last: bool,
    /// Constant initial value of the last layer's bias; None = PyTorch's
    /// U(±1/√fan_in) like every other bias. With the final ReLU, a negative
    /// draw can leave the output at 0 on every pixel (measured: 2 of 20 seeds on
    /// [0, 1] maps), which gives zero gradients forever; a small positive value
    /// (e.g. 0.01) avoids that. Default None (the paper's PyTorch setup).
    pub last_bias_init: Option<f64>,
    /// Fraction of training queries held out for validation when the explicit
    /// validation set passed to `train` is empty; 0 disables the split.
    pub validation_fraction: f64,
    /// Treatment of pixels where the render is invalid.
    pub invalid_pixels: InvalidPixels,
    /// Metric that chooses the kept epoch.
    pub selection_metric: SelectionMetric,
    /// Floor for `min_k r_k` in the target `softmax(-r_i / min_k r_k)`, in pixels;
    /// guards the division when the best candidate has zero reprojection error
    /// (the target then becomes one-hot on the zero-error candidates).
    pub min_reprojection_error_px: f64,
    /// Shuffle the training queries every epoch (seeded by `seed` and the epoch).
    pub shuffle: bool,
    /// Implementation that trains and scores (`"fast"` default, or `"candle"`). Both read and
    /// write the same weights.
    pub backend: Backend,
    /// Average-pool every similarity map by this factor (blocks of `map_pool × map_pool` pixels,
    /// partial blocks at the right/bottom edge averaged over the pixels they have) before the
    /// network, in training and scoring alike; the work per map falls by ≈ `map_pool²`. The
    /// paper's maps come from ResNet-18 conv4 features (stride 16); dense-SIFT maps (stride 4)
    /// reach that stride at 4, which is what the pipeline uses (finer maps starve the final ReLU,
    /// see `pipeline.toml`). 1 = no pooling (default: the map as given). See
    /// [`SimilarityMap::avg_pooled`](crate::SimilarityMap::avg_pooled).
    pub map_pool: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            epochs: 10,
            learning_rate: 1e-5,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            weight_decay: 0.0,
            batch_queries: 1,
            channels: 32,
            kernel_size: 5,
            layers: 4,
            relu_after_last: true,
            last_bias_init: None,
            validation_fraction: 0.0,
            invalid_pixels: InvalidPixels::ZeroSimilarity,
            selection_metric: SelectionMetric::ValLoss,
            min_reprojection_error_px: 1e-6,
            shuffle: true,
            backend: Backend::Fast,
            map_pool: 1,
        }
    }
}

impl TrainConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(TrainPvError::Config(m));
        if self.kernel_size == 0 || self.kernel_size.is_multiple_of(2) {
            return bad(format!("kernel_size must be odd, got {}", self.kernel_size));
        }
        if self.layers == 0 {
            return bad("layers must be >= 1".into());
        }
        if self.channels == 0 {
            return bad("channels must be >= 1".into());
        }
        if self.map_pool == 0 {
            return bad("map_pool must be >= 1 (1 = no pooling)".into());
        }
        if self.batch_queries == 0 {
            return bad("batch_queries must be >= 1".into());
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad(format!("learning_rate must be > 0, got {}", self.learning_rate));
        }
        if !(0.0..1.0).contains(&self.adam_beta1) || !(0.0..1.0).contains(&self.adam_beta2) {
            return bad("adam betas must be in [0, 1)".into());
        }
        if !(self.adam_eps.is_finite() && self.adam_eps > 0.0) {
            return bad("adam_eps must be > 0".into());
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad("weight_decay must be >= 0".into());
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return bad(format!("validation_fraction must be in [0, 1), got {}", self.validation_fraction));
        }
        if self.last_bias_init.is_some_and(|b| !b.is_finite()) {
            return bad("last_bias_init must be finite".into());
        }
        if !(self.min_reprojection_error_px.is_finite() && self.min_reprojection_error_px > 0.0) {
            return bad("min_reprojection_error_px must be > 0".into());
        }
        Ok(())
    }

    /// The network part of the config.
    pub fn net_spec(&self) -> NetSpec {
        NetSpec {
            input_channels: 1,
            channels: self.channels,
            kernel_size: self.kernel_size,
            layers: self.layers,
            relu_after_last: self.relu_after_last,
            last_bias_init: self.last_bias_init,
            invalid_pixels: self.invalid_pixels,
        }
    }
}

/// Architecture of the score-regression CNN (a subset of `TrainConfig`, and the number of input
/// channels, which the maps give: 1 for TrainPV's cosine map, more when a map carries extra
/// channels, see [`SimilarityMap::extra`](crate::SimilarityMap::extra)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetSpec {
    /// Channels of the network's input (the first layer's `cin`), ≥ 1.
    pub input_channels: usize,
    pub channels: usize,
    pub kernel_size: usize,
    pub layers: usize,
    pub relu_after_last: bool,
    pub last_bias_init: Option<f64>,
    pub invalid_pixels: InvalidPixels,
}

impl Default for NetSpec {
    fn default() -> Self {
        TrainConfig::default().net_spec()
    }
}

impl NetSpec {
    /// This spec with `c` input channels.
    pub fn with_input_channels(self, c: usize) -> Self {
        Self { input_channels: c, ..self }
    }
}
