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
/// Selects on integer keys in `f32::total_cmp` order, which is cheaper than comparing floats.
pub fn median_f32(values: &mut [f32]) -> Option<f64> {
    let n = values.len();
    if n == 0 || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    // `total_cmp`'s own key: flipping the magnitude bits of negatives orders the signed bits.
    let key = |v: f32| {
        let b = v.to_bits() as i32;
        b ^ (((b >> 31) as u32) >> 1) as i32
    };
    let value = |k: i32| f32::from_bits((k ^ (((k >> 31) as u32) >> 1) as i32) as u32);
    let mut keys: Vec<i32> = values.iter().map(|&v| key(v)).collect();
    let mid = n / 2;
    let (lower, m, _) = keys.select_nth_unstable(mid);
    let upper = value(*m) as f64;
    if n % 2 == 1 {
        return Some(upper);
    }
    let below = value(lower.iter().copied().max().expect("an even count has a lower half")) as f64;
    Some((below + upper) / 2.0)
}

/// Mean of the better half of `values` (reordered in place): the `⌈n/2⌉` largest when
/// `larger_is_better`, else the `⌈n/2⌉` smallest — the values on the good side of the median,
/// the median included for an odd count. `None` when empty or when any value is NaN. Used to
/// order candidates whose medians are exactly equal.
pub fn better_half_mean(values: &mut [f64], larger_is_better: bool) -> Option<f64> {
    let n = values.len();
    if n == 0 || values.iter().any(|v| v.is_nan()) {
        return None;
    }
    let k = n.div_ceil(2);
    let half = if larger_is_better {
        values.select_nth_unstable_by(n - k, |a, b| a.total_cmp(b));
        &values[n - k..]
    } else {
        values.select_nth_unstable_by(k - 1, |a, b| a.total_cmp(b));
        &values[..k]
    };
    // Summed in sorted order, so the result does not depend on the order of `values`.
    let mut sorted = half.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some(sorted.iter().sum::<f64>() / k as f64)
}

#[cfg(test)]
mod tests {
    use super::{better_half_mean, median, median_f32};

    #[test]
    fn better_half_mean_takes_the_good_side_of_the_median() {
        // Five distances, median 3: the smaller half is {1, 2, 3}, the larger {3, 4, 5}.
        assert_eq!(better_half_mean(&mut [5.0, 3.0, 1.0, 4.0, 2.0], false), Some(2.0));
        assert_eq!(better_half_mean(&mut [5.0, 3.0, 1.0, 4.0, 2.0], true), Some(4.0));
        // Even count: the two smallest of four.
        assert_eq!(better_half_mean(&mut [4.0, 1.0, 3.0, 2.0], false), Some(1.5));
        assert_eq!(better_half_mean(&mut [7.0], true), Some(7.0));
        assert_eq!(better_half_mean(&mut [], false), None);
        assert_eq!(better_half_mean(&mut [1.0, f64::NAN], false), None);
        // Two lists with the same median 1.0 (a saturated DensePV) are told apart.
        let (mut a, mut b) = ([0.2, 1.0, 1.0, 1.0, 1.3], [0.6, 0.9, 1.0, 1.0, 1.0]);
        assert_eq!((median(&mut a.clone()), median(&mut b.clone())), (Some(1.0), Some(1.0)));
        assert!(better_half_mean(&mut a, false).unwrap() < better_half_mean(&mut b, false).unwrap());
    }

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
        // Signed zeros and infinities keep their order.
        let mut z = [0.0f32, -0.0, 1.0, f32::NEG_INFINITY, -3.5, f32::INFINITY];
        let mut zd: Vec<f64> = z.iter().map(|&x| x as f64).collect();
        assert_eq!(median_f32(&mut z).map(f64::to_bits), median(&mut zd).map(f64::to_bits));
        let mut z = [-0.0f32, 0.0];
        assert_eq!(median_f32(&mut z).map(f64::to_bits), Some(0.0f64.to_bits()));
        assert_eq!(median_f32(&mut []), None);
        assert_eq!(median_f32(&mut [1.0, f32::NAN]), None);
    }
}
