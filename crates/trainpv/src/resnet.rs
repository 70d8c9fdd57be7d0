//! The frozen ResNet-18 feature extractor (up to layer3), run by candle (feature `candle-reference`).

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};

use crate::error::{Result, TrainPvError, shape_err};
use crate::features::{BN_EPS, DenseGrid, FeatureExtractor, IMAGENET_MEAN, IMAGENET_STD, RESNET18_LAYER3_CHANNELS};

/// A convolution with its BatchNorm folded in (eval mode, running statistics).
struct FoldedConv {
    weight: Tensor,
    bias: Tensor,
    stride: usize,
    padding: usize,
}

impl FoldedConv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let c = self.bias.dims()[0];
        let y = x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?;
        Ok(y.broadcast_add(&self.bias.reshape((1, c, 1, 1))?)?)
    }
}

struct BasicBlock {
    conv1: FoldedConv,
    conv2: FoldedConv,
    downsample: Option<FoldedConv>,
}

impl BasicBlock {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv1.forward(x)?.relu()?;
        let y = self.conv2.forward(&y)?;
        let skip = match &self.downsample {
            Some(d) => d.forward(x)?,
            None => x.clone(),
        };
        Ok((y + skip)?.relu()?)
    }
}

/// `(key, shape)` of one conv + its BatchNorm in torchvision naming.
fn conv_bn_keys(conv: &str, bn: &str, cout: usize, cin: usize, k: usize) -> Vec<(String, Vec<usize>)> {
    let mut v = vec![(format!("{conv}.weight"), vec![cout, cin, k, k])];
    for p in ["weight", "bias", "running_mean", "running_var"] {
        v.push((format!("{bn}.{p}"), vec![cout]));
    }
    v
}

/// The blocks of layer1..layer3: `(prefix, in, out, stride)`.
const BLOCKS: [(&str, usize, usize, usize); 6] = [
    ("layer1.0", 64, 64, 1),
    ("layer1.1", 64, 64, 1),
    ("layer2.0", 64, 128, 2),
    ("layer2.1", 128, 128, 1),
    ("layer3.0", 128, 256, 2),
    ("layer3.1", 256, 256, 1),
];

/// Frozen ResNet-18 truncated after `layer3` (torchvision naming), i.e. after
/// its last block `layer3.1` — He et al.'s stage conv4_x, whose second block is
/// the paper's `conv4-2` — including that block's residual add and ReLU.
/// Runs conv1 → bn1 → relu → maxpool → layer1 → layer2 → layer3; stride 16,
/// 256 channels. Input: RGB in [0, 1], `3 × H × W`; ImageNet normalisation is
/// applied inside. BatchNorm is in eval mode, folded into the preceding
/// convolution with the running statistics (ε = 1e-5). Output spatial size:
/// `⌈H/16⌉ × ⌈W/16⌉` (each of the four stride-2 steps maps n to ⌈n/2⌉, as in PyTorch).
pub struct ResNet18Conv4 {
    stem: FoldedConv,
    blocks: Vec<BasicBlock>,
}

impl std::fmt::Debug for ResNet18Conv4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ResNet18Conv4")
    }
}

impl ResNet18Conv4 {
    /// Every tensor this extractor reads, with its shape, in torchvision's
    /// `resnet18().state_dict()` naming. Other keys (`fc.*`, `layer4.*`,
    /// `*.num_batches_tracked`) are ignored.
    pub fn expected_keys() -> Vec<(String, Vec<usize>)> {
        let mut keys = conv_bn_keys("conv1", "bn1", 64, 3, 7);
        for (p, cin, cout, stride) in BLOCKS {
            keys.extend(conv_bn_keys(&format!("{p}.conv1"), &format!("{p}.bn1"), cout, cin, 3));
            keys.extend(conv_bn_keys(&format!("{p}.conv2"), &format!("{p}.bn2"), cout, cout, 3));
            if stride != 1 || cin != cout {
                keys.extend(conv_bn_keys(&format!("{p}.downsample.0"), &format!("{p}.downsample.1"), cout, cin, 1));
            }
        }
        keys
    }

