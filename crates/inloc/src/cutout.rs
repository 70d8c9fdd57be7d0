//! Cut-outs: `<cut-out>.jpg.mat` (`XYZcut`, `RGBcut`, optional `Kcut`), the intrinsics fitted
//! from `XYZcut` and the reprojection check that verifies the cut-out pose convention.

use crate::error::{InlocError, Result};
use nalgebra::Point3;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_mat::{NumericArray, ReadOptions, Value, WriteOptions};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const XYZ_VARIABLE: &str = "XYZcut";
pub const RGB_VARIABLE: &str = "RGBcut";
/// rightplace extension: the cut-out's 3×3 `K` (0-based pixel centres), written by the exporter
/// so that the intrinsics round-trip exactly. Real InLoc files lack it (the intrinsics are then
/// given by [`crate::InlocOptions::cutout_intrinsics`] or fitted).
pub const K_VARIABLE: &str = "Kcut";
/// Fewest valid points from which intrinsics are fitted.
pub const MIN_FIT_POINTS: usize = 16;
/// Largest fraction of valid `XYZcut` points allowed behind the camera.
pub const MAX_BEHIND_FRACTION: f64 = 0.01;

/// Pinhole parameters without an image size (the size comes from `XYZcut`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    pub fn with_size(&self, width: usize, height: usize) -> Intrinsics {
        Intrinsics { width, height, fx: self.fx, fy: self.fy, cx: self.cx, cy: self.cy }
    }
}

/// The arrays of one `.jpg.mat`.
pub struct CutoutMat {
    /// `H×W×3`, scan frame, NaN = no point.
    pub xyz: Grid<f32>,
    pub rgb: Option<Grid<u8>>,
    pub k: Option<Pinhole>,
}

fn var_err(path: &Path, variable: &str, message: impl Into<String>) -> InlocError {
    InlocError::Variable { path: path.to_path_buf(), variable: variable.into(), message: message.into() }
}

/// Reads `XYZcut` (required, H×W×3), `RGBcut` (if present and `want_rgb`) and `Kcut` (if present).
pub fn read_cutout_mat(path: &Path, want_rgb: bool) -> Result<CutoutMat> {
    let mut r = rp_mat::MatReader::open(path)?;
    // One pass over every element, each checked to its end (zlib trailer and Adler-32 for v7),
    // the ones not read too: a damaged element is an error instead of an optional variable that
    // silently vanishes (its name garbled, so that no listing would find it).
    let f32_opts = ReadOptions { doubles_as_f32: true };
    let mut wanted = vec![(XYZ_VARIABLE, f32_opts), (K_VARIABLE, ReadOptions::default())];
    if want_rgb {
        wanted.push((RGB_VARIABLE, ReadOptions::default()));
    }
    let values = r.read_present(&wanted)?;
    if values[0].is_none() {
        let names: Vec<String> = r.variables()?.into_iter().map(|v| v.name).collect();
        return Err(rp_mat::ErrorKind::VariableNotFound { name: XYZ_VARIABLE.into(), available: names }
            .in_file(path)
            .into());
    }
    let mut xyz = None;
    let mut rgb = None;
    let mut k = None;
    // XYZcut streams as f32 (never as f64 in memory); Kcut keeps its doubles.
    for ((name, _), v) in wanted.iter().zip(values) {
        let Some(v) = v else { continue };
        match *name {
            XYZ_VARIABLE => {
                let a = v.as_numeric().map_err(|e| var_err(path, name, e.to_string()))?;
                if a.dims.len() != 3 || a.dims[2] != 3 || a.dims[0] == 0 || a.dims[1] == 0 {
                    return Err(var_err(path, name, format!("expected H×W×3, found dims {:?}", a.dims)));
                }
                let img = a.to_hwc_f32().map_err(|e| var_err(path, name, e.to_string()))?;
                xyz = Some(Grid { width: img.width, height: img.height, channels: 3, data: img.data });
            }
            RGB_VARIABLE => {
                let a = v.as_numeric().map_err(|e| var_err(path, name, e.to_string()))?;
                if a.dims.len() != 3 || a.dims[2] != 3 {
                    return Err(var_err(path, name, format!("expected H×W×3, found dims {:?}", a.dims)));
                }
                let img = a.to_hwc_u8().map_err(|e| var_err(path, name, e.to_string()))?;
                rgb = Some(Grid { width: img.width, height: img.height, channels: 3, data: img.data });
            }
            _ => {
                let m = v.to_f64_with_dims(&[3, 3]).map_err(|e| var_err(path, name, e.to_string()))?;
                // column-major: m[r + 3c]
                k = Some(Pinhole { fx: m[0], fy: m[4], cx: m[6], cy: m[7] });
            }
        }
    }
    let xyz = xyz.ok_or_else(|| var_err(path, XYZ_VARIABLE, "missing"))?;
    if let Some(rgb) = &rgb
        && !rgb.same_size(&xyz)
    {
        return Err(InlocError::SizeMismatch {
            path: path.to_path_buf(),
            what: format!("{RGB_VARIABLE} against {XYZ_VARIABLE}"),
            expected_w: xyz.width,
            expected_h: xyz.height,
            found_w: rgb.width,
            found_h: rgb.height,
        });
    }
    Ok(CutoutMat { xyz, rgb, k })
}

