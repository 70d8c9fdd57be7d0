//! Separable Gaussian smoothing reproducing VLFeat's two Gaussian smoothers bit for bit: the
//! C API's `vl_imsmooth_f` and the MATLAB/Octave MEX `vl_imsmooth` that `vl_phow` calls.
//!
//! Both convolve the buffer they are given along its columns first and along its rows second,
//! padding by continuity, accumulating each output tap by tap (from zero) from the top/left
//! neighbour to the bottom/right one; they differ only in the kernel ([`c_api_taps`],
//! [`mex_taps`]). The loops here keep that per-pixel order but run across whole rows, so the
//! compiler vectorises them without changing a single rounding.

/// Below this sigma the MEX `vl_imsmooth` returns its input unchanged.
pub(crate) const MEX_MIN_SIGMA: f64 = 0.01;

/// The normalised Gaussian taps `vl_imsmooth_f` uses for `sigma` (length `2 ceil(3 sigma) + 1`).
pub(crate) fn c_api_taps(sigma: f64) -> Vec<f32> {
    // The kernel of a non-positive sigma degenerates to the single tap 1 (a copy).
    let width = (sigma * 3.0).ceil().max(0.0) as usize;
    let mut taps = vec![0.0f32; 2 * width + 1];
    taps[width] = 1.0;
    let mut mass: f32 = 1.0;
    for i in 1..=width {
        let x = i as f64 / sigma;
        let g = (-0.5 * x * x).exp();
        // C: `T mass; double g; mass += g + g;` evaluates in double, stores in float.
        mass = (mass as f64 + (g + g)) as f32;
        taps[width - i] = g as f32;
        taps[width + i] = g as f32;
    }
    for t in &mut taps {
        *t /= mass;
    }
    taps
}

/// The normalised Gaussian taps of the MEX `vl_imsmooth` for `sigma`: half-width
/// `W = ceil(4 sigma)`, tap `j` (0-based, `2 W + 1` of them) is `exp(-z^2 / 2)` for
/// `z = (j - W) / (sigma + FLT_EPSILON)`, and the taps are divided by their float sum.
///
/// The rounding steps are the MEX's: `j - W` in float, divided in double and stored as a
/// float `z`; `z * z` in float, the exponential in double, stored as a float; the sum
/// accumulated in float from the first tap to the last.
pub(crate) fn mex_taps(sigma: f64) -> Vec<f32> {
    let half = (4.0 * sigma).ceil().max(0.0) as usize;
    let denom = sigma + f32::EPSILON as f64;
    let mut taps = Vec::with_capacity(2 * half + 1);
    let mut sum = 0.0f32;
    for j in 0..=2 * half {
        let offset = j as f32 - half as f32;
        let z = (offset as f64 / denom) as f32;
        let g = (-0.5 * (z * z) as f64).exp() as f32;
        taps.push(g);
        sum += g;
    }
    for t in &mut taps {
        *t /= sum;
    }
    taps
}

/// Smooths the `width x height` row-major image `img` with the symmetric kernel `taps`
/// (odd length), columns first.
///
/// `width` and `height` must be at least 1 and `img.len() == width * height`.
#[inline(always)]
pub(crate) fn smooth(img: &[f32], width: usize, height: usize, taps: &[f32]) -> Vec<f32> {
    let half = taps.len() / 2;
    let n_taps = taps.len();
    // Output = sum over j of input(position - half + j) * coef[j], j in increasing order.
    let coef: Vec<f32> = taps.iter().rev().copied().collect();
    let mut rows: Vec<&[f32]> = Vec::with_capacity(n_taps);

    // Pass 1: along columns, clamping the row index (padding by continuity).
    let mut tmp = vec![0.0f32; width * height];
    for (y, acc) in tmp.chunks_exact_mut(width).enumerate() {
        rows.clear();
        rows.extend((0..n_taps).map(|j| {
            let r = (y + j).saturating_sub(half).min(height - 1);
            &img[r * width..(r + 1) * width]
        }));
        weighted_sum(acc, &rows, &coef);
    }

    // Pass 2: along rows, on a copy of each row padded by continuity.
    let mut out = vec![0.0f32; width * height];
    let mut padded = vec![0.0f32; width + 2 * half];
    for (row, acc) in tmp.chunks_exact(width).zip(out.chunks_exact_mut(width)) {
        padded[..half].fill(row[0]);
        padded[half..half + width].copy_from_slice(row);
        padded[half + width..].fill(row[width - 1]);
        sliding_weighted_sum(acc, &padded, &coef);
    }
    out
}

