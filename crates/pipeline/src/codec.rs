//! How records and arrays cross the store boundary: poses as quaternion + translation columns,
//! grids as `h × w × c` arrays, and the compact encodings of render outputs.

use anyhow::Context;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_runner::grid_from_array;
use rp_store::Element;

/// The seven pose columns `(qw, qx, qy, qz, tx, ty, tz)` of a record.
pub fn pose_cols(p: &Iso3) -> [f64; 7] {
    let (q, t) = rp_core::pose::qt_from_iso(p);
    [q[0], q[1], q[2], q[3], t[0], t[1], t[2]]
}

/// A pose back from its seven columns.
pub fn pose_from_cols(c: [f64; 7]) -> anyhow::Result<Iso3> {
    Ok(rp_core::pose::iso_from_qt([c[0], c[1], c[2], c[3]], [c[4], c[5], c[6]])?)
}

/// A pose from optional columns; `None` if any is NULL.
pub fn opt_pose_from_cols(c: [Option<f64>; 7]) -> anyhow::Result<Option<Iso3>> {
    if c.iter().any(Option::is_none) {
        return Ok(None);
    }
    pose_from_cols(c.map(|v| v.unwrap_or(f64::NAN))).map(Some)
}

/// Intrinsics from record columns.
pub fn intrinsics(width: i64, height: i64, fx: f64, fy: f64, cx: f64, cy: f64) -> Intrinsics {
    Intrinsics { width: width as usize, height: height as usize, fx, fy, cx, cy }
}

/// Loads a grid artifact of a declared input.
pub fn load_grid<T: Element>(
    ctx: &rp_runner::ItemCtx<'_>,
    stage: &str,
    item: &str,
    name: &str,
) -> anyhow::Result<Grid<T>> {
    let a = ctx.load::<T>(stage, item, name)?;
    grid_from_array(a).with_context(|| format!("artifact '{name}' of {stage}/{item}"))
}

/// Loads a grid artifact of a head.
pub fn load_head_grid<T: Element>(
    store: &rp_store::Store,
    stage: &str,
    item: &str,
    name: &str,
) -> anyhow::Result<Grid<T>> {
    let a = store.load_head::<T>(stage, item, name)?;
    grid_from_array(a).with_context(|| format!("artifact '{name}' of {stage}/{item}"))
}

/// Depth in millimetres as stored for renders (0 = no point, saturating at 65.535 m).
pub fn encode_depth_mm(depth: &Grid<f32>) -> Grid<u16> {
    let data = depth
        .data
        .iter()
        .map(|&d| if d.is_finite() && d > 0.0 { (d * 1000.0).round().clamp(1.0, u16::MAX as f32) as u16 } else { 0 })
        .collect();
    Grid { width: depth.width, height: depth.height, channels: 1, data }
}

/// Depth in metres back from millimetres (NaN where 0).
pub fn decode_depth_mm(mm: &Grid<u16>) -> Grid<f32> {
    let data = mm.data.iter().map(|&d| if d == 0 { f32::NAN } else { d as f32 / 1000.0 }).collect();
    Grid { width: mm.width, height: mm.height, channels: 1, data }
}

/// Unit normals quantised to bytes, `round((n + 1) · 127.5)`; (0, 0, 0) = no normal.
pub fn encode_normals_u8(n: &Grid<f32>) -> Grid<u8> {
    let data = n
        .data
        .chunks_exact(3)
        .flat_map(|v| {
            if v.iter().all(|c| c.is_finite()) && v.iter().map(|c| c * c).sum::<f32>() > 0.25 {
                v.iter().map(|c| ((c.clamp(-1.0, 1.0) + 1.0) * 127.5).round().max(1.0) as u8).collect::<Vec<_>>()
            } else {
                vec![0, 0, 0]
            }
        })
        .collect();
    Grid { width: n.width, height: n.height, channels: 3, data }
}

/// Normals back from bytes (NaN where none).
pub fn decode_normals_u8(n: &Grid<u8>) -> Grid<f32> {
    let data = n
        .data
        .chunks_exact(3)
        .flat_map(|v| {
            if v == [0, 0, 0] {
                [f32::NAN; 3]
            } else {
                let c = [v[0] as f32 / 127.5 - 1.0, v[1] as f32 / 127.5 - 1.0, v[2] as f32 / 127.5 - 1.0];
                let norm = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt().max(1e-6);
                [c[0] / norm, c[1] / norm, c[2] / norm]
            }
        })
        .collect();
    Grid { width: n.width, height: n.height, channels: 3, data }
}

/// Unit normals in octahedral form, two `u16` per normal (how the normals stage stores per-point
/// scan normals and database normal maps: 4 bytes instead of 12). The normal is projected onto
/// the octahedron `|x| + |y| + |z| = 1`, the lower half folded over the upper, and each of the two
/// coordinates in [−1, 1] quantised to `1 + round((c + 1) · 32767)`; `[0, 0]` = no normal (NaN or
/// zero input). Decoding is within 6e-5 rad of the input (5.2e-5 the largest seen).
pub fn encode_normals_oct(n: &Grid<f32>) -> Grid<u16> {
    let q = |c: f32| 1 + ((c.clamp(-1.0, 1.0) + 1.0) * 32767.0).round() as u16;
    let data = n
        .data
        .chunks_exact(3)
        .flat_map(|v| {
            let l1 = v[0].abs() + v[1].abs() + v[2].abs();
            if !v.iter().all(|c| c.is_finite()) || l1 <= 0.0 {
                return [0, 0];
            }
            let (mut x, mut y) = (v[0] / l1, v[1] / l1);
            if v[2] < 0.0 {
                (x, y) = ((1.0 - y.abs()) * sign(x), (1.0 - x.abs()) * sign(y));
            }
            [q(x), q(y)]
        })
        .collect();
    Grid { width: n.width, height: n.height, channels: 2, data }
}

