//! Separable Gaussian smoothing reproducing VLFeat's `vl_imsmooth_f` bit for bit.
//!
//! VLFeat builds a float kernel of half-width `ceil(3 sigma)` (taps from double `exp`, mass
//! accumulated in float), convolves the columns first and the rows second, padding by
//! continuity, accumulating each output tap by tap from the top/left neighbour to the
//! bottom/right one. The loops here keep that per-pixel order but run across whole rows, so
//! the compiler vectorises them without changing a single rounding.

/// The normalised Gaussian taps `vl_imsmooth_f` uses for `sigma` (length `2 ceil(3 sigma) + 1`).
pub(crate) fn gaussian_taps(sigma: f64) -> Vec<f32> {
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

/// Smooths the `width x height` row-major image `img` with the VLFeat Gaussian of `sigma`.
///
/// `width` and `height` must be at least 1 and `img.len() == width * height`.
#[inline(always)]
pub(crate) fn smooth(img: &[f32], width: usize, height: usize, sigma: f64) -> Vec<f32> {
    let taps = gaussian_taps(sigma);
    let half = taps.len() / 2;
    let n_taps = taps.len();

    // Pass 1: along columns. out(y) = sum_j img(clamp(y - half + j)) * taps[n - 1 - j].
    let mut tmp = vec![0.0f32; width * height];
    for (y, acc) in tmp.chunks_exact_mut(width).enumerate() {
        for j in 0..n_taps {
            let r = (y + j).saturating_sub(half).min(height - 1);
            let c = taps[n_taps - 1 - j];
            let src = &img[r * width..(r + 1) * width];
            for (a, &v) in acc.iter_mut().zip(src) {
                *a += v * c;
            }
        }
    }

    // Pass 2: along rows, on a copy of each row padded by continuity.
    let mut out = vec![0.0f32; width * height];
    let mut padded = vec![0.0f32; width + 2 * half];
    for (row, acc) in tmp.chunks_exact(width).zip(out.chunks_exact_mut(width)) {
        padded[..half].fill(row[0]);
        padded[half..half + width].copy_from_slice(row);
        padded[half + width..].fill(row[width - 1]);
        for j in 0..n_taps {
            let c = taps[n_taps - 1 - j];
            for (a, &v) in acc.iter_mut().zip(&padded[j..j + width]) {
                *a += v * c;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_are_normalised_and_symmetric() {
        let taps = gaussian_taps(8.0 / 6.0);
        assert_eq!(taps.len(), 9);
        let sum: f32 = taps.iter().sum();
        assert!((sum - 1.0).abs() < 1e-6);
        for i in 0..taps.len() {
            assert_eq!(taps[i], taps[taps.len() - 1 - i]);
        }
    }

    #[test]
    fn constant_image_stays_constant() {
        let img = vec![0.25f32; 13 * 7];
        for v in smooth(&img, 13, 7, 8.0 / 6.0) {
            assert!((v - 0.25).abs() < 1e-6);
        }
    }
}
