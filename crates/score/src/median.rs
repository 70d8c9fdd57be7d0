//! The median as MATLAB computes it (mean of the two middle values for an even count), by
//! selection rather than a full sort.

/// Median of `values` (reordered in place); `None` when empty or when any value is NaN.
pub fn median(values: &mut [f64]) -> Option<f64> {
    let n = values.len();
    if n == 0 || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let mid = n / 2;
    let (lower, m, _) = values.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let upper = *m;
    if n % 2 == 1 {
        return Some(upper);
    }
    let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((below + upper) / 2.0)
}

/// [`median`] of single-precision values, converted to f64 exactly as `median` of their f64
/// conversions would be (the conversion keeps the order, so the same elements are picked).
pub fn median_f32(values: &mut [f32]) -> Option<f64> {
    let n = values.len();
    if n == 0 || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let mid = n / 2;
    let (lower, m, _) = values.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let upper = *m as f64;
    if n % 2 == 1 {
        return Some(upper);
    }
    let below = lower.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    Some((below + upper) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::{median, median_f32};

    #[test]
    fn odd_even_empty() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [1.0, f64::NAN]), None);
    }

    #[test]
    fn f32_median_is_the_median_of_the_f64_conversions() {
        let v: Vec<f32> = (0..1001).map(|i| ((i * 7919) % 1013) as f32 * 0.37 - 100.0).collect();
        for len in [1, 2, 7, 8, 1000, 1001] {
            let mut a = v[..len].to_vec();
            let mut b: Vec<f64> = a.iter().map(|&x| x as f64).collect();
            assert_eq!(median_f32(&mut a), median(&mut b));
        }
        assert_eq!(median_f32(&mut []), None);
        assert_eq!(median_f32(&mut [1.0, f32::NAN]), None);
    }
}
