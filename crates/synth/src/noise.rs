//! Stateless hashing and value noise, so every pixel's randomness depends only on its indices
//! (never on the order rayon visits pixels in).

/// SplitMix64 finaliser: a good 64-bit mixer.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a key and a list of indices.
#[inline]
pub fn hash(key: u64, parts: &[u64]) -> u64 {
    let mut h = mix64(key);
    for &p in parts {
        h = mix64(h ^ p);
    }
    h
}

/// Uniform in `[0, 1)` from a hash.
#[inline]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Standard normal from two hashes (Box–Muller).
#[inline]
pub fn gauss(h: u64) -> f64 {
    let u1 = unit(mix64(h)).max(1e-300);
    let u2 = unit(mix64(h ^ 0x5555_5555_5555_5555));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Trilinear value noise in `[0, 1)`. The lattice value at `(x, y, z)` is
/// `unit(hash(key, &[x, y, z]))`; the eight corners share their hash prefixes (15 mixes, not 32).
pub fn value3(key: u64, x: f64, y: f64, z: f64) -> f64 {
    let (fx, fy, fz) = (x.floor(), y.floor(), z.floor());
    let (ix, iy, iz) = (fx as i64 as u64, fy as i64 as u64, fz as i64 as u64);
    let (tx, ty, tz) = (smooth(x - fx), smooth(y - fy), smooth(z - fz));
    let k = mix64(key);
    let mut acc = 0.0;
    for dx in 0..2u64 {
        let hx = mix64(k ^ ix.wrapping_add(dx));
        let wx = if dx == 1 { tx } else { 1.0 - tx };
        for dy in 0..2u64 {
            let hxy = mix64(hx ^ iy.wrapping_add(dy));
            let wxy = wx * if dy == 1 { ty } else { 1.0 - ty };
            let v0 = unit(mix64(hxy ^ iz));
            let v1 = unit(mix64(hxy ^ iz.wrapping_add(1)));
            acc += wxy * ((1.0 - tz) * v0 + tz * v1);
        }
    }
    acc
}

/// Fractal sum of `octaves` value-noise layers, in `[0, 1)`.
pub fn fbm3(key: u64, x: f64, y: f64, z: f64, octaves: u32) -> f64 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * value3(key.wrapping_add(o as u64), x * f, y * f, z * f);
        norm += amp;
        amp *= 0.5;
        f *= 2.0;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_repeatable() {
        for i in 0..1000 {
            let x = i as f64 * 0.37;
            let v = fbm3(7, x, -x * 0.5, 1.0, 3);
            assert!((0.0..1.0).contains(&v));
            assert_eq!(v, fbm3(7, x, -x * 0.5, 1.0, 3));
        }
        assert_ne!(hash(1, &[2, 3]), hash(1, &[3, 2]));
    }

    #[test]
    fn value_noise_is_trilinear_over_hashed_lattice() {
        let lattice = |x: i64, y: i64, z: i64| unit(hash(11, &[x as u64, y as u64, z as u64]));
        for i in 0..500 {
            let (x, y, z) = (i as f64 * 0.731 - 150.0, i as f64 * -0.377 + 3.1, (i % 17) as f64 * 0.59 - 4.0);
            let (fx, fy, fz) = (x.floor(), y.floor(), z.floor());
            let (tx, ty, tz) = (smooth(x - fx), smooth(y - fy), smooth(z - fz));
            let mut want = 0.0;
            for dz in 0..2 {
                for dy in 0..2 {
                    for dx in 0..2 {
                        let w = (if dx == 1 { tx } else { 1.0 - tx })
                            * (if dy == 1 { ty } else { 1.0 - ty })
                            * (if dz == 1 { tz } else { 1.0 - tz });
                        want += w * lattice(fx as i64 + dx, fy as i64 + dy, fz as i64 + dz);
                    }
                }
            }
            assert!((value3(11, x, y, z) - want).abs() < 1e-12, "{x} {y} {z}");
        }
    }
}
