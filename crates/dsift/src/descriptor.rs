//! Descriptor normalisation as `vl_dsift` does it, `vl_phow`'s quantisation and contrast
//! zeroing, RootSIFT and the descriptor distance.
//!
//! The per-descriptor sums (mass, squared norms) are sequential over the 128 bins in VLFeat's
//! order; they run over blocks of descriptors side by side so the compiler can vectorise
//! across descriptors without reassociating any sum.

use crate::vlmath::{EPSILON_F32, fast_sqrt};
use crate::{DESCRIPTOR_LEN, DsiftConfig, NUM_BINS_XY, bin_offset};

/// Descriptors normalised side by side.
pub(crate) const LANES: usize = 8;
/// VLFeat clamps normalised descriptor entries at this value before renormalising.
const CLAMP: f32 = 0.2;
/// `vl_phow` converts descriptors to uint8 as `min(255, 512 x)`.
const U8_SCALE: f32 = 512.0;
const U8_MAX: f32 = 255.0;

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
/// `blk[bin * LANES + lane]`. Returns (contrast, descriptors).
#[inline(always)]
pub(crate) fn finish(
    n_frames: usize,
    cfg: &DsiftConfig,
    mut fill: impl FnMut(usize, usize, &mut [f32]),
) -> (Vec<f32>, Vec<f32>) {
    let frame_size = cfg.frame_size();
    // C: `float normConstant = frameSizeX * frameSizeY`.
    let norm_constant = (frame_size * frame_size) as f32;
    let mut contrast = vec![0.0f32; n_frames];
    let mut out = Vec::with_capacity(n_frames * DESCRIPTOR_LEN);
    let mut one = [0.0f32; DESCRIPTOR_LEN];
    let mut blk = vec![0.0f32; DESCRIPTOR_LEN * LANES];

    for f0 in (0..n_frames).step_by(LANES) {
        let lanes = LANES.min(n_frames - f0);
        if lanes < LANES {
            blk.fill(0.0);
        }
        fill(f0, lanes, &mut blk);

        let mut mass = [0.0f32; LANES];
        for row in blk.chunks_exact(LANES) {
            for l in 0..LANES {
                mass[l] += row[l];
            }
        }
        for m in &mut mass {
            *m /= norm_constant;
        }
        normalise_l2(&mut blk);
        for v in blk.iter_mut() {
            if *v > CLAMP {
                *v = CLAMP;
            }
        }
        normalise_l2(&mut blk);

        let mut keep = [0.0f32; LANES];
        for l in 0..lanes {
            contrast[f0 + l] = mass[l];
            keep[l] = if (mass[l] as f64) < cfg.contrast_threshold { 0.0 } else { 1.0 };
        }
        for row in blk.chunks_exact_mut(LANES) {
            for (v, &k) in row.iter_mut().zip(&keep) {
                let x = U8_SCALE * *v;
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
                *v = if k != 0.0 { x } else { 0.0 };
            }
        }
        if cfg.root_sift {
            let mut l1 = [0.0f32; LANES];
            for row in blk.chunks_exact(LANES) {
                for l in 0..LANES {
                    l1[l] += row[l].abs();
                }
            }
            // x / (l1 + eps) as a product with the reciprocal: RootSIFT is not part of the
            // VLFeat-exact pipeline, and the divide would be the costliest step here.
            for s in &mut l1 {
                *s = 1.0 / (*s + cfg.root_sift_eps);
            }
            for row in blk.chunks_exact_mut(LANES) {
                for (v, &s) in row.iter_mut().zip(&l1) {
                    *v = (*v * s).sqrt();
                }
            }
        }
        for l in 0..lanes {
            for (o, row) in one.iter_mut().zip(blk.chunks_exact(LANES)) {
                *o = row[l];
            }
            out.extend_from_slice(&one);
        }
    }
    (contrast, out)
}

/// `_vl_dsift_normalize_histogram` on every lane of a block.
#[inline(always)]
fn normalise_l2(blk: &mut [f32]) {
    let mut norm = [0.0f32; LANES];
    for row in blk.chunks_exact(LANES) {
        for l in 0..LANES {
            norm[l] += row[l] * row[l];
        }
    }
    for n in &mut norm {
        *n = fast_sqrt(*n) + EPSILON_F32;
    }
    for row in blk.chunks_exact_mut(LANES) {
        for (v, &n) in row.iter_mut().zip(&norm) {
            *v /= n;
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

#[cfg(test)]
mod tests {
    use super::*;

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