/// Normals back from [`encode_normals_oct`] (NaN where none).
pub fn decode_normals_oct(n: &Grid<u16>) -> Grid<f32> {
    let data = n.data.chunks_exact(2).flat_map(|v| decode_oct([v[0], v[1]])).collect();
    Grid { width: n.width, height: n.height, channels: 3, data }
}

fn decode_oct(v: [u16; 2]) -> [f32; 3] {
    if v == [0, 0] {
        return [f32::NAN; 3];
    }
    let c = |q: u16| (q.max(1) - 1) as f32 / 32767.0 - 1.0;
    let (mut x, mut y) = (c(v[0]), c(v[1]));
    let z = 1.0 - x.abs() - y.abs();
    if z < 0.0 {
        (x, y) = ((1.0 - y.abs()) * sign(x), (1.0 - x.abs()) * sign(y));
    }
    let norm = (x * x + y * y + z * z).sqrt();
    [x / norm, y / norm, z / norm]
}

/// ±1 (+1 for zero), as the octahedral fold needs.
fn sign(v: f32) -> f32 {
    if v < 0.0 { -1.0 } else { 1.0 }
}

/// Loads a normals artifact stored either way (octahedral `u16 × 2`, or `f32 × 3` as before).
pub fn load_normals(ctx: &rp_runner::ItemCtx<'_>, stage: &str, item: &str) -> anyhow::Result<Grid<f32>> {
    let raw = ctx.load_raw(stage, item, "normals")?;
    normals_from_raw(raw).with_context(|| format!("artifact 'normals' of {stage}/{item}"))
}

/// A normals array (octahedral `u16 × 2` or `f32 × 3`) as `f32 × 3` normals.
pub fn normals_from_raw(raw: rp_store::RawArray) -> anyhow::Result<Grid<f32>> {
    match raw.dtype {
        rp_store::DType::U16 => {
            let g: Grid<u16> = grid_from_array(raw.into_array::<u16>().map_err(anyhow::Error::msg)?)?;
            anyhow::ensure!(g.channels == 2, "octahedral normals need 2 channels, not {}", g.channels);
            Ok(decode_normals_oct(&g))
        }
        _ => grid_from_array(raw.into_array::<f32>().map_err(anyhow::Error::msg)?),
    }
}

/// A mask grid (1 = true) as booleans.
pub fn mask_bools(m: &Grid<u8>) -> Vec<bool> {
    m.data.iter().map(|&v| v != 0).collect()
}

/// Booleans as a mask grid.
pub fn bools_mask(width: usize, height: usize, v: &[bool]) -> Grid<u8> {
    Grid { width, height, channels: 1, data: v.iter().map(|&b| u8::from(b)).collect() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_and_normals_round_trip_within_quantisation() {
        let d = Grid::from_vec(3, 1, 1, vec![1.2344f32, f32::NAN, 70.0]).unwrap();
        let back = decode_depth_mm(&encode_depth_mm(&d));
        assert!((back.data[0] - 1.234).abs() < 1e-6);
        assert!(back.data[1].is_nan());
        assert!((back.data[2] - 65.535).abs() < 1e-3);
        let n = Grid::from_vec(2, 1, 3, vec![0.0, 0.6, -0.8, f32::NAN, 0.0, 0.0]).unwrap();
        let nb = decode_normals_u8(&encode_normals_u8(&n));
        let dot = nb.data[1] * 0.6 - nb.data[2] * 0.8;
        assert!(dot > 0.9999, "{dot}");
        assert!(nb.data[3].is_nan());
    }

    #[test]
    fn octahedral_normals_round_trip_within_6e_5_rad() {
        let mut v =
            vec![0.0f32, 0.0, 1.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
        // a spiral over the whole sphere
        for i in 0..2000 {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 2000.0;
            let r = (1.0 - z * z).sqrt();
            let a = i as f64 * 2.399963;
            v.extend([(r * a.cos()) as f32, (r * a.sin()) as f32, z as f32]);
        }
        let n = Grid::from_vec(v.len() / 3, 1, 3, v).unwrap();
        let enc = encode_normals_oct(&n);
        let back = decode_normals_oct(&enc);
        for (a, b) in n.data.chunks_exact(3).zip(back.data.chunks_exact(3)).skip(6) {
            // the angle from the cross and dot products in f64 (acos near 1 in f32 is too coarse)
            let v = |p: &[f32]| nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let (a, b) = (v(a), v(b));
            let angle = a.cross(&b).norm().atan2(a.dot(&b));
            assert!(angle < 6e-5, "{a:?} -> {b:?}: {angle}");
        }
        for k in 0..4 {
            let (a, b) = (&n.data[3 * k..3 * k + 3], &back.data[3 * k..3 * k + 3]);
            assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-6), "{a:?} -> {b:?}");
        }
        assert_eq!(&enc.data[8..12], &[0, 0, 0, 0]);
        assert!(back.data[12..18].iter().all(|c| c.is_nan()));
    }

    #[test]
    fn pose_columns_round_trip() {
        let p = rp_core::pose::look_at(
            &nalgebra::Point3::new(1.0, 2.0, 1.5),
            &nalgebra::Point3::new(3.0, 1.0, 1.4),
            &-nalgebra::Vector3::z(),
        );
        let back = pose_from_cols(pose_cols(&p)).unwrap();
        assert!(rp_core::pose::position_error_m(&back, &p) < 1e-12);
        assert!(opt_pose_from_cols([None; 7]).unwrap().is_none());
    }
}
