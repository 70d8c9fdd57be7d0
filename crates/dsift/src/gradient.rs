//! Image gradients split into orientation bins, exactly as `vl_dsift_process` computes them.
//!
//! Each pixel's gradient (central differences inside, one-sided at the border) has a modulus
//! from `vl_fast_sqrt_f` and an angle from `vl_fast_atan2_f`; the modulus is shared linearly
//! between the two nearest of the 8 orientation bins. Only those two (bin, weight) pairs are
//! stored, never the eight mostly-zero planes.

use crate::NUM_ORIENTATIONS;
use crate::vlmath::{fast_atan2, fast_sqrt, mod_2pi};
use std::f64::consts::PI;

/// Per-pixel orientation binning: the modulus goes `w_lo` to bin `bin` and `w_hi` to bin
/// `(bin + 1) % 8`.
pub(crate) struct OrientedGradients {
    pub bin: Vec<u8>,
    pub w_lo: Vec<f32>,
    pub w_hi: Vec<f32>,
}

/// Computes the binned gradients of a `width x height` image (`width, height >= 2`).
#[inline(always)]
pub(crate) fn oriented_gradients(img: &[f32], width: usize, height: usize) -> OrientedGradients {
    let n = width * height;
    let mut out = OrientedGradients { bin: vec![0; n], w_lo: vec![0.0; n], w_hi: vec![0.0; n] };
    // C: `nt = vl_mod_2pi_f(angle) * (numBinT / (2 * VL_PI))` is a double product.
    let bins_per_radian = NUM_ORIENTATIONS as f64 / (2.0 * PI);
    let mut gx_row = vec![0.0f32; width];
    let mut gy_row = vec![0.0f32; width];
    for y in 0..height {
        let row = &img[y * width..(y + 1) * width];
        // y derivative
        if y == 0 {
            let below = &img[width..2 * width];
            for ((g, &b), &c) in gy_row.iter_mut().zip(below).zip(row) {
                *g = b - c;
            }
        } else if y == height - 1 {
            let above = &img[(y - 1) * width..y * width];
            for ((g, &c), &a) in gy_row.iter_mut().zip(row).zip(above) {
                *g = c - a;
            }
        } else {
            let above = &img[(y - 1) * width..y * width];
            let below = &img[(y + 1) * width..(y + 2) * width];
            for ((g, &b), &a) in gy_row.iter_mut().zip(below).zip(above) {
                *g = 0.5 * (b - a);
            }
        }
        // x derivative
        gx_row[0] = row[1] - row[0];
        for x in 1..width - 1 {
            gx_row[x] = 0.5 * (row[x + 1] - row[x - 1]);
        }
        gx_row[width - 1] = row[width - 1] - row[width - 2];

        let bins = &mut out.bin[y * width..(y + 1) * width];
        let lo = &mut out.w_lo[y * width..(y + 1) * width];
        let hi = &mut out.w_hi[y * width..(y + 1) * width];
        for x in 0..width {
            let (gx, gy) = (gx_row[x], gy_row[x]);
            let angle = fast_atan2(gy, gx);
            let modulus = fast_sqrt(gx * gx + gy * gy);
            let nt = (mod_2pi(angle) as f64 * bins_per_radian) as f32;
            // nt >= 0, so truncation is vl_floor_f; nt may round up to exactly 8. nt is in
            // [0, 8] or NaN (a NaN gradient), where `nt as i32` gives 0; the select keeps
            // exactly that and lets the conversion vectorise (`as` saturates lane by lane).
            let in_range = if (0.0..=8.0).contains(&nt) { nt } else { 0.0 };
            // SAFETY: `in_range` is finite and in [0, 8], so it fits an i32.
            let bint: i32 = unsafe { in_range.to_int_unchecked() };
            let rbint = nt - bint as f32;
            bins[x] = (bint as u32 % NUM_ORIENTATIONS as u32) as u8;
            lo[x] = (1.0 - rbint) * modulus;
            hi[x] = rbint * modulus;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizontal_ramp_points_to_bin_zero() {
        let (w, h) = (6, 4);
        let img: Vec<f32> = (0..w * h).map(|i| (i % w) as f32).collect();
        let g = oriented_gradients(&img, w, h);
        for i in 0..w * h {
            // The fast atan2 of an exactly horizontal gradient is a hair below 0, i.e. just
            // under 2 pi: bin 7 with (almost) all the weight on its upper neighbour, bin 0.
            let pos = g.bin[i] as f32 + g.w_hi[i] / (g.w_lo[i] + g.w_hi[i]);
            assert!(!(0.01..=7.99).contains(&pos), "{pos}");
            assert!((g.w_lo[i] + g.w_hi[i] - 1.0).abs() < 1e-3);
        }
    }

    #[test]
    fn vertical_ramp_points_to_bin_two() {
        let (w, h) = (5, 6);
        let img: Vec<f32> = (0..w * h).map(|i| (i / w) as f32).collect();
        let g = oriented_gradients(&img, w, h);
        for i in 0..w * h {
            // angle ~ pi/2 = 2 bins of 45 degrees
            let b = g.bin[i] as f32 + g.w_hi[i] / (g.w_lo[i] + g.w_hi[i]);
            assert!((b - 2.0).abs() < 0.02, "{b}");
        }
    }
}
