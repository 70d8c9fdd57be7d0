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
