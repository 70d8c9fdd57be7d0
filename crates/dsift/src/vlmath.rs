//! Bit-exact Rust versions of the VLFeat 0.9.21 scalar approximations dense SIFT relies on.
//!
//! VLFeat does not use libm's `atan2`/`sqrt` in `vl_dsift_process` but its own fast
//! approximations; reproducing them operation by operation (IEEE single precision, no fused
//! multiply-add, same evaluation order) is what lets this crate agree with VLFeat exactly.

use std::f64::consts::PI;

/// `VL_EPSILON_F`.
pub(crate) const EPSILON_F32: f32 = f32::EPSILON;

/// `(float)(2 * VL_PI)`.
pub(crate) const TWO_PI_F32: f32 = (2.0 * PI) as f32;

/// `vl_fast_atan2_f`: a cubic approximation of `atan2(y, x)` in `[-pi, pi]`.
#[inline(always)]
pub(crate) fn fast_atan2(y: f32, x: f32) -> f32 {
    const C3: f32 = 0.1821;
    const C1: f32 = 0.9675;
    let abs_y = y.abs() + EPSILON_F32;
    let (r, base) = if x >= 0.0 {
        ((x - abs_y) / (x + abs_y), (PI / 4.0) as f32)
    } else {
        ((x + abs_y) / (abs_y - x), (3.0 * PI / 4.0) as f32)
    };
    let angle = base + (C3 * r * r - C1) * r;
    if y < 0.0 { -angle } else { angle }
}

/// `vl_fast_resqrt_f`: the classic bit-trick inverse square root with two Newton steps.
#[inline(always)]
pub(crate) fn fast_resqrt(x: f32) -> f32 {
    const MAGIC: i32 = 0x5f37_59df;
    let xhalf = 0.5 * x;
    let mut u = f32::from_bits(MAGIC.wrapping_sub((x.to_bits() as i32) >> 1) as u32);
    u = u * (1.5 - xhalf * u * u);
    u = u * (1.5 - xhalf * u * u);
    u
}

/// `vl_fast_sqrt_f`: `x * resqrt(x)`, zero below `1e-8` (compared in double, as C promotes).
#[inline(always)]
pub(crate) fn fast_sqrt(x: f32) -> f32 {
    if (x as f64) < 1e-8 { 0.0 } else { x * fast_resqrt(x) }
}

/// `vl_mod_2pi_f` for arguments in `(-2 pi, 4 pi)`, which covers every `fast_atan2` output.
#[inline(always)]
pub(crate) fn mod_2pi(x: f32) -> f32 {
    let x = if x > TWO_PI_F32 { x - TWO_PI_F32 } else { x };
    if x < 0.0 { x + TWO_PI_F32 } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atan2_is_close_to_libm() {
        for k in 0..360 {
            let a = (k as f32).to_radians() - std::f32::consts::PI + 0.001;
            let (y, x) = (a.sin(), a.cos());
            let err = (fast_atan2(y, x) - y.atan2(x)).abs();
            assert!(err < 0.01, "angle {a}: err {err}");
        }
    }

    #[test]
    fn sqrt_is_close_to_libm() {
        for k in 1..1000 {
            let x = k as f32 * 0.37;
            assert!((fast_sqrt(x) - x.sqrt()).abs() <= 1e-5 * x.sqrt());
        }
        assert_eq!(fast_sqrt(0.0), 0.0);
        assert_eq!(fast_sqrt(5e-9), 0.0);
    }

    #[test]
    fn mod_2pi_wraps_negative_angles() {
        assert_eq!(mod_2pi(-1.0), -1.0 + TWO_PI_F32);
        assert_eq!(mod_2pi(1.0), 1.0);
        assert_eq!(mod_2pi(0.0), 0.0);
    }
}
