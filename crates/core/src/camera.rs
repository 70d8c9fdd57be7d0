//! Pinhole intrinsics in the OpenCV/COLMAP convention: x right, y down, z forward, pixel centres at
//! integer coordinates (0-based).

use nalgebra::{Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Focal length of the iPhone 7 main camera in 35 mm equivalent terms over the sensor width:
/// InLoc uses `f = width · 28 / 36` pixels.
pub const IPHONE7_FOCAL_OVER_WIDTH: f64 = 28.0 / 36.0;

/// Pinhole camera intrinsics with image size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Intrinsics that cannot describe a camera.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IntrinsicsError {
    #[error("image size {width}x{height} is empty")]
    EmptyImage { width: usize, height: usize },
    #[error("focal length ({fx}, {fy}) must be finite and positive")]
    BadFocal { fx: f64, fy: f64 },
    #[error("principal point ({cx}, {cy}) must be finite")]
    BadPrincipalPoint { cx: f64, cy: f64 },
}

impl Intrinsics {
    /// A camera with square pixels and the principal point at the image centre.
    pub fn centered(width: usize, height: usize, focal: f64) -> Self {
        Intrinsics {
            width,
            height,
            fx: focal,
            fy: focal,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
        }
    }

    /// InLoc's iPhone 7 query camera at `width × height` (focal `width · 28/36`).
    pub fn iphone7(width: usize, height: usize) -> Self {
        Self::centered(width, height, width as f64 * IPHONE7_FOCAL_OVER_WIDTH)
    }

    /// A camera with the given horizontal field of view in radians.
    pub fn from_hfov(width: usize, height: usize, hfov_rad: f64) -> Self {
        Self::centered(width, height, width as f64 / 2.0 / (hfov_rad / 2.0).tan())
    }

    /// The same camera resampled by `scale` (0.125 turns 4032×3024 into 504×378), keeping pixel
    /// centres consistent: `c' = (c + 0.5)·s − 0.5`.
    pub fn scaled(&self, scale: f64) -> Self {
        Intrinsics {
            width: (self.width as f64 * scale).round() as usize,
            height: (self.height as f64 * scale).round() as usize,
            fx: self.fx * scale,
            fy: self.fy * scale,
            cx: (self.cx + 0.5) * scale - 0.5,
            cy: (self.cy + 0.5) * scale - 0.5,
        }
    }

    /// Checks that the numbers describe a camera.
    pub fn validate(&self) -> Result<(), IntrinsicsError> {
        if self.width == 0 || self.height == 0 {
            return Err(IntrinsicsError::EmptyImage { width: self.width, height: self.height });
        }
        if !(self.fx.is_finite() && self.fy.is_finite() && self.fx > 0.0 && self.fy > 0.0) {
            return Err(IntrinsicsError::BadFocal { fx: self.fx, fy: self.fy });
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(IntrinsicsError::BadPrincipalPoint { cx: self.cx, cy: self.cy });
        }
        Ok(())
    }

    /// Projects a camera-frame point; `None` behind the camera (z ≤ 0).
    #[inline]
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if point_in_camera.z <= 0.0 {
            return None;
        }
        let inv_z = 1.0 / point_in_camera.z;
        Some(Point2::new(self.fx * point_in_camera.x * inv_z + self.cx, self.fy * point_in_camera.y * inv_z + self.cy))
    }

    /// The camera-frame ray through pixel `(u, v)` with z = 1.
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Horizontal field of view in radians.
    pub fn hfov_rad(&self) -> f64 {
        2.0 * (self.width as f64 / 2.0 / self.fx).atan()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inloc_query_at_one_eighth() {
        let full = Intrinsics::iphone7(4032, 3024);
        assert!((full.fx - 3136.0).abs() < 1e-9);
        let small = full.scaled(0.125);
        assert_eq!((small.width, small.height), (504, 378));
        assert!((small.fx - 392.0).abs() < 1e-9);
        assert!((small.cx - 251.5).abs() < 1e-9);
    }

    #[test]
    fn project_then_ray_round_trips() {
        let k = Intrinsics::iphone7(504, 378);
        let p = Point3::new(0.3, -0.2, 2.5);
        let uv = k.project(&p).unwrap();
        let r = k.ray(uv.x, uv.y) * p.z;
        assert!((r - p.coords).norm() < 1e-12);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn validation_names_the_problem() {
        let mut k = Intrinsics::iphone7(10, 10);
        k.fx = f64::NAN;
        assert!(matches!(k.validate(), Err(IntrinsicsError::BadFocal { .. })));
    }
}