/// Writes a `.jpg.mat` with `XYZcut` (double), `RGBcut` (uint8) and `Kcut`.
pub fn write_cutout_mat(path: &Path, xyz: &Grid<f32>, rgb: &Grid<u8>, k: &Intrinsics) -> Result<()> {
    let (h, w) = (xyz.height, xyz.width);
    let mut xyz_cm = vec![0f64; h * w * 3];
    let mut rgb_cm = vec![0u8; h * w * 3];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                xyz_cm[y + h * x + h * w * c] = f64::from(xyz.data[(y * w + x) * 3 + c]);
                rgb_cm[y + h * x + h * w * c] = rgb.data[(y * w + x) * 3 + c];
            }
        }
    }
    let to_err = |e: rp_mat::ValueError| var_err(path, XYZ_VARIABLE, e.to_string());
    let xyz_v = Value::Numeric(NumericArray::new(vec![h, w, 3], xyz_cm).map_err(to_err)?);
    let rgb_v = Value::Numeric(NumericArray::new(vec![h, w, 3], rgb_cm).map_err(to_err)?);
    let k_v = Value::Numeric(
        NumericArray::new(vec![3, 3], vec![k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.cx, k.cy, 1.0]).map_err(to_err)?,
    );
    rp_mat::write_file(
        path,
        &[(XYZ_VARIABLE, &xyz_v), (RGB_VARIABLE, &rgb_v), (K_VARIABLE, &k_v)],
        &WriteOptions::default(),
    )?;
    Ok(())
}

/// Valid points of a cut-out in its camera frame with their pixels.
fn camera_points<'a>(
    xyz: &'a Grid<f32>,
    camera_from_scan: &'a Iso3,
) -> impl Iterator<Item = (f64, f64, Point3<f64>)> + 'a {
    (0..xyz.height).flat_map(move |v| {
        (0..xyz.width).filter_map(move |u| {
            let p = xyz.pixel(u, v);
            if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                return None;
            }
            let q = camera_from_scan.transform_point(&Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
            Some((u as f64, v as f64, q))
        })
    })
}