/// Outputs computed together, kept in registers across all taps.
const CHUNK: usize = 32;

/// `acc[x] = ((0 + rows[0][x] c[0]) + rows[1][x] c[1]) + ...`, the taps added one by one in
/// order, as VLFeat accumulates each output; `CHUNK` outputs at a time, so the partial sums
/// stay in registers instead of going through memory once per tap.
#[inline(always)]
fn weighted_sum(acc: &mut [f32], rows: &[&[f32]], coef: &[f32]) {
    let n = acc.len();
    let mut x = 0;
    while x + CHUNK <= n {
        let mut a = [0.0f32; CHUNK];
        for (row, &c) in rows.iter().zip(coef) {
            let src = &row[x..x + CHUNK];
            for l in 0..CHUNK {
                a[l] += src[l] * c;
            }
        }
        acc[x..x + CHUNK].copy_from_slice(&a);
        x += CHUNK;
    }
    for (i, a) in acc.iter_mut().enumerate().skip(x) {
        let mut v = 0.0f32;
        for (row, &c) in rows.iter().zip(coef) {
            v += row[i] * c;
        }
        *a = v;
    }
}

/// [`weighted_sum`] with `rows[j] = &padded[j..]`: `acc[x] = sum_j padded[x + j] c[j]`.
#[inline(always)]
fn sliding_weighted_sum(acc: &mut [f32], padded: &[f32], coef: &[f32]) {
    let n = acc.len();
    let mut x = 0;
    while x + CHUNK <= n {
        let mut a = [0.0f32; CHUNK];
        for (j, &c) in coef.iter().enumerate() {
            let src = &padded[x + j..x + j + CHUNK];
            for l in 0..CHUNK {
                a[l] += src[l] * c;
            }
        }
        acc[x..x + CHUNK].copy_from_slice(&a);
        x += CHUNK;
    }
    for (i, a) in acc.iter_mut().enumerate().skip(x) {
        let mut v = 0.0f32;
        for (j, &c) in coef.iter().enumerate() {
            v += padded[i + j] * c;
        }
        *a = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_are_normalised_and_symmetric() {
        for (taps, len) in [(c_api_taps(8.0 / 6.0), 9), (mex_taps(8.0 / 6.0), 13)] {
            assert_eq!(taps.len(), len);
            let sum: f32 = taps.iter().sum();
            assert!((sum - 1.0).abs() < 1e-6);
            for i in 0..taps.len() {
                assert_eq!(taps[i], taps[taps.len() - 1 - i]);
            }
            // Peak in the middle, decreasing outwards.
            assert!(taps.windows(2).take(len / 2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn mex_taps_follow_the_gaussian() {
        let sigma = 8.0 / 6.0;
        let taps = mex_taps(sigma);
        let total: f64 = (-6..=6i32).map(|j| (-0.5 * (j as f64 / sigma).powi(2)).exp()).sum();
        for (j, &t) in (-6..=6i32).zip(&taps) {
            let want = (-0.5 * (j as f64 / sigma).powi(2)).exp() / total;
            assert!((t as f64 - want).abs() < 1e-6, "tap {j}: {t} vs {want}");
        }
    }

    #[test]
    fn constant_image_stays_constant() {
        let img = vec![0.25f32; 13 * 7];
        for taps in [c_api_taps(8.0 / 6.0), mex_taps(8.0 / 6.0)] {
            for v in smooth(&img, 13, 7, &taps) {
                assert!((v - 0.25).abs() < 1e-6);
            }
        }
    }
}
