//! Descriptor normalisation as `vl_dsift` does it, `vl_phow`'s quantisation and contrast
//! zeroing, RootSIFT and the descriptor distance.
//!
//! The per-descriptor sums (mass, squared norms) are sequential over the 128 bins in VLFeat's
//! order; they run over blocks of descriptors side by side so the compiler can vectorise
//! across descriptors without reassociating any sum.

use crate::vlmath::{EPSILON_F32, fast_sqrt};
use crate::{DESCRIPTOR_LEN, DsiftConfig, DsiftReference, NUM_BINS_XY, NUM_ORIENTATIONS, bin_offset};

/// Descriptors normalised side by side.
pub(crate) const LANES: usize = 8;
/// VLFeat clamps normalised descriptor entries at this value before renormalising.
const CLAMP: f32 = 0.2;
/// `vl_phow` converts descriptors to uint8 as `min(255, 512 x)`.
const U8_SCALE: f32 = 512.0;
const U8_MAX: f32 = 255.0;

/// Where each bin of a descriptor VLFeat computed on the transposed image goes in ours.
///
/// On the transposed image VLFeat's x axis is our y and its y axis our x, so its spatial bin
/// `(bx', by')` is our `(by', bx')`: its bin index `(bx * 4 + by) * 8 + t'` in our spatial
/// bins `bx, by`. Its angle is `atan2` of our (x, y) gradient with the arguments swapped, the
/// reflection `pi/2 - angle`, which maps its orientation bin centre `t' * 45` degrees to ours,
/// `t = (2 - t') mod 8`. This is the rearrangement the `vl_dsift` MEX applies to every
/// descriptor before returning it. It is its own inverse (a test checks), so it also gives,
/// for each of our bins, VLFeat's.
pub(crate) const TRANSPOSED_BIN_TARGETS: [u8; DESCRIPTOR_LEN] = {
    let mut targets = [0u8; DESCRIPTOR_LEN];
    let (nb, nt) = (NUM_BINS_XY, NUM_ORIENTATIONS);
    let mut by = 0;
    while by < nb {
        let mut bx = 0;
        while bx < nb {
            let mut t = 0;
            while t < nt {
                let theirs = (bx * nb + by) * nt + t;
                let ours = (by * nb + bx) * nt + (nt / 4 + nt - t) % nt;
                targets[theirs] = ours as u8;
                t += 1;
            }
            bx += 1;
        }
        by += 1;
    }
    targets
};

/// Our bins in the order VLFeat sums them: 0, 1, 2, ... for the C API; for `vl_phow`
/// (VLFeat on the transposed image), our index of VLFeat's bin 0, 1, 2, ...
#[inline(always)]
fn vlfeat_bin_order(reference: DsiftReference) -> &'static [u8; DESCRIPTOR_LEN] {
    const IDENTITY: [u8; DESCRIPTOR_LEN] = {
        let mut v = [0u8; DESCRIPTOR_LEN];
        let mut i = 0;
        while i < DESCRIPTOR_LEN {
            v[i] = i as u8;
            i += 1;
        }
        v
    };
    match reference {
        DsiftReference::VlPhow => &TRANSPOSED_BIN_TARGETS,
        DsiftReference::CApi => &IDENTITY,
    }
}

/// `_vl_dsift_get_bin_window_mean`: the mean of the Gaussian window over bin `bin_index`.
fn bin_window_mean(bin_size: usize, bin_index: usize, window_size: f64) -> f32 {
    let bs = bin_size as f32;
    let delta = bs * bin_offset(bin_index);
    let sigma = bs * window_size as f32;
    let r = bin_size as i64 - 1;
    let mut acc = 0.0f32;
    for x in -r..=r {
        let z = (x as f32 - delta) / sigma;
        acc += (-0.5f32 * z * z).exp();
    }
    acc / (2 * bin_size - 1) as f32
}

