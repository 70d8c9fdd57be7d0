//! `ScoreNet`: the score-regression CNN of TrainPV (k×k convolutions + ReLU, then average pooling).

use std::collections::HashMap;

use crate::config::{InvalidPixels, NetSpec};
use crate::error::{Result, TrainPvError, shape_err};
pub use crate::net::{bias_name, layer_channels, weight_name};
use crate::net::{check_spec, seeded_parameters_f64};
use crate::similarity::SimilarityMap;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;

/// The score-regression network `R` of the paper (§4, Fig. 3).
///
/// Layer `i` is a `kernel_size × kernel_size` convolution, stride 1, padding
/// `kernel_size / 2`, with bias, followed by a ReLU (the last one optionally
/// without). Channels: `input_channels` (1 for TrainPV's cosine map) → C → … → C → 1. The
/// 1-channel output is average
/// pooled to one score per map. Tensors are named `conv{i}.weight`
/// (`out × in × k × k`) and `conv{i}.bias` (`out`).
pub struct ScoreNet {
    spec: NetSpec,
    varmap: VarMap,
    weights: Vec<Var>,
    biases: Vec<Var>,
    dtype: DType,
}

impl std::fmt::Debug for ScoreNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScoreNet").field("spec", &self.spec).field("dtype", &self.dtype).finish()
    }
}

impl ScoreNet {
    /// Deterministic initialisation from `seed`, independent of any global RNG:
    /// PyTorch's `Conv2d` default, i.e. Kaiming-uniform with a = √5 for the
    /// weights and U(±1/√fan_in) for the biases — both bounds are 1/√fan_in,
    /// fan_in = in_channels · k². Values are drawn from a ChaCha8 stream, layer
    /// by layer, weight (row-major) then bias, in f64 and cast to `dtype`.
    /// `spec.last_bias_init`, when set, overrides the last bias (drawn anyway,
    /// so the other values do not depend on it).
    pub fn new_seeded(spec: NetSpec, seed: u64, dtype: DType) -> Result<Self> {
        let mut tensors = HashMap::new();
        for (name, shape, values) in seeded_parameters_f64(&spec, seed)? {
            tensors.insert(name, Tensor::from_vec(values, shape, &Device::Cpu)?.to_dtype(dtype)?);
        }
        Self::from_tensors(spec, &tensors, "seeded initialisation", dtype)
    }

    /// Builds a network from named tensors (see the type docs for names and
    /// shapes), copying them into fresh variables of `dtype`.
    pub fn from_tensors(
        spec: NetSpec,
        tensors: &HashMap<String, Tensor>,
        source_name: &str,
        dtype: DType,
    ) -> Result<Self> {
        check_spec(&spec)?;
        let k = spec.kernel_size;
        let varmap = VarMap::new();
        let (mut weights, mut biases) = (Vec::new(), Vec::new());
        for (i, (cin, cout)) in layer_channels(&spec).into_iter().enumerate() {
            for (name, shape, list) in
                [(weight_name(i), vec![cout, cin, k, k], &mut weights), (bias_name(i), vec![cout], &mut biases)]
            {
                let t = tensors.get(&name).ok_or_else(|| TrainPvError::MissingKey {
                    key: name.clone(),
                    source_name: source_name.to_string(),
                })?;
                if t.dims() != shape.as_slice() {
                    return Err(TrainPvError::WeightShape {
                        key: name,
                        source_name: source_name.to_string(),
                        expected: shape,
                        got: t.dims().to_vec(),
                    });
                }
                // `copy` detaches from the caller's storage so training never aliases it.
                let var = Var::from_tensor(&t.to_dtype(dtype)?.copy()?)?;
                varmap
                    .data()
                    .lock()
                    .map_err(|_| TrainPvError::Invalid("var map lock poisoned".into()))?
                    .insert(name, var.clone());
                list.push(var);
            }
        }
        Ok(Self { spec, varmap, weights, biases, dtype })
    }

    /// Architecture of this network.
    pub fn spec(&self) -> NetSpec {
        self.spec
    }

    /// Element type of the parameters (F32 for training, F64 for gradient checks).
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// The candle `VarMap` holding the parameters by name.
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// Trainable variables in a fixed order: conv0.weight, conv0.bias, conv1.weight, ….
    pub fn vars(&self) -> Vec<Var> {
        self.weights.iter().zip(&self.biases).flat_map(|(w, b)| [w.clone(), b.clone()]).collect()
    }

