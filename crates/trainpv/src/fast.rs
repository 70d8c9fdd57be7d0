//! Fast CPU path of the ScoreNet: hand-written f32 forward and backward (im2col + `matrixmultiply` GEMM), Adam.
//!
//! Same network, same maths as the candle `ScoreNet` (which stays the reference, behind the
//! feature `candle-reference`): `layers` k×k convolutions with stride 1, zero padding k/2 and bias, each followed by
//! a ReLU (the last optionally not), then the (optionally masked) mean over all pixels. The loss is
//! the TrainPV cross-entropy; its gradient `softmax(s) − p` is propagated back through the net by hand.
//!
//! Convolution = im2col of a band of output rows (`K = cin·k²` rows × `band` columns) and one
//! single-threaded `sgemm` per band writing straight into the output planes. The input gradient of a
//! layer is the same convolution of the output gradient with the flipped, transposed kernel; the
//! kernel gradient is `dZ · im2col(X)ᵀ`, accumulated band by band in a fixed order.
//!
//! Determinism: bands only depend on the map width, every band writes disjoint outputs, kernel
//! gradients are accumulated band by band in order, and per-candidate gradients are summed in
//! candidate order after a parallel map; so the result is bit-identical on any number of rayon threads.

use std::collections::HashMap;

#[cfg(feature = "candle-reference")]
use candle_core::{DType, Tensor};
use rayon::prelude::*;

use crate::config::{InvalidPixels, NetSpec};
use crate::error::{Result, shape_err};
use crate::loss::{cross_entropy, softmax};
#[cfg(feature = "candle-reference")]
use crate::model::ScoreNet;
use crate::net::{HostTensor, bias_name, layer_channels, seeded_parameters, take_parameters, weight_name};

/// Output columns per im2col band (rounded to whole image rows).
const BAND_COLUMNS: usize = 256;

/// One convolution layer: weight `cout × cin × k × k` row-major (candle/PyTorch layout) and bias `cout`.
#[derive(Clone, Debug, PartialEq)]
pub struct FastLayer {
    pub cin: usize,
    pub cout: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// The ScoreNet with plain `Vec<f32>` parameters and a hand-written forward/backward.
#[derive(Clone, Debug, PartialEq)]
pub struct FastNet {
    spec: NetSpec,
    layers: Vec<FastLayer>,
}

/// One network input: a map of the net's input channels (`cin × height × width`, channel after
/// channel) whose invalid pixels are already 0 in every channel (see
/// [`SimilarityMap::masked_input`](crate::SimilarityMap::masked_input)) and an optional validity
/// mask (`height × width`, 1 = valid, 0 = invalid) used by [`InvalidPixels::MaskedAverage`].
#[derive(Clone, Copy, Debug)]
pub struct MapInput<'a> {
    pub height: usize,
    pub width: usize,
    pub values: &'a [f32],
    pub valid: Option<&'a [f32]>,
}

impl MapInput<'_> {
    fn check(&self, channels: usize) -> Result<()> {
        let n = self.height * self.width;
        if n == 0 || self.values.len() != channels * n {
            return Err(shape_err(
                "fast-path map",
                format!("{} values ({channels} channels of {}x{}, h, w >= 1)", channels * n, self.height, self.width),
                self.values.len(),
            ));
        }
        if let Some(v) = self.valid
            && v.len() != n
        {
            return Err(shape_err("fast-path valid mask", n, v.len()));
        }
        Ok(())
    }
}

/// One query for [`FastNet::loss_and_grad`]: its candidates' maps and the target distribution `p`.
#[derive(Clone, Copy, Debug)]
pub struct QueryInput<'a> {
    pub maps: &'a [MapInput<'a>],
    pub target: &'a [f64],
}

/// Stored activations of one forward pass: `acts[0]` is the input, `acts[l + 1]` the output of layer
/// `l` (after its ReLU, when it has one).
struct Forward {
    acts: Vec<Vec<f32>>,
    score: f32,
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: used only to write disjoint column bands of one output buffer from several threads.
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}
impl SendPtr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

fn band_rows(w: usize) -> usize {
    (BAND_COLUMNS / w).max(1)
}