    /// Loads weights from a safetensors file with torchvision key names.
    pub fn from_safetensors_file(path: &Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).map_err(|source| TrainPvError::Io { path: path.display().to_string(), source })?;
        Self::from_safetensors_bytes(&bytes, &path.display().to_string())
    }

    /// Loads weights from safetensors bytes; `source_name` names them in errors.
    pub fn from_safetensors_bytes(bytes: &[u8], source_name: &str) -> Result<Self> {
        let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| TrainPvError::SafeTensors(format!("{source_name}: {e}")))?;
        Self::from_tensors(&tensors, source_name)
    }

    /// Builds the extractor from named tensors (any float dtype; computed in f32).
    pub fn from_tensors(tensors: &HashMap<String, Tensor>, source_name: &str) -> Result<Self> {
        for (key, shape) in Self::expected_keys() {
            let t = tensors
                .get(&key)
                .ok_or_else(|| TrainPvError::MissingKey { key: key.clone(), source_name: source_name.to_string() })?;
            if t.dims() != shape.as_slice() {
                return Err(TrainPvError::WeightShape {
                    key,
                    source_name: source_name.to_string(),
                    expected: shape,
                    got: t.dims().to_vec(),
                });
            }
        }
        // Keys were all checked above, so these lookups cannot fail.
        let get = |k: &str| -> Result<Tensor> {
            Ok(tensors
                .get(k)
                .ok_or_else(|| TrainPvError::MissingKey { key: k.to_string(), source_name: source_name.to_string() })?
                .to_dtype(DType::F64)?)
        };
        let fold = |conv: &str, bn: &str, stride: usize, padding: usize| -> Result<FoldedConv> {
            let w = get(&format!("{conv}.weight"))?;
            let gamma = get(&format!("{bn}.weight"))?;
            let beta = get(&format!("{bn}.bias"))?;
            let mean = get(&format!("{bn}.running_mean"))?;
            let var = get(&format!("{bn}.running_var"))?;
            // y = γ (x − μ) / √(σ² + ε) + β  =  (γ/√(σ²+ε)) x + (β − μ γ/√(σ²+ε)), folded in f64.
            let scale = (gamma / (var + BN_EPS)?.sqrt()?)?;
            let c = scale.dims()[0];
            let weight = w.broadcast_mul(&scale.reshape((c, 1, 1, 1))?)?;
            let bias = (beta - (mean * &scale)?)?;
            Ok(FoldedConv { weight: weight.to_dtype(DType::F32)?, bias: bias.to_dtype(DType::F32)?, stride, padding })
        };
        let stem = fold("conv1", "bn1", 2, 3)?;
        let blocks = BLOCKS
            .iter()
            .map(|&(p, cin, cout, stride)| {
                Ok(BasicBlock {
                    conv1: fold(&format!("{p}.conv1"), &format!("{p}.bn1"), stride, 1)?,
                    conv2: fold(&format!("{p}.conv2"), &format!("{p}.bn2"), 1, 1)?,
                    downsample: if stride != 1 || cin != cout {
                        Some(fold(&format!("{p}.downsample.0"), &format!("{p}.downsample.1"), stride, 0)?)
                    } else {
                        None
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { stem, blocks })
    }

    /// Runs the network on a `1 × 3 × H × W` tensor already ImageNet-normalised.
    pub fn forward_normalized(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.stem.forward(x)?.relu()?;
        // maxpool 3×3, stride 2, padding 1. Its input is post-ReLU (≥ 0) and every
        // window holds at least one real pixel, so zero padding equals PyTorch's −∞ padding.
        let x = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
        let mut x = x.max_pool2d_with_stride(3, 2)?;
        for b in &self.blocks {
            x = b.forward(&x)?;
        }
        Ok(x)
    }
}

impl FeatureExtractor for ResNet18Conv4 {
    fn name(&self) -> &str {
        "resnet18-layer3"
    }

    fn output_channels(&self) -> Option<usize> {
        Some(RESNET18_LAYER3_CHANNELS)
    }

    fn extract(&self, input: &DenseGrid) -> Result<DenseGrid> {
        input.check("ResNet-18 input image")?;
        if input.channels != 3 {
            return Err(shape_err("ResNet-18 input channels (RGB)", 3, input.channels));
        }
        let (h, w) = (input.height, input.width);
        let hw = h * w;
        let mut data = input.data.clone();
        for c in 0..3 {
            for v in &mut data[c * hw..(c + 1) * hw] {
                *v = (*v - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            }
        }
        let x = Tensor::from_vec(data, (1, 3, h, w), &Device::Cpu)?;
        let y = self.forward_normalized(&x)?;
        let (_, c, oh, ow) = y.dims4()?;
        let data = y.flatten_all()?.to_vec1::<f32>()?;
        DenseGrid::new(c, oh, ow, data)
    }
}