    /// Parameters as `(name, tensor)` in the order of [`ScoreNet::vars`].
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        (0..self.spec.layers)
            .flat_map(|i| {
                [
                    (weight_name(i), self.weights[i].as_tensor().clone()),
                    (bias_name(i), self.biases[i].as_tensor().clone()),
                ]
            })
            .collect()
    }

    /// Overwrites the parameters with `tensors` (same names and shapes).
    pub fn load_tensors(&self, tensors: &[(String, Tensor)]) -> Result<()> {
        let mine = self.vars();
        if tensors.len() != mine.len() {
            return Err(shape_err("parameter list", mine.len(), tensors.len()));
        }
        for (var, (name, t)) in mine.iter().zip(tensors) {
            if var.dims() != t.dims() {
                return Err(TrainPvError::WeightShape {
                    key: name.clone(),
                    source_name: "snapshot".into(),
                    expected: var.dims().to_vec(),
                    got: t.dims().to_vec(),
                });
            }
            var.set(&t.to_dtype(self.dtype)?)?;
        }
        Ok(())
    }

    /// Scores of `maps` (`N × C × H × W`, `C` = the spec's input channels) → `N`, without a
    /// validity mask.
    pub fn forward(&self, maps: &Tensor) -> Result<Tensor> {
        self.forward_masked(maps, None)
    }

    /// Scores of `maps` (`N × C × H × W`, `C` = the spec's input channels) → `N`.
    ///
    /// `valid` (`N × 1 × H × W`, 1 = valid, 0 = invalid render pixel) zeroes every channel of
    /// invalid pixels before the first convolution; with [`InvalidPixels::MaskedAverage`] the
    /// final average also runs over valid pixels only (a map with no valid pixel then scores 0).
    pub fn forward_masked(&self, maps: &Tensor, valid: Option<&Tensor>) -> Result<Tensor> {
        let dims = maps.dims();
        let c = self.spec.input_channels;
        if dims.len() != 4 || dims[1] != c || dims[0] == 0 || dims[2] == 0 || dims[3] == 0 {
            return Err(shape_err("similarity maps tensor", format!("N x {c} x H x W, all >= 1"), format!("{dims:?}")));
        }
        let maps = maps.to_dtype(self.dtype)?;
        let mask_dims = [dims[0], 1, dims[2], dims[3]];
        let valid = match valid {
            Some(v) if v.dims() != mask_dims => {
                return Err(shape_err("valid mask tensor", format!("{mask_dims:?}"), format!("{:?}", v.dims())));
            }
            Some(v) => Some(v.to_dtype(self.dtype)?),
            None => None,
        };
        let mut x = match &valid {
            Some(v) => maps.broadcast_mul(v)?,
            None => maps,
        };
        let pad = self.spec.kernel_size / 2;
        for i in 0..self.spec.layers {
            let cout = self.biases[i].dims()[0];
            x = x.conv2d(self.weights[i].as_tensor(), pad, 1, 1, 1)?;
            x = x.broadcast_add(&self.biases[i].as_tensor().reshape((1, cout, 1, 1))?)?;
            if i + 1 < self.spec.layers || self.spec.relu_after_last {
                x = x.relu()?;
            }
        }
        let x = x.flatten_from(1)?;
        let scores = match (&valid, self.spec.invalid_pixels) {
            (Some(v), InvalidPixels::MaskedAverage) => {
                let v = v.flatten_from(1)?;
                let count = v.sum(1)?.maximum(1.0)?;
                (x * v)?.sum(1)?.div(&count)?
            }
            _ => x.mean(1)?,
        };
        Ok(scores)
    }
}

/// Stacks same-sized maps with the same channel count `C` into an `N × C × H × W` tensor of
/// `dtype` (the maps' raw values; [`ScoreNet::forward_masked`] zeroes invalid pixels), with an
/// `N × 1 × H × W` mask tensor when any map has a validity mask (maps without one count as
/// all-valid).
pub fn maps_to_tensors(maps: &[&SimilarityMap], dtype: DType) -> Result<(Tensor, Option<Tensor>)> {
    let first = maps.first().ok_or_else(|| TrainPvError::Invalid("no similarity maps given".into()))?;
    let (h, w, c) = (first.height, first.width, first.channels());
    let mut values = Vec::with_capacity(maps.len() * c * h * w);
    let any_mask = maps.iter().any(|m| m.valid.is_some());
    let mut mask = Vec::new();
    for (i, m) in maps.iter().enumerate() {
        m.check()?;
        if (m.height, m.width, m.channels()) != (h, w, c) {
            return Err(shape_err(
                &format!("similarity map {i} (maps of one batch share a size and channel count)"),
                format!("{c}x{h}x{w}"),
                format!("{}x{}x{}", m.channels(), m.height, m.width),
            ));
        }
        values.extend_from_slice(&m.values);
        for e in &m.extra {
            values.extend_from_slice(e);
        }
        if any_mask {
            match &m.valid {
                Some(v) => mask.extend(v.iter().map(|&b| if b { 1f32 } else { 0f32 })),
                None => mask.extend(std::iter::repeat_n(1f32, h * w)),
            }
        }
    }
    let n = maps.len();
    let t = Tensor::from_vec(values, (n, c, h, w), &Device::Cpu)?.to_dtype(dtype)?;
    let m = if any_mask { Some(Tensor::from_vec(mask, (n, 1, h, w), &Device::Cpu)?.to_dtype(dtype)?) } else { None };
    Ok((t, m))
}
