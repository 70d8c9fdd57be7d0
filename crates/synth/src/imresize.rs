//! `imresize(I, scale)` with the default method (bicubic, antialiased when shrinking), as InLoc
//! shrinks its query photos (`imresize(I, 1/8)`), computed the way GNU Octave's image package
//! (2.14) computes it, so that the project's working-size query equals the reference's pixel for
//! pixel: output size `ceil(scale · size)`; sample positions `0.5 + 1/(2·scale) + k/scale`
//! (1-based); Keys' cubic kernel (a = −½), stretched by `1/scale` and scaled by `scale` when
//! shrinking (width `4/scale`, so `4/scale` taps at offsets `1 − 2/scale … 2/scale` around
//! `floor(position)`), weights *not* renormalised; symmetric padding (`… 2 1 | 1 2 … n | n n−1 …`);
//! columns first, then rows; uint8 input computed in single precision (`f32`, the same operation
//! order, no fused multiply-add), the intermediate kept in `f32`; the result rounded half away
//! from zero and saturated to 0–255. MATLAB's own imresize renormalises the weights and works in
//! double; on the project's images the two differ by at most one grey level in a few pixels
//! (crates/inloc/README.md gives the measured figures).
//!
//! This is the one shrink shared by the generator (a query's working image is the shrink of its
//! full-resolution photo), the native reader and the InLoc reader.

use rp_core::Grid;

/// Output size of `imresize(I, scale)` for a `width × height` image: `ceil(scale · size)`.
pub fn imresize_size(width: usize, height: usize, scale: f64) -> (usize, usize) {
    ((width as f64 * scale).ceil() as usize, (height as f64 * scale).ceil() as usize)
}

/// Keys' cubic kernel (a = −½) in single precision, as Octave's `cubic` evaluates it.
fn cubic(h: f32) -> f32 {
    let a = h.abs();
    let a2 = a * a;
    let a3 = a2 * a;
    if a <= 1.0 {
        1.5 * a3 - 2.5 * a2 + 1.0
    } else if a <= 2.0 {
        -0.5 * a3 + 2.5 * a2 - 4.0 * a + 2.0
    } else {
        0.0
    }
}

/// Symmetric padding of a 1-based index into `1..=n`, returned 0-based.
fn pad_symmetric(i: i64, n: usize) -> usize {
    let n = n as i64;
    let idx = i - 1;
    let m = idx.rem_euclid(n);
    if idx.div_euclid(n).rem_euclid(2) == 1 { (n - 1 - m) as usize } else { m as usize }
}

/// The taps of one axis: for each output index, `(source index, weight)` in Octave's order.
fn taps(n_in: usize, n_out: usize, scale: f64) -> Vec<Vec<(usize, f32)>> {
    let shrink = scale < 1.0;
    let kernel_size = if shrink { 4.0 / scale } else { 4.0 };
    let pad = (kernel_size / 2.0).ceil() as i64;
    let s = scale as f32;
    let off = 1.0 / scale / 2.0;
    (0..n_out)
        .map(|k| {
            let zi = (0.5 + off + k as f64 / scale) as f32;
            let idx = zi.floor();
            let dz = zi - idx;
            (1 - pad..=pad)
                .map(|shift| {
                    let h = shift as f32 - dz;
                    let w = if shrink { s * cubic(s * h) } else { cubic(h) };
                    (pad_symmetric(idx as i64 + shift, n_in), w)
                })
                .collect()
        })
        .collect()
}

/// `imresize(I, scale)` of an 8-bit image with any number of channels (see the module docs).
/// `scale == 1` returns a copy.
///
/// # Panics
/// If `scale` is not finite and positive or the grid is inconsistent (callers check both).
pub fn imresize(g: &Grid<u8>, scale: f64) -> Grid<u8> {
    assert!(scale.is_finite() && scale > 0.0, "imresize: scale {scale} must be positive");
    assert_eq!(g.data.len(), g.width * g.height * g.channels, "imresize: inconsistent grid");
    if scale == 1.0 {
        return g.clone();
    }
    let (w, h, c) = (g.width, g.height, g.channels);
    let (ow, oh) = imresize_size(w, h, scale);
    // Columns first (Octave's order), into an f32 h × ow × c buffer.
    let tx = taps(w, ow, scale);
    let mut mid = vec![0f32; h * ow * c];
    for y in 0..h {
        let row = &g.data[y * w * c..(y + 1) * w * c];
        for (x, t) in tx.iter().enumerate() {
            for ch in 0..c {
                let mut acc = 0f32;
                for &(sx, wt) in t {
                    acc += f32::from(row[sx * c + ch]) * wt;
                }
                mid[(y * ow + x) * c + ch] = acc;
            }
        }
    }
    let ty = taps(h, oh, scale);
    let mut out = vec![0u8; oh * ow * c];
    for (y, t) in ty.iter().enumerate() {
        for x in 0..ow {
            for ch in 0..c {
                let mut acc = 0f32;
                for &(sy, wt) in t {
                    acc += mid[(sy * ow + x) * c + ch] * wt;
                }
                // Octave's cast to uint8: round half away from zero, saturate, NaN -> 0.
                out[(y * ow + x) * c + ch] = if acc.is_nan() { 0 } else { acc.round().clamp(0.0, 255.0) as u8 };
            }
        }
    }
    Grid { width: ow, height: oh, channels: c, data: out }
}