/// Least-squares `u = fx·x/z + cx`, `v = fy·y/z + cy` over the valid points in front of the camera.
pub fn fit_intrinsics(path: &Path, xyz: &Grid<f32>, camera_from_scan: &Iso3) -> Result<Intrinsics> {
    // sums for u ~ a, v ~ b
    let (mut n, mut sa, mut saa, mut su, mut sau, mut sb, mut sbb, mut sv, mut sbv) =
        (0f64, 0., 0., 0., 0., 0., 0., 0., 0.);
    for (u, v, q) in camera_points(xyz, camera_from_scan) {
        if q.z <= 0.0 {
            continue;
        }
        let (a, b) = (q.x / q.z, q.y / q.z);
        n += 1.0;
        sa += a;
        saa += a * a;
        su += u;
        sau += a * u;
        sb += b;
        sbb += b * b;
        sv += v;
        sbv += b * v;
    }
    if n < MIN_FIT_POINTS as f64 {
        return Err(InlocError::Cutout {
            path: path.to_path_buf(),
            message: format!(
                "cannot fit intrinsics: only {n} valid points in front of the camera (need {MIN_FIT_POINTS}); \
                 give `cutout_intrinsics` in the options"
            ),
        });
    }
    let solve = |s: f64, ss: f64, t: f64, st: f64| {
        let det = n * ss - s * s;
        let f = (n * st - s * t) / det;
        (f, (t - f * s) / n)
    };
    let (fx, cx) = solve(sa, saa, su, sau);
    let (fy, cy) = solve(sb, sbb, sv, sbv);
    let k = Intrinsics { width: xyz.width, height: xyz.height, fx, fy, cx, cy };
    k.validate().map_err(|e| InlocError::Cutout {
        path: path.to_path_buf(),
        message: format!("fitted intrinsics are not a camera ({e}); the cut-out pose convention does not fit"),
    })?;
    Ok(k)
}

/// RMS reprojection residual (px) of `XYZcut` onto its own pixels, and the fraction of valid
/// points behind the camera.
pub fn reprojection_residual(xyz: &Grid<f32>, camera_from_scan: &Iso3, k: &Intrinsics) -> (f64, f64, usize) {
    let (mut n, mut behind, mut sq) = (0usize, 0usize, 0f64);
    for (u, v, q) in camera_points(xyz, camera_from_scan) {
        n += 1;
        match k.project(&q) {
            Some(p) => sq += (p.x - u).powi(2) + (p.y - v).powi(2),
            None => behind += 1,
        }
    }
    let front = n - behind;
    let rms = if front > 0 { (sq / front as f64).sqrt() } else { 0.0 };
    (rms, if n > 0 { behind as f64 / n as f64 } else { 0.0 }, n)
}

