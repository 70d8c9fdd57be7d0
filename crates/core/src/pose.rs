//! Rigid poses named by frame (`camera_from_world`, `world_from_scan`), their validation and the
//! localisation error measures of the InLoc benchmark.

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform `a_from_b`: maps points in frame `b` to frame `a`.
pub type Iso3 = Isometry3<f64>;

/// Largest deviation from orthonormality accepted for a rotation read from a file.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// A matrix or vector that is not a rigid pose.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PoseError {
    #[error("pose has a non-finite entry")]
    NotFinite,
    #[error("rotation is not orthonormal (|RᵀR − I| = {deviation:.2e})")]
    NotOrthonormal { deviation: f64 },
    #[error("rotation has determinant {det:.4}, not +1")]
    Reflection { det: f64 },
    #[error("bottom row of the 4x4 transform is not [0 0 0 1]")]
    NotAffine,
    #[error("quaternion has norm {norm:.4}, expected 1")]
    QuaternionNorm { norm: f64 },
}

/// Builds a pose from a rotation matrix and translation, checking that it is a rotation.
pub fn iso_from_rt(r: &Matrix3<f64>, t: &Vector3<f64>) -> Result<Iso3, PoseError> {
    if r.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    let deviation = (r.transpose() * r - Matrix3::identity()).abs().max();
    if deviation > ROTATION_TOLERANCE {
        return Err(PoseError::NotOrthonormal { deviation });
    }
    let det = r.determinant();
    if (det - 1.0).abs() > ROTATION_TOLERANCE * 10.0 {
        return Err(PoseError::Reflection { det });
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Ok(Isometry3::from_parts(Translation3::from(*t), rot))
}

/// Builds a pose from a homogeneous 4×4 matrix (InLoc's `P_after`), checking it is rigid.
pub fn iso_from_matrix4(m: &Matrix4<f64>) -> Result<Iso3, PoseError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if bottom.iter().zip([0.0, 0.0, 0.0, 1.0]).any(|(a, b)| (a - b).abs() > 1e-9) {
        return Err(PoseError::NotAffine);
    }
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    let t = m.fixed_view::<3, 1>(0, 3).into_owned();
    iso_from_rt(&r, &t)
}

/// Builds a pose from a unit quaternion `(w, x, y, z)` and translation, as COLMAP and the InLoc
/// benchmark write them.
pub fn iso_from_qt(q_wxyz: [f64; 4], t: [f64; 3]) -> Result<Iso3, PoseError> {
    if q_wxyz.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return Err(PoseError::NotFinite);
    }
    let q = Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]);
    let norm = q.norm();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(PoseError::QuaternionNorm { norm });
    }
    Ok(Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_quaternion(q)))
}

/// The quaternion `(w, x, y, z)` (with w ≥ 0) and translation of a pose.
pub fn qt_from_iso(pose: &Iso3) -> ([f64; 4], [f64; 3]) {
    let mut q = *pose.rotation.quaternion();
    if q.w < 0.0 {
        q = -q;
    }
    let t = pose.translation.vector;
    ([q.w, q.i, q.j, q.k], [t.x, t.y, t.z])
}