/// im2col of output rows `y0..y1`: `col[(c·k + ky)·k + kx][(y − y0)·w + x] = input[c][y + ky − p][x + kx − p]`
/// (0 outside the image), `p = k / 2`.
#[allow(clippy::too_many_arguments)]
fn im2col(input: &[f32], cin: usize, h: usize, w: usize, k: usize, y0: usize, y1: usize, col: &mut [f32]) {
    let p = (k / 2) as isize;
    let nc = (y1 - y0) * w;
    let wi = w as isize;
    for c in 0..cin {
        let plane = &input[c * h * w..(c + 1) * h * w];
        for ky in 0..k {
            for kx in 0..k {
                let row = &mut col[((c * k + ky) * k + kx) * nc..][..nc];
                let dx = kx as isize - p;
                let x_lo = (-dx).clamp(0, wi);
                let x_hi = (wi - dx).clamp(x_lo, wi);
                let (x_lo, x_hi) = (x_lo as usize, x_hi as usize);
                for y in y0..y1 {
                    let dst = &mut row[(y - y0) * w..(y - y0 + 1) * w];
                    let sy = y as isize + ky as isize - p;
                    if sy < 0 || sy >= h as isize {
                        dst.fill(0.0);
                        continue;
                    }
                    let src = &plane[sy as usize * w..(sy as usize + 1) * w];
                    dst[..x_lo].fill(0.0);
                    dst[x_hi..].fill(0.0);
                    if x_hi > x_lo {
                        let s0 = (x_lo as isize + dx) as usize;
                        dst[x_lo..x_hi].copy_from_slice(&src[s0..s0 + (x_hi - x_lo)]);
                    }
                }
            }
        }
    }
}

/// `out (cout × h·w) = conv(input (cin × h × w), weight (cout × cin·k²))`, stride 1, zero padding k/2,
/// no bias. Bands of rows run in parallel; each writes its own columns.
#[allow(clippy::too_many_arguments)]
fn conv2d(input: &[f32], cin: usize, h: usize, w: usize, k: usize, weight: &[f32], cout: usize, out: &mut [f32]) {
    let kk = cin * k * k;
    let n = h * w;
    assert!(input.len() == cin * n && weight.len() == cout * kk && out.len() == cout * n);
    let rows = band_rows(w);
    let optr = SendPtr(out.as_mut_ptr());
    (0..h.div_ceil(rows)).into_par_iter().for_each_init(Vec::new, |col: &mut Vec<f32>, bi| {
        let y0 = bi * rows;
        let y1 = (y0 + rows).min(h);
        let nc = (y1 - y0) * w;
        col.resize(kk * nc, 0.0);
        im2col(input, cin, h, w, k, y0, y1, col);
        if cout == 1 {
            // A 1-row GEMM would pad to the 8-row micro-kernel: accumulate the rows of `col` instead.
            // SAFETY: columns y0·w .. y0·w + nc of the single output plane, disjoint across bands.
            let dst = unsafe { std::slice::from_raw_parts_mut(optr.get().add(y0 * w), nc) };
            dst.fill(0.0);
            for (&wr, row) in weight.iter().zip(col.chunks_exact(nc)) {
                for (d, &c) in dst.iter_mut().zip(row) {
                    *d += wr * c;
                }
            }
            return;
        }
        // SAFETY: A is cout × kk (row stride kk), B is kk × nc (row stride nc), C is the cout × nc
        // block of `out` starting at column y0·w with row stride n; all in bounds (asserted above),
        // and bands write disjoint columns.
        unsafe {
            matrixmultiply::sgemm(
                cout,
                kk,
                nc,
                1.0,
                weight.as_ptr(),
                kk as isize,
                1,
                col.as_ptr(),
                nc as isize,
                1,
                0.0,
                optr.get().add(y0 * w),
                n as isize,
                1,
            );
        }
    });
}

/// `dw (cout × cin·k²) += dz (cout × h·w) · im2col(input)ᵀ`, band by band in order.
#[allow(clippy::too_many_arguments)]
fn conv2d_weight_grad(
    input: &[f32],
    cin: usize,
    h: usize,
    w: usize,
    k: usize,
    dz: &[f32],
    cout: usize,
    dw: &mut [f32],
    col: &mut Vec<f32>,
) {
    let kk = cin * k * k;
    let n = h * w;
    assert!(input.len() == cin * n && dz.len() == cout * n && dw.len() == cout * kk);
    let rows = band_rows(w);
    for y0 in (0..h).step_by(rows) {
        let y1 = (y0 + rows).min(h);
        let nc = (y1 - y0) * w;
        col.resize(kk * nc, 0.0);
        im2col(input, cin, h, w, k, y0, y1, col);
        if cout == 1 {
            // 1-row case: one dot product per row of `col` (see `conv2d`).
            let g = &dz[y0 * w..y0 * w + nc];
            for (d, row) in dw.iter_mut().zip(col.chunks_exact(nc)) {
                *d += dot(g, row);
            }
            continue;
        }
        // SAFETY: A is the cout × nc block of dz at column y0·w (row stride n); B = colᵀ is nc × kk
        // (row stride 1, column stride nc); C = dw is cout × kk; all in bounds (asserted above).
        unsafe {
            matrixmultiply::sgemm(
                cout,
                nc,
                kk,
                1.0,
                dz.as_ptr().add(y0 * w),
                n as isize,
                1,
                col.as_ptr(),
                1,
                nc as isize,
                1.0,
                dw.as_mut_ptr(),
                kk as isize,
                1,
            );
        }
    }
}

