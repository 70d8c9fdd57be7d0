//! The non-'Fast' spatial binning: VLFeat's per-bin Gaussian-weighted separable kernels.
//!
//! With `fast = false`, `vl_dsift` weights the bilinear (triangular) spatial kernel of each
//! of the 4 x 4 bins by the Gaussian window and convolves every orientation plane with it
//! (`vl_imconvcol_vf`, columns then rows, padding by continuity). This module evaluates those
//! convolutions only where the grid samples them, with the same tap order as VLFeat.

use crate::gradient::OrientedGradients;
use crate::{NUM_BINS_XY, NUM_ORIENTATIONS, bin_offset};

const NT: usize = NUM_ORIENTATIONS;

/// `_vl_dsift_new_kernel`: the Gaussian-weighted triangular kernel of bin `bin_index`,
/// `2 bin_size - 1` taps for offsets `-bin_size + 1 ..= bin_size - 1`.
pub(crate) fn bin_kernel(bin_size: usize, bin_index: usize, window_size: f64) -> Vec<f32> {
    let bs = bin_size as f32;
    let delta = bs * bin_offset(bin_index);
    let sigma = bs * window_size as f32;
    let r = bin_size as i64 - 1;
    (-r..=r)
        .map(|x| {
            let xf = x as f32;
            let z = (xf - delta) / sigma;
            (1.0 - xf.abs() / bs) * (-0.5f32 * z * z).exp()
        })
        .collect()
}

/// Raw (unnormalised) descriptors, `out[frame * 128 + bin]`, for the Gaussian window.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn gaussian_binning(
    grads: &OrientedGradients,
    width: usize,
    height: usize,
    bin_size: usize,
    step: usize,
    num_x: usize,
    num_y: usize,
    window_size: f64,
) -> Vec<f32> {
    let n = width * height;
    // Materialise the orientation planes: plane t at planes[t * n ..].
    let mut planes = vec![0.0f32; NT * n];
    for p in 0..n {
        let b = grads.bin[p] as usize;
        planes[b * n + p] = grads.w_lo[p];
        planes[((b + 1) % NT) * n + p] = grads.w_hi[p];
    }
    let kernels: Vec<Vec<f32>> = (0..NUM_BINS_XY).map(|b| bin_kernel(bin_size, b, window_size)).collect();
    let half = bin_size - 1;
    let len = 2 * half + 1;
    let descr_len = NUM_BINS_XY * NUM_BINS_XY * NT;
    let mut out = vec![0.0f32; num_x * num_y * descr_len];
    let mut row = vec![0.0f32; width];
    let mut padded = vec![0.0f32; width + 2 * half];
    for (biny, yker) in kernels.iter().enumerate() {
        for t in 0..NT {
            let plane = &planes[t * n..(t + 1) * n];
            for j in 0..num_y {
                let y = j * step + biny * bin_size;
                // Column convolution at row y: taps from the top neighbour down, kernel reversed.
                row.fill(0.0);
                for k in 0..len {
                    let p = (y + k).saturating_sub(half).min(height - 1);
                    let c = yker[len - 1 - k];
                    for (a, &v) in row.iter_mut().zip(&plane[p * width..(p + 1) * width]) {
                        *a += v * c;
                    }
                }
                padded[..half].fill(row[0]);
                padded[half..half + width].copy_from_slice(&row);
                padded[half + width..].fill(row[width - 1]);
                for (binx, xker) in kernels.iter().enumerate() {
                    for i in 0..num_x {
                        let x = i * step + binx * bin_size;
                        let mut acc = 0.0f32;
                        for k in 0..len {
                            acc += padded[x + k] * xker[len - 1 - k];
                        }
                        let frame = j * num_x + i;
                        out[frame * descr_len + (biny * NUM_BINS_XY + binx) * NT + t] = acc;
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_peaks_at_zero_offset() {
        let k = bin_kernel(8, 1, 1.5);
        assert_eq!(k.len(), 15);
        let (imax, _) = k.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
        assert_eq!(imax, 7);
        assert!(k.iter().all(|&v| v >= 0.0));
    }
}