/// The flat window's per-bin weights `w[biny * 4 + binx]`, including the `bin_size` factor
/// that turns VLFeat's unit-integral triangular kernel into a unit-height one.
pub(crate) fn flat_window_weights(bin_size: usize, window_size: f64) -> [f32; 16] {
    let mut w = [0.0f32; NUM_BINS_XY * NUM_BINS_XY];
    for biny in 0..NUM_BINS_XY {
        let wy = bin_window_mean(bin_size, biny, window_size) * bin_size as f32;
        for binx in 0..NUM_BINS_XY {
            let wx = bin_window_mean(bin_size, binx, window_size) * bin_size as f32;
            w[biny * NUM_BINS_XY + binx] = wx * wy;
        }
    }
    w
}

/// Normalises raw descriptors and applies the configured quantisation, contrast zeroing and
/// RootSIFT. `fill(f0, lanes, blk)` writes the raw values of frames `f0 .. f0 + lanes` as
/// `blk[bin * LANES + lane]`. Returns (contrast, descriptors): the descriptors one after the
/// other, or with `blocked` the blocks as they are (`n_frames` rounded up to `LANES` frames,
/// padding lanes unspecified).
#[inline(always)]
pub(crate) fn finish(
    n_frames: usize,
    cfg: &DsiftConfig,
    blocked: bool,
    mut fill: impl FnMut(usize, usize, &mut [f32]),
) -> (Vec<f32>, Vec<f32>) {
    let mut contrast = vec![0.0f32; n_frames];
    let mut out = Vec::with_capacity(n_frames.div_ceil(LANES) * LANES * DESCRIPTOR_LEN);
    let mut blk = Block::new();
    let mut one_by_one = [0.0f32; DESCRIPTOR_LEN * LANES];

    for f0 in (0..n_frames).step_by(LANES) {
        let lanes = LANES.min(n_frames - f0);
        let mass = blk.compute(f0, lanes, cfg, &mut fill);
        contrast[f0..f0 + lanes].copy_from_slice(&mass[..lanes]);
        if blocked {
            out.extend_from_slice(&blk.values);
        } else {
            transpose_block(&blk.values, &mut one_by_one);
            out.extend_from_slice(&one_by_one[..lanes * DESCRIPTOR_LEN]);
        }
    }
    (contrast, out)
}

/// One block of `LANES` descriptors, `values[bin * LANES + lane]`.
pub(crate) struct Block {
    pub values: Vec<f32>,
}

impl Block {
    pub fn new() -> Block {
        Block { values: vec![0.0f32; DESCRIPTOR_LEN * LANES] }
    }