/// `Σ a_i b_i` in f32 with 8 interleaved partial sums (vectorisable), combined in a fixed order.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7])) + tail
}

/// Mean of `x` (or masked mean `Σ x·v / max(Σ v, 1)`), accumulated in f64.
fn pool(x: &[f32], valid: Option<&[f32]>, mode: InvalidPixels) -> f32 {
    match (valid, mode) {
        (Some(v), InvalidPixels::MaskedAverage) => {
            let s: f64 = x.iter().zip(v).map(|(&a, &m)| f64::from(a) * f64::from(m)).sum();
            let c: f64 = v.iter().map(|&m| f64::from(m)).sum();
            (s / c.max(1.0)) as f32
        }
        _ => (x.iter().map(|&a| f64::from(a)).sum::<f64>() / x.len() as f64) as f32,
    }
}

impl FastNet {
    /// The seeded initial weights of [`crate::net::seeded_parameters`] (those of the candle
    /// `ScoreNet::new_seeded` in f32).
    pub fn new_seeded(spec: NetSpec, seed: u64) -> Result<Self> {
        Self::from_tensors(spec, &seeded_parameters(&spec, seed)?, "seeded initialisation")
    }

    /// Builds a network from named tensors (`conv{i}.weight` `cout × cin × k × k`, `conv{i}.bias`
    /// `cout`); a missing tensor or a wrong shape is an error naming it and `source_name`.
    pub fn from_tensors(spec: NetSpec, tensors: &HashMap<String, HostTensor>, source_name: &str) -> Result<Self> {
        let params = take_parameters(&spec, tensors, source_name)?;
        let layers = layer_channels(&spec)
            .into_iter()
            .zip(params.chunks_exact(2))
            .map(|((cin, cout), wb)| FastLayer { cin, cout, weight: wb[0].data.clone(), bias: wb[1].data.clone() })
            .collect();
        Ok(Self { spec, layers })
    }

    /// Parameters as named f32 tensors (`conv{i}.weight` `cout × cin × k × k`, `conv{i}.bias`),
    /// layer by layer, weight then bias.
    pub fn named_tensors(&self) -> Vec<(String, HostTensor)> {
        let k = self.spec.kernel_size;
        let mut out = Vec::with_capacity(2 * self.layers.len());
        for (i, l) in self.layers.iter().enumerate() {
            out.push((weight_name(i), HostTensor { shape: vec![l.cout, l.cin, k, k], data: l.weight.clone() }));
            out.push((bias_name(i), HostTensor { shape: vec![l.cout], data: l.bias.clone() }));
        }
        out
    }

    /// Copies the parameters of a candle network (converted to f32).
    #[cfg(feature = "candle-reference")]
    pub fn from_score_net(net: &ScoreNet) -> Result<Self> {
        let tensors = net
            .named_tensors()
            .into_iter()
            .map(|(n, t)| {
                let shape = t.dims().to_vec();
                Ok((n, HostTensor { shape, data: t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()? }))
            })
            .collect::<Result<HashMap<_, _>>>()?;
        Self::from_tensors(net.spec(), &tensors, "candle network")
    }

    /// A candle `ScoreNet` (f32) with these parameters.
    #[cfg(feature = "candle-reference")]
    pub fn to_score_net(&self) -> Result<ScoreNet> {
        let tensors = self
            .named_tensors()
            .into_iter()
            .map(|(n, t)| Ok((n, Tensor::from_vec(t.data, t.shape, &candle_core::Device::Cpu)?)))
            .collect::<Result<HashMap<String, Tensor>>>()?;
        ScoreNet::from_tensors(self.spec, &tensors, "fast net", DType::F32)
    }

    /// Architecture.
    pub fn spec(&self) -> NetSpec {
        self.spec
    }

    /// Channels of the input (the first layer's `cin`).
    pub fn input_channels(&self) -> usize {
        self.spec.input_channels
    }

    /// The layers.
    pub fn layers(&self) -> &[FastLayer] {
        &self.layers
    }