/// Pixel replication by an integer factor (each pixel becomes `factor × factor`): how the
/// generator makes a query's full-resolution photo from its render.
pub fn replicate(g: &Grid<u8>, factor: usize) -> Grid<u8> {
    let (w, h, c) = (g.width * factor, g.height * factor, g.channels);
    let mut data = Vec::with_capacity(w * h * c);
    for y in 0..h {
        let src = &g.data[(y / factor) * g.width * c..(y / factor + 1) * g.width * c];
        for px in src.chunks_exact(c) {
            for _ in 0..factor {
                data.extend_from_slice(px);
            }
        }
    }
    Grid { width: w, height: h, channels: c, data }
}

/// The deterministic test pattern of the imresize fixture (`tools/inloc_reference/imresize_fixture.m`
/// computes the same integers): value at 0-based `(x, y, c)`.
pub fn fixture_pattern(x: usize, y: usize, c: usize) -> u8 {
    let v = (x * x * 7 + y * 13 + c * 101 + (x * y) / 5 + ((x / 9 + y / 7) % 2) * 90) % 256;
    v as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(w: usize, h: usize) -> Grid<u8> {
        let mut data = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    data.push(fixture_pattern(x, y, c));
                }
            }
        }
        Grid { width: w, height: h, channels: 3, data }
    }

    #[test]
    fn sizes_and_padding() {
        assert_eq!(imresize_size(4032, 3024, 0.125), (504, 378));
        assert_eq!(imresize_size(203, 157, 0.125), (26, 20));
        let idx: Vec<usize> = (-3..8).map(|i| pad_symmetric(i, 3)).collect();
        // 1-based -3..7 over n = 3: 3 3 2 1 | 1 2 3 | 3 2 1 1 (0-based below)
        assert_eq!(idx, vec![2, 2, 1, 0, 0, 1, 2, 2, 1, 0, 0]);
    }

    #[test]
    fn constant_image_stays_nearly_constant_and_replicate_shrinks_back_in_size() {
        let g = Grid { width: 64, height: 40, channels: 3, data: vec![200; 64 * 40 * 3] };
        let s = imresize(&g, 0.125);
        assert_eq!((s.width, s.height), (8, 5));
        // The unnormalised weights sum to 1 within single-precision rounding.
        assert!(s.data.iter().all(|&v| v == 200), "{:?}", &s.data[..6]);
        let r = replicate(&s, 8);
        assert_eq!((r.width, r.height), (64, 40));
        assert_eq!(r.pixel(63, 39), s.pixel(7, 4));
    }

    /// Octave 7.3 + image 2.14 `imresize(I, 1/8)` of the fixture pattern, written by
    /// tools/inloc_reference/imresize_fixture.m: equal in every entry.
    #[test]
    fn equals_octave_imresize_on_fixture() {
        let text = include_str!("../tests/data/imresize_octave.txt");
        let mut checked = 0;
        for block in text.split("size ").filter(|b| !b.trim().is_empty()) {
            let mut lines = block.lines();
            let dims: Vec<usize> = lines.next().unwrap().split_whitespace().map(|v| v.parse().unwrap()).collect();
            let (w, h, ow, oh) = (dims[0], dims[1], dims[2], dims[3]);
            let want: Vec<u8> = lines.flat_map(|l| l.split_whitespace()).map(|v| v.parse().unwrap()).collect();
            let got = imresize(&pattern(w, h), 0.125);
            assert_eq!((got.width, got.height), (ow, oh));
            // the fixture is MATLAB column-major: index y + oh*x + oh*ow*c
            let mut diff = 0;
            for c in 0..3 {
                for x in 0..ow {
                    for y in 0..oh {
                        if got.data[(y * ow + x) * 3 + c] != want[y + oh * x + oh * ow * c] {
                            diff += 1;
                        }
                    }
                }
            }
            assert_eq!(diff, 0, "{w}x{h}: {diff} of {} entries differ from Octave", want.len());
            checked += 1;
        }
        assert!(checked >= 2);
    }
}
