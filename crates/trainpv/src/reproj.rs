//! Mean 2D reprojection error between a ground-truth and a candidate pose (paper eq. 7).

use crate::error::{Result, TrainPvError};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Points closer to (or behind) a camera than this, in metres, are skipped.
pub const MIN_DEPTH_M: f64 = 1e-6;

fn project(p: &[f64; 3], camera_from_world: &[f64; 12], k: &Intrinsics) -> Option<[f64; 2]> {
    let m = camera_from_world;
    let x = m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3];
    let y = m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7];
    let z = m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11];
    (z > MIN_DEPTH_M).then(|| [k.fx * x / z + k.cx, k.fy * y / z + k.cy])
}

/// `r = 1/N Σ ‖π(X_i, P_gt) − π(X_i, P_est)‖` in pixels.
///
/// Poses are `camera_from_world` 3×4 matrices, row-major `[R | t]`. Points in
/// front of neither or only one of the cameras (depth ≤ [`MIN_DEPTH_M`]) are
/// left out, since their projection is undefined; an error is returned when no
/// point remains.
pub fn mean_reprojection_error_px(
    points_world: &[[f64; 3]],
    intrinsics: &Intrinsics,
    gt_camera_from_world: &[f64; 12],
    est_camera_from_world: &[f64; 12],
) -> Result<f64> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(gt_camera_from_world) || !finite(est_camera_from_world) {
        return Err(TrainPvError::Invalid("pose has non-finite entries".into()));
    }
    let (mut sum, mut n) = (0.0, 0usize);
    for p in points_world.iter().filter(|p| finite(&p[..])) {
        if let (Some(a), Some(b)) =
            (project(p, gt_camera_from_world, intrinsics), project(p, est_camera_from_world, intrinsics))
        {
            sum += ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            n += 1;
        }
    }
    if n == 0 {
        return Err(TrainPvError::Invalid("no scene point lies in front of both cameras".into()));
    }
    Ok(sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Intrinsics = Intrinsics { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };
    const IDENTITY: [f64; 12] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];

    #[test]
    fn same_pose_gives_zero_and_shift_gives_known_error() {
        let pts = [[0.0, 0.0, 2.0], [1.0, -1.0, 4.0], [0.5, 0.2, 5.0]];
        assert_eq!(mean_reprojection_error_px(&pts, &K, &IDENTITY, &IDENTITY).unwrap(), 0.0);
        // Shifting the camera by 0.1 m along x moves a point at depth z by fx·0.1/z pixels.
        let mut shifted = IDENTITY;
        shifted[3] = 0.1;
        let expected = (500.0 * 0.1 / 2.0 + 500.0 * 0.1 / 4.0 + 500.0 * 0.1 / 5.0) / 3.0;
        let r = mean_reprojection_error_px(&pts, &K, &IDENTITY, &shifted).unwrap();
        assert!((r - expected).abs() < 1e-9, "{r} vs {expected}");
    }

    #[test]
    fn points_behind_a_camera_are_skipped() {
        let pts = [[0.0, 0.0, 2.0], [0.0, 0.0, -3.0]];
        let mut shifted = IDENTITY;
        shifted[3] = 0.1;
        let r = mean_reprojection_error_px(&pts, &K, &IDENTITY, &shifted).unwrap();
        assert!((r - 25.0).abs() < 1e-9);
        assert!(mean_reprojection_error_px(&pts[1..], &K, &IDENTITY, &shifted).is_err());
        let mut nan = IDENTITY;
        nan[0] = f64::NAN;
        assert!(mean_reprojection_error_px(&pts, &K, &IDENTITY, &nan).is_err());
    }
}