    /// Number of scalar parameters.
    pub fn num_params(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len() + l.bias.len()).sum()
    }

    /// All parameters flattened as conv0.weight, conv0.bias, conv1.weight, … (the gradient layout).
    pub fn params_flat(&self) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.num_params());
        for l in &self.layers {
            v.extend_from_slice(&l.weight);
            v.extend_from_slice(&l.bias);
        }
        v
    }

    /// Overwrites the parameters from the layout of [`FastNet::params_flat`].
    pub fn set_params_flat(&mut self, flat: &[f32]) -> Result<()> {
        if flat.len() != self.num_params() {
            return Err(shape_err("flat parameters", self.num_params(), flat.len()));
        }
        let mut o = 0;
        for l in &mut self.layers {
            let nw = l.weight.len();
            l.weight.copy_from_slice(&flat[o..o + nw]);
            o += nw;
            let nb = l.bias.len();
            l.bias.copy_from_slice(&flat[o..o + nb]);
            o += nb;
        }
        Ok(())
    }

    fn relu_after(&self, l: usize) -> bool {
        l + 1 < self.layers.len() || self.spec.relu_after_last
    }

    fn forward_acts(&self, x: &MapInput) -> Forward {
        let (h, w, k) = (x.height, x.width, self.spec.kernel_size);
        let n = h * w;
        let mut acts = Vec::with_capacity(self.layers.len() + 1);
        acts.push(x.values.to_vec());
        for (l, layer) in self.layers.iter().enumerate() {
            let mut out = vec![0f32; layer.cout * n];
            conv2d(&acts[l], layer.cin, h, w, k, &layer.weight, layer.cout, &mut out);
            let relu = self.relu_after(l);
            for (plane, &b) in out.chunks_exact_mut(n).zip(&layer.bias) {
                for v in plane {
                    *v += b;
                    if relu && *v <= 0.0 {
                        *v = 0.0;
                    }
                }
            }
            acts.push(out);
        }
        let score = pool(acts.last().map_or(&[][..], |a| a.as_slice()), x.valid, self.spec.invalid_pixels);
        Forward { acts, score }
    }

    /// Score of one map.
    pub fn score(&self, x: &MapInput) -> Result<f32> {
        x.check(self.input_channels())?;
        Ok(self.forward_acts(x).score)
    }

    /// Kernels flipped and transposed for the input gradient: `wf[c][o][ky][kx] = w[o][c][k−1−ky][k−1−kx]`.
    fn flipped_weights(&self) -> Vec<Vec<f32>> {
        let k = self.spec.kernel_size;
        self.layers
            .iter()
            .map(|l| {
                let mut f = vec![0f32; l.weight.len()];
                for o in 0..l.cout {
                    for c in 0..l.cin {
                        for ky in 0..k {
                            for kx in 0..k {
                                f[((c * l.cout + o) * k + ky) * k + kx] =
                                    l.weight[((o * l.cin + c) * k + (k - 1 - ky)) * k + (k - 1 - kx)];
                            }
                        }
                    }
                }
                f
            })
            .collect()
    }

    /// Gradient of `ds · score(x)` w.r.t. all parameters (flat layout).
    fn backward(&self, x: &MapInput, fwd: &Forward, ds: f64, flipped: &[Vec<f32>]) -> Vec<f32> {
        let (h, w, k) = (x.height, x.width, self.spec.kernel_size);
        let n = h * w;
        let mut grad = vec![0f32; self.num_params()];
        let mut offsets = Vec::with_capacity(self.layers.len());
        let mut o = 0;
        for l in &self.layers {
            offsets.push(o);
            o += l.weight.len() + l.bias.len();
        }
        // d score / d (last output) per pixel.
        let mut da: Vec<f32> = match (x.valid, self.spec.invalid_pixels) {
            (Some(v), InvalidPixels::MaskedAverage) => {
                let c: f64 = v.iter().map(|&m| f64::from(m)).sum();
                let g = ds / c.max(1.0);
                v.iter().map(|&m| (g * f64::from(m)) as f32).collect()
            }
            _ => vec![(ds / n as f64) as f32; n],
        };
        let mut col = Vec::new();
        for l in (0..self.layers.len()).rev() {
            let layer = &self.layers[l];
            let mut dz = da;
            if self.relu_after(l) {
                for (g, &a) in dz.iter_mut().zip(&fwd.acts[l + 1]) {
                    if a <= 0.0 {
                        *g = 0.0;
                    }
                }
            }
            let nw = layer.weight.len();
            let (gw, gb) = grad[offsets[l]..offsets[l] + nw + layer.cout].split_at_mut(nw);
            conv2d_weight_grad(&fwd.acts[l], layer.cin, h, w, k, &dz, layer.cout, gw, &mut col);
            for (b, plane) in gb.iter_mut().zip(dz.chunks_exact(n)) {
                *b = plane.iter().map(|&g| f64::from(g)).sum::<f64>() as f32;
            }
            if l == 0 {
                break;
            }
            let mut dx = vec![0f32; layer.cin * n];
            conv2d(&dz, layer.cout, h, w, k, &flipped[l], layer.cin, &mut dx);
            da = dx;
        }
        grad
    }

    /// Loss and gradient of one optimiser step: the mean over `queries` of the per-query
    /// cross-entropy `−Σ_i p_i log softmax(s)_i`. Returns the per-query losses (f64, from the f32
    /// scores) and the gradient of the mean in the flat layout of [`FastNet::params_flat`].
    ///
    /// All candidates of all queries are run forward in parallel, then backward in parallel; the
    /// per-candidate gradients are summed in (query, candidate) order.
    pub fn loss_and_grad(&self, queries: &[QueryInput]) -> Result<(Vec<f64>, Vec<f32>)> {
        let mut flat: Vec<(usize, &MapInput)> = Vec::new();
        for (qi, q) in queries.iter().enumerate() {
            if q.maps.is_empty() || q.maps.len() != q.target.len() {
                return Err(shape_err(&format!("query {qi} maps vs target"), q.target.len(), q.maps.len()));
            }
            for m in q.maps {
                m.check(self.input_channels())?;
                flat.push((qi, m));
            }
        }
        let fwds: Vec<Forward> = flat.par_iter().map(|(_, m)| self.forward_acts(m)).collect();
        let nb = queries.len() as f64;
        let (mut losses, mut ds) = (Vec::with_capacity(queries.len()), Vec::with_capacity(flat.len()));
        let mut at = 0;
        for q in queries {
            let s: Vec<f64> = fwds[at..at + q.maps.len()].iter().map(|f| f64::from(f.score)).collect();
            losses.push(cross_entropy(&s, q.target)?);
            ds.extend(softmax(&s).iter().zip(q.target).map(|(ph, p)| (ph - p) / nb));
            at += q.maps.len();
        }
        let flipped = self.flipped_weights();
        let grads: Vec<Vec<f32>> =
            flat.par_iter().zip(&fwds).zip(&ds).map(|(((_, m), f), &d)| self.backward(m, f, d, &flipped)).collect();
        let mut total = vec![0f32; self.num_params()];
        for g in &grads {
            for (t, v) in total.iter_mut().zip(g) {
                *t += v;
            }
        }
        Ok((losses, total))
    }
}

