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
/// VLFeat makes four passes over a buffer `B` of `n + d` samples (index `k` is signal
/// position `k - d`): integrate backwards, `B(k) -= B(k + d)` (then a continuity tail for the
/// last `d`), integrate forwards, and output `(B(y + d) - B(y)) / d^2`. Here the first two
/// and the last two are fused into one sweep each, with the same operations on the same
/// values: the backward sweep keeps the `d + 1` most recent integrals in `ring`.
///
/// `buf` must hold `(n + d) * lanes` floats and `ring` `(d + 1) * lanes`. `add_input(y, row)`
/// must add signal sample `y` of every lane into `row`. `emit(y, scale, hi, lo)` is called for
/// every `y` with `wanted(y)`, in increasing order; the filtered value is `scale * (hi - lo)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn tri_filter(
    buf: &mut [f32],
    ring: &mut [f32],
    lanes: usize,
    n: usize,
    d: usize,
    mut add_input: impl FnMut(usize, &mut [f32]),
    wanted: impl Fn(usize) -> bool,
    mut emit: impl FnMut(usize, f32, &[f32], &[f32]),
) {
    debug_assert!(n >= 1 && d >= 1);
    let rows = n + d;
    let buf = &mut buf[..rows * lanes];
    let ring = &mut ring[..(d + 1) * lanes];
    let slot = |k: usize| (k % (d + 1)) * lanes;

    // Backward sweep. B(rows - 1) = a(n - 1); B(k) = B(k + 1) + a(max(k - d, 0)).
    // D(k) = B(k) - B(k + d) for k < n; D(k) = B(k) - a(n - 1) * (n - k) for k >= n.
    let mut bottom = vec![0.0f32; lanes];
    add_input(n - 1, &mut bottom);
    for k in (0..rows).rev() {
        let s = slot(k);
        if k == rows - 1 {
            ring[s..s + lanes].copy_from_slice(&bottom);
        } else {
            let p = slot(k + 1);
            ring.copy_within(p..p + lanes, s);
            add_input(k.saturating_sub(d), &mut ring[s..s + lanes]);
        }
        let cur = &ring[s..s + lanes];
        let dst = &mut buf[k * lanes..(k + 1) * lanes];
        if k < n {
            let q = slot(k + d);
            let ahead = &ring[q..q + lanes];
            for ((o, &b), &a) in dst.iter_mut().zip(cur).zip(ahead) {
                *o = b - a;
            }
        } else {
            let factor = n as f32 - k as f32;
            for ((o, &b), &l) in dst.iter_mut().zip(cur).zip(&bottom) {
                *o = b - l * factor;
            }
        }
    }

    // Forward sweep: F(0) = D(0), F(k) = F(k - 1) + D(k), in place; out(y) from F(y + d), F(y).
    let scale = (1.0 / (d as f64 * d as f64)) as f32;
    for k in 1..rows {
        let (head, tail) = buf.split_at_mut(k * lanes);
        let prev = &head[(k - 1) * lanes..];
        let cur = &mut tail[..lanes];
        for (a, &b) in cur.iter_mut().zip(prev) {
            *a += b;
        }
        if k >= d && wanted(k - d) {
            emit(k - d, scale, cur, &head[(k - d) * lanes..(k - d + 1) * lanes]);
        }
    }
}

/// Flat-window filtered orientation planes sampled at the grid's rows and columns,
/// plane-major: `values[(t * n_rows + ri) * n_cols + ci]` for orientation `t`, sampled row
/// `rows[ri]` and column `cols[ci]` (so neighbouring frames read neighbouring values).
pub(crate) struct Sampled {
    pub values: Vec<f32>,
    pub n_rows: usize,
    pub n_cols: usize,
}

/// Triangular filtering (half-width `bin_size`) of the 8 orientation planes along columns
/// then rows, sampled at `rows` x `cols` (sorted, unique, inside the image).
///
/// With `transpose_output` the result describes the transposed image (`values[(t * n_rows +
/// ci) * n_cols + ri]`, `n_rows = cols.len()`), for a `grads` of the transposed image: the
/// samples land in the original image's rows and columns at no extra cost.
#[inline(always)]
pub(crate) fn flat_binning(
    grads: &OrientedGradients,
    width: usize,
    height: usize,
    bin_size: usize,
    rows: &[usize],
    cols: &[usize],
    transpose_output: bool,
) -> Sampled {
    let d = bin_size;
    let n_rows = rows.len();
    let n_cols = cols.len();
    let row_index = crate::index_of(rows, height);
    let col_index = crate::index_of(cols, width);

    // Column pass over strips of columns, lanes = strip width x 8 orientations, interleaved
    // per pixel. Output colpass[(x * n_rows + ri) * 8 + t], the row pass's input order.
    let mut colpass = vec![0.0f32; width * n_rows * NT];
    let strip_lanes = STRIP_COLUMNS * NT;
    let mut buf = vec![0.0f32; (height + d) * strip_lanes];
    let mut ring = vec![0.0f32; (d + 1) * strip_lanes];
    let mut x0 = 0;
    while x0 < width {
        let x1 = (x0 + STRIP_COLUMNS).min(width);
        let lanes = (x1 - x0) * NT;
        tri_filter(
            &mut buf,
            &mut ring,
            lanes,
            height,
            d,
            |y, row| {
                let base = y * width;
                let bins = &grads.bin[base + x0..base + x1];
                let lo = &grads.w_lo[base + x0..base + x1];
                let hi = &grads.w_hi[base + x0..base + x1];
                for (((px, &b), &l), &h) in row.chunks_exact_mut(NT).zip(bins).zip(lo).zip(hi) {
                    let b = b as usize % NT;
                    px[b] += l;
                    px[(b + 1) % NT] += h;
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

    // Row pass over groups of sampled rows, lanes = group size x 8 orientations.
    let mut values = vec![0.0f32; NT * n_rows * n_cols];
    let group_lanes = ROW_GROUP * NT;
    let mut buf = vec![0.0f32; (width + d) * group_lanes];
    let mut ring = vec![0.0f32; (d + 1) * group_lanes];
    let mut r0 = 0;
    while r0 < n_rows {
        let r1 = (r0 + ROW_GROUP).min(n_rows);
        let lanes = (r1 - r0) * NT;
        tri_filter(
            &mut buf,
            &mut ring,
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
                    let ri = r0 + g;
                    for t in 0..NT {
                        let at = if transpose_output {
                            (t * n_cols + ci) * n_rows + ri
                        } else {
                            (t * n_rows + ri) * n_cols + ci
                        };
                        values[at] = scale * (h8[t] - l8[t]);
                    }
                }
            },
        );
        r0 = r1;
    }
    if transpose_output {
        Sampled { values, n_rows: n_cols, n_cols: n_rows }
    } else {
        Sampled { values, n_rows, n_cols }
    }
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
            let mut ring = vec![0.0f32; (d + 1) * 2];
            let mut got = vec![0.0f32; a.len()];
            tri_filter(
                &mut buf,
                &mut ring,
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
