//! The 'Fast' (flat window) spatial binning: VLFeat's triangular filtering via running sums.
//!
//! `vl_dsift` with a flat window convolves every orientation plane with a triangular kernel
//! of half-width `bin_size`, first along columns and then along rows, using
//! `vl_imconvcoltri_f`: integrate backwards, difference, integrate forwards, difference. The
//! running sums make the float rounding depend on the whole column (row), so this module
//! reproduces exactly those sums, in the same order, for every column (row). What it changes
//! is only the layout: the eight orientation planes are interleaved per pixel and many
//! columns (rows) are filtered at once, so each step is a contiguous vector operation; and
//! only the rows and columns the descriptor grid samples are ever produced.

use crate::NUM_ORIENTATIONS;
use crate::gradient::OrientedGradients;

const NT: usize = NUM_ORIENTATIONS;
/// Image columns filtered together in the column pass (keeps its buffer in L2).
const STRIP_COLUMNS: usize = 16;
/// Sampled rows filtered together in the row pass.
const ROW_GROUP: usize = 8;

/// Runs `vl_imconvcoltri_f` (padding by continuity, subsampling step 1) on `lanes`
/// independent signals of length `n` at once, with filter size `d`.
///
/// `buf` holds `n + d` rows of `lanes` floats (row `k` is signal position `k - d`).
/// `add_input(y, row)` must add signal sample `y` of every lane into `row`, which holds the
/// running sum of the samples below. On return `emit(y, values)` has been called for every
/// `y` with `wanted(y)`, in increasing order, with the filtered values (before the kernel's
/// `1 / d^2` normalisation, which `emit` receives as `scale`).
pub(crate) fn tri_filter(
    buf: &mut [f32],
    lanes: usize,
    n: usize,
    d: usize,
    mut add_input: impl FnMut(usize, &mut [f32]),
    wanted: impl Fn(usize) -> bool,
    mut emit: impl FnMut(usize, f32, &[f32], &[f32]),
) {
    debug_assert!(buf.len() >= (n + d) * lanes && n >= 1 && d >= 1);
    let rows = n + d;
    let buf = &mut buf[..rows * lanes];

    // 1. Integrate backwards: B(y) = sum_{y' >= y} a(y'), padding below 0 with a(0).
    {
        let last = &mut buf[(rows - 1) * lanes..];
        last.fill(0.0);
        add_input(n - 1, last);
    }
    for k in (0..rows - 1).rev() {
        let (head, tail) = buf.split_at_mut((k + 1) * lanes);
        let dst = &mut head[k * lanes..];
        dst.copy_from_slice(&tail[..lanes]);
        let y = k.saturating_sub(d);
        add_input(y, dst);
    }

    // 2. Difference forwards: B(y) -= B(y + d) for y < n - d, then the continuity tail
    //    B(y) -= a(n - 1) * (n - d - y) for the last d samples.
    let ks_end = n; // k = y + d < n  <=>  y < n - d
    for k in 0..ks_end {
        let (head, tail) = buf.split_at_mut((k + d) * lanes);
        let dst = &mut head[k * lanes..(k + 1) * lanes];
        for (a, &b) in dst.iter_mut().zip(&tail[..lanes]) {
            *a -= b;
        }
    }
    {
        // B(n - 1) before the tail loop is the bottom sample itself.
        let (head, last) = buf.split_at_mut((rows - 1) * lanes);
        let last_copy: Vec<f32> = last.to_vec();
        for k in n..rows {
            // k = y + d  =>  (n - d - y) = n - k
            let factor = n as f32 - k as f32;
            let dst = if k == rows - 1 {
                &mut *last
            } else {
                &mut head[k * lanes..(k + 1) * lanes]
            };
            for (a, &b) in dst.iter_mut().zip(&last_copy) {
                *a -= b * factor;
            }
        }
    }

    // 3. Integrate forwards from y = -d + 1.
    for k in 1..rows {
        let (head, tail) = buf.split_at_mut(k * lanes);
        let prev = &head[(k - 1) * lanes..];
        for (a, &b) in tail[..lanes].iter_mut().zip(prev) {
            *a += b;
        }
    }

    // 4. out(y) = scale * (B(y) - B(y - d)) for the wanted samples.
    let scale = (1.0 / (d as f64 * d as f64)) as f32;
    for y in 0..n {
        if wanted(y) {
            let hi = &buf[(y + d) * lanes..(y + d + 1) * lanes];
            let lo = &buf[y * lanes..(y + 1) * lanes];
            emit(y, scale, hi, lo);
        }
    }
}

/// Flat-window filtered orientation planes sampled at the grid's rows and columns:
/// `values[((ri * cols.len()) + ci) * 8 + t]` for sampled row `rows[ri]`, column `cols[ci]`.
pub(crate) struct Sampled {
    pub values: Vec<f32>,
    pub n_cols: usize,
}

