//! Z-score normalisation over a validity mask, as DensePV normalises photo and render.

/// Returns `(img - mean) / std` with mean and (population) standard deviation taken over the
/// pixels where `mask` is true; every pixel, masked or not, is normalised with them.
///
/// Statistics accumulate in f64. Degenerate cases never divide by zero: with no valid pixel
/// (or `mask.len() != img.len()`, or non-finite statistics) the image is returned unchanged;
/// with exactly one valid pixel, or a constant valid region (std = 0), the result is
/// `img - mean` (the valid pixels become 0).
pub fn zscore_masked(img: &[f32], mask: &[bool]) -> Vec<f32> {
    if mask.len() != img.len() {
        return img.to_vec();
    }
    let (mut n, mut sum) = (0usize, 0.0f64);
    for (&v, &m) in img.iter().zip(mask) {
        if m {
            n += 1;
            sum += v as f64;
        }
    }
    if n == 0 {
        return img.to_vec();
    }
    let mean = sum / n as f64;
    let mut ss = 0.0f64;
    for (&v, &m) in img.iter().zip(mask) {
        if m {
            let d = v as f64 - mean;
            ss += d * d;
        }
    }
    let std = (ss / n as f64).sqrt();
    if !mean.is_finite() || !std.is_finite() {
        return img.to_vec();
    }
    let inv = if std > 0.0 { 1.0 / std } else { 1.0 };
    img.iter().map(|&v| ((v as f64 - mean) * inv) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_pixels_get_zero_mean_unit_std() {
        let img = [1.0, 2.0, 3.0, 100.0];
        let mask = [true, true, true, false];
        let z = zscore_masked(&img, &mask);
        let mean: f32 = z[..3].iter().sum::<f32>() / 3.0;
        let var: f32 = z[..3].iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 3.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5);
        assert!(z[3] > 10.0);
    }

    #[test]
    fn degenerate_masks_do_not_divide_by_zero() {
        let img = [5.0, 7.0];
        assert_eq!(zscore_masked(&img, &[false, false]), vec![5.0, 7.0]);
        assert_eq!(zscore_masked(&img, &[true, false]), vec![0.0, 2.0]);
        assert_eq!(zscore_masked(&img, &[true]), vec![5.0, 7.0]);
    }
}