/// Adam with decoupled weight decay, on the flat parameter layout. The update is PyTorch's Adam
/// formula with bias correction, written as candle's `AdamW` computes it (in f32, scalars in f64
/// cast to f32): `m ← β1·m + (1−β1)·g`, `v ← β2·v + (1−β2)·g²`, `θ ← θ·(1 − lr·wd) − lr · m̂ / (√v̂ + ε)`
/// with `m̂ = m / (1 − β1^t)`, `v̂ = v / (1 − β2^t)`.
#[derive(Clone, Debug)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    step: i32,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// Fresh state for `n` parameters.
    pub fn new(n: usize, lr: f64, beta1: f64, beta2: f64, eps: f64, weight_decay: f64) -> Self {
        Self { lr, beta1, beta2, eps, weight_decay, step: 0, m: vec![0.0; n], v: vec![0.0; n] }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> i32 {
        self.step
    }

    /// One update of `params` with `grad` (same length as the state).
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) -> Result<()> {
        if params.len() != self.m.len() || grad.len() != self.m.len() {
            return Err(shape_err("adam params/grad", self.m.len(), format!("{} / {}", params.len(), grad.len())));
        }
        self.step += 1;
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let (ob1, ob2) = ((1.0 - self.beta1) as f32, (1.0 - self.beta2) as f32);
        let scale_m = (1.0 / (1.0 - self.beta1.powi(self.step))) as f32;
        let scale_v = (1.0 / (1.0 - self.beta2.powi(self.step))) as f32;
        let decay = (1.0 - self.lr * self.weight_decay) as f32;
        let (lr, eps) = (self.lr as f32, self.eps as f32);
        for (((p, &g), m), v) in params.iter_mut().zip(grad).zip(&mut self.m).zip(&mut self.v) {
            *m = *m * b1 + g * ob1;
            *v = *v * b2 + (g * g) * ob2;
            let m_hat = *m * scale_m;
            let v_hat = *v * scale_v;
            *p = *p * decay - (m_hat / (v_hat.sqrt() + eps)) * lr;
        }
        Ok(())
    }
}
