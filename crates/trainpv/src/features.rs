//! Dense feature extractors `F`: precomputed descriptors (default) and a frozen ResNet-18 up to
//! layer3 (run by candle: feature `candle-reference`).

use crate::error::{Result, TrainPvError, shape_err};
use crate::similarity::{SimilarityMap, cosine_similarity_map};

/// A dense channel-first grid (`channels × height × width`, row-major per channel):
/// an image going in, a descriptor grid coming out.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseGrid {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub data: Vec<f32>,
}

impl DenseGrid {
    /// Builds a grid, checking `data.len() == channels * height * width > 0`.
    pub fn new(channels: usize, height: usize, width: usize, data: Vec<f32>) -> Result<Self> {
        let g = Self { channels, height, width, data };
        g.check("grid")?;
        Ok(g)
    }

    pub(crate) fn check(&self, what: &str) -> Result<()> {
        let n = self.channels * self.height * self.width;
        if n == 0 || self.data.len() != n {
            return Err(shape_err(
                what,
                format!("{n} values ({}x{}x{}, all >= 1)", self.channels, self.height, self.width),
                self.data.len(),
            ));
        }
        Ok(())
    }
}

/// A frozen, fully convolutional dense feature extractor `F`.
pub trait FeatureExtractor {
    /// Short name for logs and reports.
    fn name(&self) -> &str;
    /// Channels of the output descriptors, when fixed.
    fn output_channels(&self) -> Option<usize>;
    /// Dense descriptors of `input`.
    fn extract(&self, input: &DenseGrid) -> Result<DenseGrid>;
}

/// The default, offline extractor: descriptors (dense RootSIFT from `rp-dsift`)
/// are computed elsewhere and passed in as the grid itself. `extract` is the
/// identity after validating the shape (and the channel count, when set).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PrecomputedDescriptors {
    /// Required channel count (128 for SIFT), or None to accept any.
    pub channels: Option<usize>,
}

impl FeatureExtractor for PrecomputedDescriptors {
    fn name(&self) -> &str {
        "precomputed"
    }

    fn output_channels(&self) -> Option<usize> {
        self.channels
    }

    fn extract(&self, input: &DenseGrid) -> Result<DenseGrid> {
        input.check("precomputed descriptor grid")?;
        if let Some(c) = self.channels
            && c != input.channels
        {
            return Err(shape_err("precomputed descriptor channels", c, input.channels));
        }
        if input.data.iter().any(|v| !v.is_finite()) {
            return Err(TrainPvError::Invalid("precomputed descriptors are not finite".into()));
        }
        Ok(input.clone())
    }
}

/// Extracts descriptors of photo and render with `extractor` and returns their
/// cosine similarity map; `valid` (at the descriptor grid's resolution) marks
/// the pixels where the render is valid.
pub fn similarity_from_features(
    extractor: &dyn FeatureExtractor,
    photo: &DenseGrid,
    render: &DenseGrid,
    valid: Option<Vec<bool>>,
) -> Result<SimilarityMap> {
    let a = extractor.extract(photo)?;
    let b = extractor.extract(render)?;
    if (a.channels, a.height, a.width) != (b.channels, b.height, b.width) {
        return Err(shape_err(
            "render descriptors vs photo descriptors",
            format!("{}x{}x{}", a.channels, a.height, a.width),
            format!("{}x{}x{}", b.channels, b.height, b.width),
        ));
    }
    let values = cosine_similarity_map(&a.data, &b.data, a.channels, a.height, a.width)?;
    SimilarityMap::new(a.height, a.width, values, valid)
}

/// ImageNet normalisation used by torchvision's pretrained models (RGB order).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviations (RGB order).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// torchvision BatchNorm2d's default ε.
pub const BN_EPS: f64 = 1e-5;
/// Output stride of layer3.
pub const RESNET18_LAYER3_STRIDE: usize = 16;
/// Output channels of layer3.
pub const RESNET18_LAYER3_CHANNELS: usize = 256;

#[cfg(feature = "candle-reference")]
pub use crate::resnet::ResNet18Conv4;