/// Triangular filtering (half-width `bin_size`) of the 8 orientation planes along columns
/// then rows, sampled at `rows` x `cols` (sorted, unique).
pub(crate) fn flat_binning(
    grads: &OrientedGradients,
    width: usize,
    height: usize,
    bin_size: usize,
    rows: &[usize],
    cols: &[usize],
) -> Sampled {
    let d = bin_size;
    let n_rows = rows.len();
    let mut row_index = vec![usize::MAX; height];
    for (i, &r) in rows.iter().enumerate() {
        row_index[r] = i;
    }
    let mut col_index = vec![usize::MAX; width];
    for (i, &c) in cols.iter().enumerate() {
        col_index[c] = i;
    }

    // Column pass: strips of columns, lanes = strip * 8 orientations.
    // colpass[(x * n_rows + ri) * 8 + t]
    let mut colpass = vec![0.0f32; width * n_rows * NT];
    let mut buf = vec![0.0f32; (height + d) * STRIP_COLUMNS * NT];
    let mut x0 = 0;
    while x0 < width {
        let x1 = (x0 + STRIP_COLUMNS).min(width);
        let lanes = (x1 - x0) * NT;
        tri_filter(
            &mut buf,
            lanes,
            height,
            d,
            |y, row| {
                let base = y * width;
                let bins = &grads.bin[base + x0..base + x1];
                let lo = &grads.w_lo[base + x0..base + x1];
                let hi = &grads.w_hi[base + x0..base + x1];
                for (i, px) in row.chunks_exact_mut(NT).enumerate() {
                    let b = bins[i] as usize;
                    px[b] += lo[i];
                    px[(b + 1) % NT] += hi[i];
                }
            },
            |y| row_index[y] != usize::MAX,
            |y, scale, hi, lo| {
                let ri = row_index[y];
                for (i, (h8, l8)) in hi.chunks_exact(NT).zip(lo.chunks_exact(NT)).enumerate() {
                    let dst = &mut colpass[((x0 + i) * n_rows + ri) * NT..][..NT];
                    for t in 0..NT {
                        dst[t] = scale * (h8[t] - l8[t]);
                    }
                }
            },
        );
        x0 = x1;
    }

    // Row pass: groups of sampled rows, lanes = group * 8 orientations.
    let n_cols = cols.len();
    let mut values = vec![0.0f32; n_rows * n_cols * NT];
    let mut buf = vec![0.0f32; (width + d) * ROW_GROUP * NT];
    let mut r0 = 0;
    while r0 < n_rows {
        let r1 = (r0 + ROW_GROUP).min(n_rows);
        let lanes = (r1 - r0) * NT;
        tri_filter(
            &mut buf,
            lanes,
            width,
            d,
            |x, row| {
                let src = &colpass[(x * n_rows + r0) * NT..][..lanes];
                for (a, &v) in row.iter_mut().zip(src) {
                    *a += v;
                }
            },
            |x| col_index[x] != usize::MAX,
            |x, scale, hi, lo| {
                let ci = col_index[x];
                for (g, (h8, l8)) in hi.chunks_exact(NT).zip(lo.chunks_exact(NT)).enumerate() {
                    let dst = &mut values[((r0 + g) * n_cols + ci) * NT..][..NT];
                    for t in 0..NT {
                        dst[t] = scale * (h8[t] - l8[t]);
                    }
                }
            },
        );
        r0 = r1;
    }
    Sampled { values, n_cols }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct evaluation of the unit-integral triangular kernel, padding by continuity.
    fn reference(a: &[f32], d: usize) -> Vec<f32> {
        let n = a.len() as isize;
        (0..n)
            .map(|y| {
                let mut s = 0.0f64;
                for t in -(d as isize) + 1..d as isize {
                    let p = (y + t).clamp(0, n - 1) as usize;
                    s += a[p] as f64 * (d as f64 - t.abs() as f64);
                }
                (s / (d * d) as f64) as f32
            })
            .collect()
    }

    #[test]
    fn matches_direct_triangular_convolution() {
        let a: Vec<f32> = (0..40).map(|i| ((i * 7919) % 13) as f32 * 0.1).collect();
        for d in [1usize, 3, 8] {
            let mut buf = vec![0.0f32; (a.len() + d) * 2];
            let mut got = vec![0.0f32; a.len()];
            tri_filter(
                &mut buf,
                2,
                a.len(),
                d,
                |y, row| {
                    row[0] += a[y];
                    row[1] += 2.0 * a[y];
                },
                |_| true,
                |y, s, hi, lo| {
                    got[y] = s * (hi[0] - lo[0]);
                    assert!((s * (hi[1] - lo[1]) - 2.0 * got[y]).abs() < 1e-4);
                },
            );
            let want = reference(&a, d);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-4, "d={d}: {g} vs {w}");
            }
        }
    }
}