    /// Fills the block with frames `f0 .. f0 + lanes` (`fill` as in [`finish`], bins in our
    /// order; the other lanes are zero) and finishes them. Each lane goes through VLFeat's
    /// steps in VLFeat's order (mass, L2 normalisation, clamp, L2 normalisation,
    /// quantisation, then RootSIFT), the sums of the raw and the clamped histogram running
    /// over the bins in VLFeat's order ([`vlfeat_bin_order`]); RootSIFT's L1 mass, not
    /// VLFeat's, sums in ours. Steps that read the values once are fused into one sweep over
    /// the block, which changes no operation and no sum order. Returns the lanes' contrast
    /// (mass).
    #[inline(always)]
    pub fn compute(
        &mut self,
        f0: usize,
        lanes: usize,
        cfg: &DsiftConfig,
        fill: &mut impl FnMut(usize, usize, &mut [f32]),
    ) -> [f32; LANES] {
        let order = vlfeat_bin_order(cfg.reference);
        let blk = &mut self.values[..];
        if lanes < LANES {
            blk.fill(0.0);
        }
        fill(f0, lanes, blk);
        let frame_size = cfg.frame_size();
        // C: `float normConstant = frameSizeX * frameSizeY`.
        let norm_constant = (frame_size * frame_size) as f32;

        // Mass and squared norm of the raw histogram.
        let mut mass = [0.0f32; LANES];
        let mut norm = [0.0f32; LANES];
        for &bin in order {
            let row = &blk[bin as usize * LANES..][..LANES];
            for l in 0..LANES {
                mass[l] += row[l];
                norm[l] += row[l] * row[l];
            }
        }
        for m in &mut mass {
            *m /= norm_constant;
        }
        // `_vl_dsift_normalize_histogram`, the clamp, and the squared norm of the result.
        let div = norm.map(l2_divisor);
        let mut norm = [0.0f32; LANES];
        for &bin in order {
            let row = &mut blk[bin as usize * LANES..][..LANES];
            for l in 0..LANES {
                let v = row[l] / div[l];
                // A select written unconditionally (a conditional store becomes a slow
                // masked store).
                let v = if v > CLAMP { CLAMP } else { v };
                row[l] = v;
                norm[l] += v * v;
            }
        }
        // Second normalisation, uint8 conversion, contrast zeroing, and the L1 mass
        // RootSIFT divides by.
        let div = norm.map(l2_divisor);
        let mut keep = [false; LANES];
        for l in 0..lanes {
            keep[l] = (mass[l] as f64) >= cfg.contrast_threshold;
        }
        let mut l1 = [0.0f32; LANES];
        for row in blk.chunks_exact_mut(LANES) {
            for l in 0..LANES {
                let x = U8_SCALE * (row[l] / div[l]);
                let x = if x < U8_MAX { x } else { U8_MAX };
                // Truncation toward zero, as C's (vl_uint8) cast of the values VLFeat produces
                // (0 <= x <= 255, or a tiny negative rounding residue that becomes 0).
                let x = if !cfg.quantize_u8 {
                    x
                } else if x > 0.0 {
                    x.trunc()
                } else {
                    0.0
                };
                let x = if keep[l] { x } else { 0.0 };
                row[l] = x;
                l1[l] += x.abs();
            }
        }
        if cfg.root_sift {
            // x / (l1 + eps) as a product with the reciprocal: RootSIFT is not part of the
            // VLFeat-exact pipeline, and the divide would be the costliest step here.
            let s = l1.map(|v| 1.0 / (v + cfg.root_sift_eps));
            for row in blk.chunks_exact_mut(LANES) {
                for l in 0..LANES {
                    row[l] = (row[l] * s[l]).sqrt();
                }
            }
        }
        mass
    }
}

/// `vl_fast_sqrt_f(norm) + VL_EPSILON_F`, the divisor of `_vl_dsift_normalize_histogram`.
#[inline(always)]
fn l2_divisor(norm: f32) -> f32 {
    fast_sqrt(norm) + EPSILON_F32
}

/// Rewrites a block (`blk[bin * LANES + lane]`) as consecutive descriptors
/// (`out[lane * DESCRIPTOR_LEN + bin]`), in 8 x 8 tiles.
#[inline(always)]
pub(crate) fn transpose_block(blk: &[f32], out: &mut [f32; DESCRIPTOR_LEN * LANES]) {
    const T: usize = 8;
    for (bt, tile) in blk.chunks_exact(T * LANES).enumerate() {
        let mut t = [[0.0f32; T]; LANES];
        for (l, col) in t.iter_mut().enumerate() {
            for (b, v) in col.iter_mut().enumerate() {
                *v = tile[b * LANES + l];
            }
        }
        for (l, col) in t.iter().enumerate() {
            out[l * DESCRIPTOR_LEN + bt * T..][..T].copy_from_slice(col);
        }
    }
}

fn root_sift_one(d: &mut [f32], eps: f32) {
    let l1: f32 = d.iter().map(|v| v.abs()).sum();
    let denom = l1 + eps;
    for v in d {
        *v = (*v / denom).sqrt();
    }
}

