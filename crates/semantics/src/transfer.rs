//! Labelled scan points for PSC: each scan point takes the label of a database image of its scan
//! in which it is seen, checked against that image's own 3D point so occluded points stay
//! unlabelled.

use nalgebra::Point3;
use rp_core::{Grid, Intrinsics, Iso3};

/// A labelled database image of one scan.
#[derive(Clone, Copy, Debug)]
pub struct LabelledView<'a> {
    pub intrinsics: Intrinsics,
    /// The database camera relative to the scan frame.
    pub camera_from_scan: Iso3,
    pub labels: &'a Grid<u16>,
    /// The database image's per-pixel points in the scan frame (NaN = none).
    pub xyz: &'a Grid<f32>,
}

/// Gives every scan point (grid order) the label of the most central database view that sees
/// it: the point projects inside the image and lies within `abs_tol_m + rel_tol · depth` of the
/// view's own point at that pixel. 0 where no view sees the point.
pub fn transfer_labels_to_scan(
    scan_xyz: &Grid<f32>,
    views: &[LabelledView<'_>],
    abs_tol_m: f64,
    rel_tol: f64,
) -> Vec<u16> {
    scan_xyz
        .data
        .chunks_exact(3)
        .map(|p| {
            if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                return 0;
            }
            let point = Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let mut best: Option<(f64, u16)> = None;
            for v in views {
                let pc = v.camera_from_scan.transform_point(&point);
                let Some(uv) = v.intrinsics.project(&pc) else { continue };
                let (u, w) = (uv.x.round(), uv.y.round());
                if u < 0.0 || w < 0.0 || u >= v.intrinsics.width as f64 || w >= v.intrinsics.height as f64 {
                    continue;
                }
                let (x, y) = (u as usize, w as usize);
                if x >= v.labels.width || y >= v.labels.height || x >= v.xyz.width || y >= v.xyz.height {
                    continue;
                }
                let q = v.xyz.pixel(x, y);
                if !(q[0].is_finite() && q[1].is_finite() && q[2].is_finite()) {
                    continue;
                }
                let qc = v.camera_from_scan.transform_point(&Point3::new(q[0] as f64, q[1] as f64, q[2] as f64));
                if (qc.z - pc.z).abs() > abs_tol_m + rel_tol * pc.z {
                    continue;
                }
                let label = v.labels.at(x, y, 0);
                if label == 0 {
                    continue;
                }
                let dx = (uv.x - v.intrinsics.cx) / v.intrinsics.width as f64;
                let dy = (uv.y - v.intrinsics.cy) / v.intrinsics.height as f64;
                let off_centre = dx * dx + dy * dy;
                if best.is_none_or(|(b, _)| off_centre < b) {
                    best = Some((off_centre, label));
                }
            }
            best.map_or(0, |(_, l)| l)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rp_core::pose::look_at;

    #[test]
    fn visible_points_take_the_label_and_occluded_ones_do_not() {
        let k = Intrinsics::centered(8, 8, 8.0);
        let camera_from_scan = look_at(&Point3::origin(), &Point3::new(1.0, 0.0, 0.0), &-nalgebra::Vector3::z());
        // The view sees a wall at x = 2 (its xyz) labelled 7.
        let mut xyz = Grid::filled(8, 8, 3, f32::NAN);
        for y in 0..8 {
            for x in 0..8 {
                let ray = k.ray(x as f64, y as f64) * 2.0;
                let p = camera_from_scan.inverse_transform_point(&Point3::from(ray));
                xyz.pixel_mut(x, y).copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
            }
        }
        let labels = Grid::filled(8, 8, 1, 7u16);
        let view = LabelledView { intrinsics: k, camera_from_scan, labels: &labels, xyz: &xyz };
        let scan = Grid::from_vec(3, 1, 3, vec![2.0, 0.0, 0.0, 4.0, 0.0, 0.0, -2.0, 0.0, 0.0]).unwrap();
        let out = transfer_labels_to_scan(&scan, &[view], 0.05, 0.02);
        // On the wall: labelled; behind the wall: occluded; behind the camera: not seen.
        assert_eq!(out, vec![7, 0, 0]);
    }
}