/// Checks that `XYZcut` projects onto its own pixels with `k` and the pose from the name.
pub fn check_reprojection(
    path: &Path,
    xyz: &Grid<f32>,
    camera_from_scan: &Iso3,
    k: &Intrinsics,
    max_rms_px: f64,
) -> Result<()> {
    let (rms, behind, n) = reprojection_residual(xyz, camera_from_scan, k);
    if behind > MAX_BEHIND_FRACTION || rms.is_nan() || rms > max_rms_px {
        return Err(InlocError::Cutout {
            path: path.to_path_buf(),
            message: format!(
                "XYZcut does not project onto its own pixels with the pose from the file name and \
                 intrinsics fx={:.3} fy={:.3} cx={:.3} cy={:.3}: RMS residual {rms:.3} px (limit {max_rms_px} px), \
                 {:.1}% of {n} points behind the camera; wrong yaw/pitch convention or intrinsics",
                k.fx,
                k.fy,
                k.cx,
                k.cy,
                behind * 100.0
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::cutout_camera_from_scan;

    fn synthetic(k: &Intrinsics, cfs: &Iso3) -> Grid<f32> {
        let sfc = cfs.inverse();
        let mut g = Grid::filled(k.width, k.height, 3, f32::NAN);
        for v in 0..k.height {
            for u in 0..k.width {
                if (u + v) % 5 == 0 {
                    continue; // holes
                }
                let depth = 2.0 + ((u * 7 + v * 3) % 11) as f64 * 0.3;
                let p = sfc.transform_point(&Point3::from(k.ray(u as f64, v as f64) * depth));
                g.pixel_mut(u, v).copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
            }
        }
        g
    }

    #[test]
    fn fit_recovers_intrinsics_and_check_rejects_wrong_pose() {
        let k = Intrinsics::from_hfov(64, 48, 60f64.to_radians());
        let cfs = cutout_camera_from_scan(120.0, -30.0);
        let xyz = synthetic(&k, &cfs);
        let fit = fit_intrinsics(Path::new("c.jpg.mat"), &xyz, &cfs).unwrap();
        assert!((fit.fx - k.fx).abs() < 1e-3 && (fit.cy - k.cy).abs() < 1e-3, "{fit:?} vs {k:?}");
        check_reprojection(Path::new("c.jpg.mat"), &xyz, &cfs, &fit, 0.05).unwrap();
        let wrong = cutout_camera_from_scan(150.0, -30.0);
        let e = check_reprojection(Path::new("c.jpg.mat"), &xyz, &wrong, &k, 1.0).unwrap_err();
        assert!(e.to_string().contains("c.jpg.mat") && e.to_string().contains("residual"), "{e}");
        // A fit under the wrong pose leaves a large residual too.
        let bad = fit_intrinsics(Path::new("c.jpg.mat"), &xyz, &cutout_camera_from_scan(120.0, 0.0));
        if let Ok(bk) = bad {
            assert!(
                check_reprojection(Path::new("c.jpg.mat"), &xyz, &cutout_camera_from_scan(120.0, 0.0), &bk, 1.0)
                    .is_err()
            );
        }
    }

    #[test]
    fn mat_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let k = Intrinsics::from_hfov(8, 6, 1.0);
        let cfs = cutout_camera_from_scan(30.0, 0.0);
        let xyz = synthetic(&k, &cfs);
        let rgb = Grid::from_vec(8, 6, 3, (0..144).map(|i| i as u8).collect()).unwrap();
        let p = dir.path().join("x.jpg.mat");
        write_cutout_mat(&p, &xyz, &rgb, &k).unwrap();
        let m = read_cutout_mat(&p, true).unwrap();
        assert_eq!(m.rgb.unwrap(), rgb);
        assert_eq!(m.k.unwrap().with_size(8, 6), k);
        for (a, b) in m.xyz.data.iter().zip(&xyz.data) {
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
    }

    /// Issue 14, defect 3: a garbled variable name inside a compressed element made `Kcut` or
    /// `RGBcut` vanish without an error (only the elements read were checked to their end).
    #[test]
    fn damaged_optional_variable_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let k = Intrinsics::from_hfov(8, 6, 1.0);
        let xyz = synthetic(&k, &cutout_camera_from_scan(30.0, 0.0));
        let rgb = Grid::from_vec(8, 6, 3, (0..144).map(|i| i as u8).collect()).unwrap();
        let p = dir.path().join("x.jpg.mat");
        write_cutout_mat(&p, &xyz, &rgb, &k).unwrap();
        // The same variables in stored (level 0) zlib blocks: names appear as plain bytes.
        let vars = rp_mat::read_all(&p).unwrap();
        let refs: Vec<(&str, &Value)> = vars.iter().map(|(n, v)| (n.as_str(), v)).collect();
        let stored = WriteOptions { compression_level: 0, ..WriteOptions::default() };
        rp_mat::write_file(&p, &refs, &stored).unwrap();
        let m = read_cutout_mat(&p, true).unwrap();
        assert!(m.k.is_some() && m.rgb.is_some());
        let bytes = std::fs::read(&p).unwrap();
        for name in [K_VARIABLE, RGB_VARIABLE] {
            let at = bytes.windows(name.len()).position(|w| w == name.as_bytes()).unwrap();
            let mut bad = bytes.clone();
            bad[at + 1] ^= 0x01; // `Kcut` -> `Jcut`-like: a name no listing would match
            let q = dir.path().join("bad.jpg.mat");
            std::fs::write(&q, &bad).unwrap();
            for want_rgb in [true, false] {
                let e = read_cutout_mat(&q, want_rgb).err().unwrap_or_else(|| panic!("{name}: damage not detected"));
                let msg = e.to_string();
                assert!(msg.contains("bad.jpg.mat") && !msg.contains('\n'), "{msg}");
            }
        }
        // Genuinely absent (or another, intact variable in its place): fine.
        let without: Vec<(&str, &Value)> = refs.iter().filter(|(n, _)| *n == XYZ_VARIABLE).copied().collect();
        let mut with_other = without.clone();
        with_other.push(("Kcux", refs.iter().find(|(n, _)| *n == K_VARIABLE).unwrap().1));
        for vars in [without, with_other] {
            rp_mat::write_file(&p, &vars, &WriteOptions::default()).unwrap();
            let m = read_cutout_mat(&p, true).unwrap();
            assert!(m.k.is_none() && m.rgb.is_none());
        }
    }
}
