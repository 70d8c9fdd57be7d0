//! What both implementations of the score network share, without a tensor library: the tensor
//! names, the layers' channels, the seeded initialisation, and plain host tensors that the
//! safetensors container reads and writes.
//!
//! The fast path ([`crate::fast`]) is built on these alone, so the default build needs no candle;
//! the candle [`ScoreNet`](crate::model::ScoreNet) (feature `candle-reference`) takes the same
//! names, shapes and initial values.

use std::borrow::Cow;
use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::NetSpec;
use crate::error::{Result, TrainPvError};

/// Name of layer `i`'s weight tensor.
pub fn weight_name(i: usize) -> String {
    format!("conv{i}.weight")
}

/// Name of layer `i`'s bias tensor.
pub fn bias_name(i: usize) -> String {
    format!("conv{i}.bias")
}

/// Refuses a spec no network can be built from.
pub fn check_spec(spec: &NetSpec) -> Result<()> {
    if spec.layers == 0 || spec.channels == 0 || spec.kernel_size.is_multiple_of(2) || spec.input_channels == 0 {
        return Err(TrainPvError::Config(format!(
            "bad network spec: layers {} channels {} kernel {} input channels {} (need >=1, >=1, odd, >=1)",
            spec.layers, spec.channels, spec.kernel_size, spec.input_channels
        )));
    }
    Ok(())
}

/// `(in, out)` channels of every layer.
pub fn layer_channels(spec: &NetSpec) -> Vec<(usize, usize)> {
    (0..spec.layers)
        .map(|i| {
            let cin = if i == 0 { spec.input_channels } else { spec.channels };
            let cout = if i + 1 == spec.layers { 1 } else { spec.channels };
            (cin, cout)
        })
        .collect()
}

/// `(name, shape)` of every parameter, layer by layer, weight then bias.
pub fn parameter_shapes(spec: &NetSpec) -> Vec<(String, Vec<usize>)> {
    let k = spec.kernel_size;
    layer_channels(spec)
        .into_iter()
        .enumerate()
        .flat_map(|(i, (cin, cout))| [(weight_name(i), vec![cout, cin, k, k]), (bias_name(i), vec![cout])])
        .collect()
}

/// A dense row-major f32 array with its shape, on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl HostTensor {
    /// A tensor of `shape`, checking that `data` has as many values as the shape holds.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(crate::error::shape_err(&format!("tensor of shape {shape:?}"), n, data.len()));
        }
        Ok(Self { shape, data })
    }
}

impl safetensors::View for &HostTensor {
    fn dtype(&self) -> safetensors::Dtype {
        safetensors::Dtype::F32
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Owned(self.data.iter().flat_map(|v| v.to_le_bytes()).collect())
    }

    fn data_len(&self) -> usize {
        self.data.len() * 4
    }
}

/// A parameter tensor in f64: name, shape, row-major values.
pub type NamedF64 = (String, Vec<usize>, Vec<f64>);

/// Deterministic initialisation from `seed`, independent of any global RNG: PyTorch's `Conv2d`
/// default, i.e. Kaiming-uniform with a = √5 for the weights and U(±1/√fan_in) for the biases —
/// both bounds are 1/√fan_in, fan_in = in_channels · k². Values are drawn from a ChaCha8 stream,
/// layer by layer, weight (row-major) then bias, in f64; `spec.last_bias_init`, when set,
/// overrides the last bias (drawn anyway, so the other values do not depend on it).
pub fn seeded_parameters_f64(spec: &NetSpec, seed: u64) -> Result<Vec<NamedF64>> {
    check_spec(spec)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let k = spec.kernel_size;
    let mut out = Vec::with_capacity(2 * spec.layers);
    for (i, (cin, cout)) in layer_channels(spec).into_iter().enumerate() {
        let fan_in = (cin * k * k) as f64;
        let bound = 1.0 / fan_in.sqrt();
        let mut draw = |n: usize| -> Vec<f64> { (0..n).map(|_| (rng.random::<f64>() * 2.0 - 1.0) * bound).collect() };
        let w = draw(cout * cin * k * k);
        let mut bias = draw(cout);
        if i + 1 == spec.layers
            && let Some(v) = spec.last_bias_init
        {
            bias.iter_mut().for_each(|b| *b = v);
        }
        out.push((weight_name(i), vec![cout, cin, k, k], w));
        out.push((bias_name(i), vec![cout], bias));
    }
    Ok(out)
}

/// [`seeded_parameters_f64`] rounded to f32 (as a cast of each value).
pub fn seeded_parameters(spec: &NetSpec, seed: u64) -> Result<HashMap<String, HostTensor>> {
    Ok(seeded_parameters_f64(spec, seed)?
        .into_iter()
        .map(|(name, shape, v)| (name, HostTensor { shape, data: v.into_iter().map(|x| x as f32).collect() }))
        .collect())
}

/// The tensors of a safetensors container as f32 (F32 and F64 entries; other dtypes are an error
/// naming the tensor). `source_name` names the bytes in errors.
pub fn read_safetensors(bytes: &[u8], source_name: &str) -> Result<HashMap<String, HostTensor>> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| TrainPvError::SafeTensors(format!("{source_name}: {e}")))?;
    let mut out = HashMap::new();
    for (name, view) in st.iter() {
        let raw = view.data();
        let data: Vec<f32> = match view.dtype() {
            safetensors::Dtype::F32 => {
                raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
            }
            safetensors::Dtype::F64 => raw
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
                .collect(),
            other => {
                return Err(TrainPvError::SafeTensors(format!(
                    "{source_name}: tensor `{name}` is {other:?}; this code reads F32 and F64"
                )));
            }
        };
        out.insert(name.to_string(), HostTensor::new(view.shape().to_vec(), data)?);
    }
    Ok(out)
}

/// Checks that `tensors` holds every parameter of `spec` with its shape, and returns them in
/// [`parameter_shapes`] order.
pub fn take_parameters<'a>(
    spec: &NetSpec,
    tensors: &'a HashMap<String, HostTensor>,
    source_name: &str,
) -> Result<Vec<&'a HostTensor>> {
    check_spec(spec)?;
    parameter_shapes(spec)
        .into_iter()
        .map(|(key, shape)| {
            let t = tensors
                .get(&key)
                .ok_or_else(|| TrainPvError::MissingKey { key: key.clone(), source_name: source_name.to_string() })?;
            if t.shape != shape {
                return Err(TrainPvError::WeightShape {
                    key,
                    source_name: source_name.to_string(),
                    expected: shape,
                    got: t.shape.clone(),
                });
            }
            Ok(t)
        })
        .collect()
}