/// The 3×4 matrix `[R | t]` of a pose, row-major.
pub fn matrix3x4(pose: &Iso3) -> [f64; 12] {
    let m = pose.to_homogeneous();
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// Camera centre in world coordinates, `c = −Rᵀt` of `camera_from_world`.
pub fn camera_center(camera_from_world: &Iso3) -> Point3<f64> {
    camera_from_world.inverse_transform_point(&Point3::origin())
}

/// Position error in metres between two `camera_from_world` poses: `‖c_est − c_gt‖`.
pub fn position_error_m(est_camera_from_world: &Iso3, gt_camera_from_world: &Iso3) -> f64 {
    (camera_center(est_camera_from_world) - camera_center(gt_camera_from_world)).norm()
}

/// Orientation error in radians: `acos((trace(R_estᵀ R_gt) − 1) / 2)`, clamped against rounding.
pub fn orientation_error_rad(est_camera_from_world: &Iso3, gt_camera_from_world: &Iso3) -> f64 {
    let r_est = est_camera_from_world.rotation.to_rotation_matrix();
    let r_gt = gt_camera_from_world.rotation.to_rotation_matrix();
    let trace = (r_est.matrix().transpose() * r_gt.matrix()).trace();
    ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// A `camera_from_world` pose for a camera at `eye` looking at `target`, image y pointing as close
/// to world `down` as possible.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>, down: &Vector3<f64>) -> Iso3 {
    let z = (target - eye).normalize();
    let x = down.cross(&z).normalize();
    let y = z.cross(&x);
    let world_from_camera_rot = Matrix3::from_columns(&[x, y, z]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(world_from_camera_rot));
    Isometry3::from_parts(Translation3::from(eye.coords), rot).inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const MAX_ERR: f64 = 1e-9;

    #[test]
    fn centre_and_errors() {
        let gt = look_at(&Point3::new(1.0, 2.0, 1.5), &Point3::new(4.0, 2.0, 1.5), &-Vector3::z());
        assert!((camera_center(&gt) - Point3::new(1.0, 2.0, 1.5)).norm() < MAX_ERR);
        let moved = Isometry3::translation(0.0, 0.0, 0.0) * gt;
        assert!(position_error_m(&moved, &gt) < MAX_ERR);
        let turned = Isometry3::rotation(Vector3::new(0.0, 0.1, 0.0)) * gt;
        assert!((orientation_error_rad(&turned, &gt) - 0.1).abs() < 1e-9);
        // Rotating about the camera centre moves nothing.
        assert!(position_error_m(&turned, &gt) < MAX_ERR);
        let flipped = Isometry3::rotation(Vector3::new(0.0, PI, 0.0)) * gt;
        assert!((orientation_error_rad(&flipped, &gt) - PI).abs() < 1e-6);
    }

    #[test]
    fn look_at_points_z_at_target() {
        let eye = Point3::new(0.0, 0.0, 1.0);
        let target = Point3::new(0.0, 5.0, 1.0);
        let cfw = look_at(&eye, &target, &-Vector3::z());
        let p = cfw.transform_point(&target);
        assert!(p.x.abs() < MAX_ERR && p.y.abs() < MAX_ERR && p.z > 0.0);
        // A point above the target appears with negative image y (y points down).
        let above = cfw.transform_point(&Point3::new(0.0, 5.0, 2.0));
        assert!(above.y < 0.0);
    }

    #[test]
    fn qt_round_trip_and_validation() {
        let p = look_at(&Point3::new(1.0, -2.0, 1.2), &Point3::new(0.0, 0.0, 1.0), &-Vector3::z());
        let (q, t) = qt_from_iso(&p);
        let back = iso_from_qt(q, t).unwrap();
        assert!(position_error_m(&back, &p) < MAX_ERR);
        assert!(orientation_error_rad(&back, &p) < 1e-6);
        assert_eq!(iso_from_qt([2.0, 0.0, 0.0, 0.0], [0.0; 3]), Err(PoseError::QuaternionNorm { norm: 2.0 }));
        assert_eq!(iso_from_qt([f64::NAN, 0.0, 0.0, 0.0], [0.0; 3]), Err(PoseError::NotFinite));
    }

    #[test]
    fn matrix_checks() {
        let mut m = Matrix4::identity();
        assert!(iso_from_matrix4(&m).is_ok());
        m[(0, 0)] = 2.0;
        assert!(matches!(iso_from_matrix4(&m), Err(PoseError::NotOrthonormal { .. })));
        let mut r = Matrix4::identity();
        r[(2, 2)] = -1.0;
        assert!(matches!(iso_from_matrix4(&r), Err(PoseError::Reflection { .. })));
        let mut a = Matrix4::identity();
        a[(3, 0)] = 1.0;
        assert_eq!(iso_from_matrix4(&a), Err(PoseError::NotAffine));
    }
}
