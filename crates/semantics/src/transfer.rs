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
///
/// Each view is first tested against its frustum's five planes with a margin far above rounding
/// error, which rejects most (point, view) pairs with a few multiplications; pairs that pass go
/// through the exact test, so the result is that of testing every view exactly.
pub fn transfer_labels_to_scan(
    scan_xyz: &Grid<f32>,
    views: &[LabelledView<'_>],
    abs_tol_m: f64,
    rel_tol: f64,
) -> Vec<u16> {
    let frusta: Vec<[[f64; 4]; 5]> = views.iter().map(frustum).collect();
    scan_xyz
        .data
        .chunks_exact(3)
        .map(|p| {
            if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                return 0;
            }
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            let margin = FRUSTUM_MARGIN * (1.0 + x.abs() + y.abs() + z.abs());
            let mut best: Option<(f64, u16)> = None;
            for (v, planes) in views.iter().zip(&frusta) {
                if planes.iter().any(|n| n[0] * x + n[1] * y + n[2] * z + n[3] < -margin) {
                    continue;
                }
                if let Some(seen) = seen_in(v, &Point3::new(x, y, z), abs_tol_m, rel_tol)
                    && best.is_none_or(|(b, _)| seen.0 < b)
                {
                    best = Some(seen);
                }
            }
            best.map_or(0, |(_, l)| l)
        })
        .collect()
}

/// Slack of the frustum pre-test, relative to the point's size: the matrix and the isometry
/// agree to ~1e-15 of it, so nothing the exact test accepts is ever rejected.
const FRUSTUM_MARGIN: f64 = 1e-6;

/// The planes `n · p + d ≥ 0` (scan frame) a point must satisfy to project inside the view:
/// in front of the camera and within the pixel-centre bounds `[-0.5, size - 0.5]` in u and v.
fn frustum(v: &LabelledView<'_>) -> [[f64; 4]; 5] {
    let m = v.camera_from_scan.to_homogeneous();
    let row = |i: usize| [m[(i, 0)], m[(i, 1)], m[(i, 2)], m[(i, 3)]];
    let (rx, ry, rz) = (row(0), row(1), row(2));
    let lin = |a: f64, p: [f64; 4], b: f64, q: [f64; 4]| std::array::from_fn(|i| a * p[i] + b * q[i]);
    let k = &v.intrinsics;
    let (u0, u1) = ((-0.5 - k.cx) / k.fx, (k.width as f64 - 0.5 - k.cx) / k.fx);
    let (v0, v1) = ((-0.5 - k.cy) / k.fy, (k.height as f64 - 0.5 - k.cy) / k.fy);
    [rz, lin(1.0, rx, -u0, rz), lin(-1.0, rx, u1, rz), lin(1.0, ry, -v0, rz), lin(-1.0, ry, v1, rz)]
}

/// The exact test of one view: `(off-centre distance², label)` when the view sees the point.
fn seen_in(v: &LabelledView<'_>, point: &Point3<f64>, abs_tol_m: f64, rel_tol: f64) -> Option<(f64, u16)> {
    let pc = v.camera_from_scan.transform_point(point);
    let uv = v.intrinsics.project(&pc)?;
    let (u, w) = (uv.x.round(), uv.y.round());
    if u < 0.0 || w < 0.0 || u >= v.intrinsics.width as f64 || w >= v.intrinsics.height as f64 {
        return None;
    }
    let (x, y) = (u as usize, w as usize);
    if x >= v.labels.width || y >= v.labels.height || x >= v.xyz.width || y >= v.xyz.height {
        return None;
    }
    let q = v.xyz.pixel(x, y);
    if !(q[0].is_finite() && q[1].is_finite() && q[2].is_finite()) {
        return None;
    }
    let qc = v.camera_from_scan.transform_point(&Point3::new(q[0] as f64, q[1] as f64, q[2] as f64));
    if (qc.z - pc.z).abs() > abs_tol_m + rel_tol * pc.z {
        return None;
    }
    let label = v.labels.at(x, y, 0);
    if label == 0 {
        return None;
    }
    let dx = (uv.x - v.intrinsics.cx) / v.intrinsics.width as f64;
    let dy = (uv.y - v.intrinsics.cy) / v.intrinsics.height as f64;
    Some((dx * dx + dy * dy, label))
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

    /// The frustum pre-test never changes a result: the same labels as testing every view.
    #[test]
    fn pre_test_gives_the_labels_of_the_exact_test() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let k = Intrinsics::from_hfov(40, 30, 60f64.to_radians());
        let mut grids = vec![];
        for yaw in 0..12 {
            for pitch in [-30.0f64, 0.0, 30.0] {
                let a = (yaw as f64 * 30.0f64).to_radians();
                let f = nalgebra::Vector3::new(
                    pitch.to_radians().cos() * a.cos(),
                    pitch.to_radians().cos() * a.sin(),
                    pitch.to_radians().sin(),
                );
                let cfs = look_at(&Point3::origin(), &Point3::from(f), &-nalgebra::Vector3::z());
                // the view sees a sphere of radius 3 around the scanner, labelled by view
                let mut xyz = Grid::filled(k.width, k.height, 3, f32::NAN);
                for y in 0..k.height {
                    for x in 0..k.width {
                        let r = k.ray(x as f64, y as f64);
                        let p = cfs.inverse_transform_point(&Point3::from(r.normalize() * 3.0));
                        xyz.pixel_mut(x, y).copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
                    }
                }
                let labels = Grid::filled(k.width, k.height, 1, (1 + grids.len()) as u16);
                grids.push((cfs, labels, xyz));
            }
        }
        let views: Vec<LabelledView<'_>> = grids
            .iter()
            .map(|(c, l, x)| LabelledView { intrinsics: k, camera_from_scan: *c, labels: l, xyz: x })
            .collect();
        let n = 20_000;
        let mut pts = Vec::with_capacity(3 * n);
        for _ in 0..n {
            let d = nalgebra::Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0f64),
            );
            let p = d.normalize() * rng.random_range(2.9..3.1);
            pts.extend([p.x as f32, p.y as f32, p.z as f32]);
        }
        let scan = Grid::from_vec(n, 1, 3, pts).unwrap();
        let fast = transfer_labels_to_scan(&scan, &views, 0.05, 0.02);
        let exact: Vec<u16> = scan
            .data
            .chunks_exact(3)
            .map(|p| {
                let point = Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let mut best: Option<(f64, u16)> = None;
                for v in &views {
                    if let Some(s) = seen_in(v, &point, 0.05, 0.02)
                        && best.is_none_or(|(b, _)| s.0 < b)
                    {
                        best = Some(s);
                    }
                }
                best.map_or(0, |(_, l)| l)
            })
            .collect();
        assert_eq!(fast, exact);
        assert!(fast.iter().filter(|&&l| l != 0).count() > n / 2, "most points are seen");
    }
}