/// RootSIFT in place on consecutive descriptors of [`DESCRIPTOR_LEN`] values:
/// `x <- sqrt(x / (sum |x| + eps))` (InLoc's `relja_rootsift` with `eps = 1e-12`).
///
/// A non-zero, non-negative descriptor becomes L2-unit; a zero descriptor stays zero. A
/// trailing partial descriptor (length not a multiple of 128) is normalised on its own.
pub fn root_sift(descriptors: &mut [f32], eps: f32) {
    for d in descriptors.chunks_mut(DESCRIPTOR_LEN) {
        root_sift_one(d, eps);
    }
}

/// Euclidean distance between two descriptors (over the shorter length if they differ).
pub fn descriptor_distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt()
}

/// Dot product of two descriptors (over the shorter length if they differ), summed in bin
/// order as `Iterator::sum` does.
pub fn descriptor_dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>()
}

/// [`descriptor_distance`] and [`descriptor_dot`] of the `BLOCK_LANES` descriptor pairs of two
/// blocks of a [`BlockedDescriptors`](crate::BlockedDescriptors) layout, bit-identical to
/// calling them pair by pair: every lane sums its terms in bin order from -0.0, as
/// `Iterator::sum` does; the lanes run side by side, so the sums vectorise.
///
/// Both slices must hold `DESCRIPTOR_LEN * BLOCK_LANES` values.
#[inline]
pub fn block_distances_and_dots(a: &[f32], b: &[f32]) -> ([f32; LANES], [f32; LANES]) {
    let (a, b) = (&a[..DESCRIPTOR_LEN * LANES], &b[..DESCRIPTOR_LEN * LANES]);
    let mut dist = [-0.0f32; LANES];
    let mut dot = [-0.0f32; LANES];
    for (ra, rb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            let (x, y) = (ra[l], rb[l]);
            dist[l] += (x - y) * (x - y);
            dot[l] += x * y;
        }
    }
    (dist.map(f32::sqrt), dot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposed_bin_targets_are_a_permutation_and_an_involution() {
        let mut seen = [false; DESCRIPTOR_LEN];
        for (theirs, &ours) in TRANSPOSED_BIN_TARGETS.iter().enumerate() {
            assert!(!seen[ours as usize]);
            seen[ours as usize] = true;
            // Transposing twice is the identity (t -> 2 - t is its own inverse).
            assert_eq!(TRANSPOSED_BIN_TARGETS[ours as usize] as usize, theirs);
        }
        // VLFeat's bin (its y 1, its x 2, orientation 0: along its x axis, which is our y
        // axis) is our spatial bin (x 1, y 2) with orientation 2 (90 degrees, pointing down).
        let theirs = (NUM_BINS_XY + 2) * NUM_ORIENTATIONS;
        assert_eq!(TRANSPOSED_BIN_TARGETS[theirs] as usize, (2 * NUM_BINS_XY + 1) * NUM_ORIENTATIONS + 2);
    }

    #[test]
    fn window_means_are_symmetric_and_below_one() {
        let m: Vec<f32> = (0..4).map(|b| bin_window_mean(8, b, 1.5)).collect();
        assert!((m[0] - m[3]).abs() < 1e-6);
        assert!((m[1] - m[2]).abs() < 1e-6);
        assert!(m[1] > m[0] && m[1] < 1.0);
    }

    #[test]
    fn root_sift_is_l2_unit() {
        let mut d: Vec<f32> = (0..DESCRIPTOR_LEN).map(|i| (i % 17) as f32).collect();
        root_sift(&mut d, 1e-12);
        let n: f32 = d.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-5);
        let mut z = vec![0.0f32; DESCRIPTOR_LEN];
        root_sift(&mut z, 1e-12);
        assert!(z.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn distance_is_euclidean() {
        assert_eq!(descriptor_distance(&[0.0, 3.0], &[4.0, 0.0]), 5.0);
    }
}
