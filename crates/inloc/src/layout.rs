//! The conventions of the InLoc layout: file names, the cut-out pose from its name, grid-shape
//! sidecars and the alignment (`P_after`) text files.

use crate::error::{InlocError, Result, io_err, layout};
use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use rp_core::Iso3;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

pub const DATABASE_DIR: &str = "database";
pub const SCANS_DIR: &str = "database/scans";
pub const CUTOUTS_DIR: &str = "database/cutouts";
pub const ALIGNMENTS_DIR: &str = "database/alignments";
pub const SCAN_SUFFIX: &str = ".ptx.mat";
pub const GRID_SUFFIX: &str = ".grid.txt";
pub const CUTOUT_MAT_SUFFIX: &str = ".jpg.mat";
pub const LABELS_SUFFIX: &str = ".labels.png";
pub const NORMALS_SUFFIX: &str = ".normals.npy";
/// Lossless copy of a query's pixels written by the exporter next to its JPEG.
pub const LOSSLESS_SUFFIX: &str = ".rgb.png";
/// 1-based line of the alignment file where the 4×4 `P_after` starts (lines 8–11).
pub const P_AFTER_FIRST_LINE: usize = 8;

/// Order of the points of a `*.ptx.mat` in its scanner grid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PointOrder {
    /// PTX file order: column by column, the rows of one column consecutive
    /// (point `i` is row `i % rows`, column `i / rows`).
    #[default]
    ColumnMajor,
    /// Row by row (point `i` is row `i / cols`, column `i % cols`).
    RowMajor,
}

impl PointOrder {
    pub fn as_str(self) -> &'static str {
        match self {
            PointOrder::ColumnMajor => "column-major",
            PointOrder::RowMajor => "row-major",
        }
    }
}

/// The scanner grid of a scan: `rows × cols` points in `order`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridShape {
    pub rows: usize,
    pub cols: usize,
    pub order: PointOrder,
}

/// `<scene>_scan_<id>.ptx.mat` → `(scene, id)`.
pub fn parse_scan_file(file_name: &str) -> Option<(String, String)> {
    let stem = file_name.strip_suffix(SCAN_SUFFIX)?;
    let (scene, id) = stem.split_once("_scan_")?;
    (!scene.is_empty() && !id.is_empty()).then(|| (scene.to_string(), id.to_string()))
}

/// `<scene>_cutout_<id>_<theta>_<phi>.jpg` → `(scene, id, theta_deg, phi_deg)`.
pub fn parse_cutout_file(file_name: &str) -> Option<(String, String, f64, f64)> {
    let stem = file_name.strip_suffix(".jpg")?;
    let (rest, phi) = stem.rsplit_once('_')?;
    let (rest, theta) = rest.rsplit_once('_')?;
    let (scene, id) = rest.split_once("_cutout_")?;
    let theta: f64 = theta.parse().ok()?;
    let phi: f64 = phi.parse().ok()?;
    (!scene.is_empty() && !id.is_empty() && theta.is_finite() && phi.is_finite())
        .then(|| (scene.to_string(), id.to_string(), theta, phi))
}

/// The record name of a scan: `<floor>_<id>` (e.g. `DUC1_024`).
pub fn scan_name(floor: &str, id: &str) -> String {
    format!("{floor}_{id}")
}

/// The record name of a cut-out: `<scan>_yaw<θ>_pitch<±φ>` with the angles rounded to whole
/// degrees, the project's database-image naming (as the built-in generator names them).
pub fn db_image_name(scan: &str, yaw_deg: f64, pitch_deg: f64) -> String {
    format!("{scan}_yaw{:03}_pitch{:+03}", yaw_deg.round() as i64, pitch_deg.round() as i64)
}

/// A cut-out's `camera_from_scan`: camera at the scan origin; forward direction at azimuth
/// `yaw` (counter-clockwise about the scan's +z, from +x) and elevation `pitch` (positive up);
/// image x horizontal (to the right), image y as close to scan −z (down) as possible; no roll.
///
/// At yaw = pitch = 0 the camera looks along scan +x, image x is scan −y, image y is scan −z.
pub fn cutout_camera_from_scan(yaw_deg: f64, pitch_deg: f64) -> Iso3 {
    let (st, ct) = yaw_deg.to_radians().sin_cos();
    let (sp, cp) = pitch_deg.to_radians().sin_cos();
    // Rows: the camera axes x, y, z in scan coordinates.
    let camera_from_scan = Matrix3::new(st, -ct, 0.0, sp * ct, sp * st, -cp, cp * ct, cp * st, sp);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(camera_from_scan));
    Iso3::from_parts(Translation3::identity(), rot)
}

/// Largest camera offset from the scan origin (m) and rotation difference (rad) accepted when a
/// pose is turned back into a cut-out name.
pub const CUTOUT_POSE_TOLERANCE: f64 = 1e-9;

/// Yaw in `[0, 360)` and pitch (degrees) of a `camera_from_scan`, if it is a cut-out pose
/// (camera at the scan origin, no roll) within [`CUTOUT_POSE_TOLERANCE`]; angles that are within
/// 1e-9° of a multiple of 1e-6° are snapped to it so that file names stay short.
pub fn cutout_angles(camera_from_scan: &Iso3) -> Option<(f64, f64)> {
    if camera_from_scan.translation.vector.norm() > CUTOUT_POSE_TOLERANCE {
        return None;
    }
    let m = camera_from_scan.rotation.to_rotation_matrix().into_inner();
    let f = m.row(2);
    let pitch = f[2].clamp(-1.0, 1.0).asin().to_degrees();
    let yaw = if f[0].hypot(f[1]) > 1e-6 { f[1].atan2(f[0]) } else { m[(0, 0)].atan2(-m[(0, 1)]) }.to_degrees();
    let snap = |d: f64| {
        let r = (d * 1e6).round() / 1e6;
        if (r - d).abs() < 1e-9 { r } else { d }
    };
    let mut yaw = snap(if yaw < 0.0 { yaw + 360.0 } else { yaw });
    if yaw >= 360.0 {
        yaw -= 360.0;
    }
    let pitch = snap(pitch) + 0.0; // + 0.0 turns −0 into 0
    let yaw = yaw + 0.0;
    let back = cutout_camera_from_scan(yaw, pitch);
    (back.rotation.angle_to(&camera_from_scan.rotation) <= CUTOUT_POSE_TOLERANCE).then_some((yaw, pitch))
}

/// An angle as written in a cut-out file name: an integer when it is one, else the shortest
/// decimal that reads back to the same f64.
pub fn format_angle(deg: f64) -> String {
    if deg == deg.round() && deg.abs() < 1e15 { format!("{}", deg as i64) } else { format!("{deg}") }
}

/// `<scene>_cutout_<id>_<theta>_<phi>.jpg`.
pub fn cutout_file_name(scene: &str, id: &str, yaw_deg: f64, pitch_deg: f64) -> String {
    format!("{scene}_cutout_{id}_{}_{}.jpg", format_angle(yaw_deg), format_angle(pitch_deg))
}

/// The alignment file of scan `<scene>_scan_<id>` on `floor`, relative to the dataset root.
pub fn alignment_rel_path(floor: &str, scene: &str, id: &str) -> String {
    format!("{ALIGNMENTS_DIR}/{floor}/transformations/{scene}_trans_{id}.txt")
}

/// Reads `P_after` (lines 8–11, scan → world) from an alignment file and checks it is rigid.
pub fn read_alignment(path: &Path) -> Result<Iso3> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    parse_alignment(path, &text)
}

/// Parses the text of an alignment file (see [`read_alignment`]).
pub fn parse_alignment(path: &Path, text: &str) -> Result<Iso3> {
    let lines: Vec<&str> = text.lines().collect();
    let mut m = Matrix4::zeros();
    for r in 0..4 {
        let line_no = P_AFTER_FIRST_LINE + r;
        let line = lines.get(line_no - 1).ok_or_else(|| InlocError::BadLine {
            path: path.to_path_buf(),
            line: line_no,
            message: format!("file has {} lines; P_after must be on lines 8-11", lines.len()),
        })?;
        let vals: Vec<&str> = line.split_whitespace().collect();
        if vals.len() != 4 {
            return Err(InlocError::BadLine {
                path: path.to_path_buf(),
                line: line_no,
                message: format!("expected 4 numbers of P_after, found {:?}", line.trim()),
            });
        }
        for (c, v) in vals.iter().enumerate() {
            m[(r, c)] = v.parse::<f64>().map_err(|_| InlocError::BadLine {
                path: path.to_path_buf(),
                line: line_no,
                message: format!("bad number {v:?} in P_after"),
            })?;
        }
    }
    rp_core::pose::iso_from_matrix4(&m).map_err(|source| InlocError::NotRigid {
        path: path.to_path_buf(),
        what: "P_after (lines 8-11)".into(),
        source,
    })
}

/// The text of an alignment file holding `world_from_scan` as `P_after` on lines 8–11.
pub fn alignment_text(scan: &str, world_from_scan: &Iso3) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# alignment of scan {scan}, written by rightplace in the InLoc layout");
    s.push_str("# lines 8-11: P_after, the 4x4 transform from scan to world coordinates\n");
    s.push_str("P_before\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let m = world_from_scan.to_homogeneous();
    for r in 0..4 {
        let _ = writeln!(s, "{} {} {} {}", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]);
    }
    s
}

/// Reads a grid-shape sidecar: `rows cols [column-major|row-major]`, `#` comments allowed.
pub fn read_grid_sidecar(path: &Path) -> Result<GridShape> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let words: Vec<&str> =
        text.lines().map(|l| l.split('#').next().unwrap_or("")).flat_map(str::split_whitespace).collect();
    let bad = || layout(path, "expected `rows cols [column-major|row-major]`");
    let (rows, cols, order) = match words.as_slice() {
        [r, c] => (r, c, PointOrder::ColumnMajor),
        [r, c, "column-major"] => (r, c, PointOrder::ColumnMajor),
        [r, c, "row-major"] => (r, c, PointOrder::RowMajor),
        _ => return Err(bad()),
    };
    let rows: usize = rows.parse().map_err(|_| bad())?;
    let cols: usize = cols.parse().map_err(|_| bad())?;
    if rows == 0 || cols == 0 {
        return Err(layout(path, format!("grid shape {rows}x{cols} is empty")));
    }
    Ok(GridShape { rows, cols, order })
}

/// The text of a grid-shape sidecar.
pub fn grid_sidecar_text(shape: &GridShape) -> String {
    format!(
        "# scanner grid of the .ptx.mat next to this file: rows cols point-order\n{} {} {}\n",
        shape.rows,
        shape.cols,
        shape.order.as_str()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn names_parse() {
        assert_eq!(parse_scan_file("DUC_scan_024.ptx.mat"), Some(("DUC".into(), "024".into())));
        assert_eq!(parse_scan_file("DUC_024.ptx.mat"), None);
        assert_eq!(parse_cutout_file("DUC_cutout_024_330_-30.jpg"), Some(("DUC".into(), "024".into(), 330.0, -30.0)));
        assert_eq!(parse_cutout_file("DUC_cutout_024_22.5_0.jpg"), Some(("DUC".into(), "024".into(), 22.5, 0.0)));
        assert_eq!(parse_cutout_file("DUC_cutout_024_x_0.jpg"), None);
        assert_eq!(db_image_name("DUC1_024", 30.0, -30.0), "DUC1_024_yaw030_pitch-30");
        assert_eq!(cutout_file_name("DUC", "024", 30.0, 0.0), "DUC_cutout_024_30_0.jpg");
        assert_eq!(cutout_file_name("DUC", "024", 22.5, -0.25), "DUC_cutout_024_22.5_-0.25.jpg");
    }

    #[test]
    fn cutout_axes() {
        let p = cutout_camera_from_scan(0.0, 0.0);
        // Looking along scan +x: a point ahead projects to the centre, scan +z is image up.
        assert!((p.transform_point(&Point3::new(2.0, 0.0, 0.0)) - Point3::new(0.0, 0.0, 2.0)).norm() < 1e-12);
        assert!(p.transform_vector(&Vector3::z()).y < -0.99);
        assert!(p.transform_vector(&-Vector3::y()).x > 0.99);
        // Yaw 90 looks along +y; pitch 30 looks up.
        let p = cutout_camera_from_scan(90.0, 30.0);
        let f = p.inverse_transform_vector(&Vector3::z());
        assert!((f - Vector3::new(0.0, 30f64.to_radians().cos(), 0.5)).norm() < 1e-12);
    }

    #[test]
    fn angles_round_trip() {
        for (y, p) in [(0.0, 0.0), (30.0, -30.0), (330.0, 30.0), (51.428571428571, 12.5), (359.0, -89.0)] {
            let (yy, pp) = cutout_angles(&cutout_camera_from_scan(y, p)).unwrap();
            assert!((yy - y).abs() < 1e-9 && (pp - p).abs() < 1e-9, "{y} {p} -> {yy} {pp}");
        }
        let rolled = Iso3::rotation(Vector3::new(0.0, 0.0, 0.1)) * cutout_camera_from_scan(30.0, 0.0);
        assert_eq!(cutout_angles(&rolled), None);
        let moved = Iso3::translation(0.1, 0.0, 0.0) * cutout_camera_from_scan(30.0, 0.0);
        assert_eq!(cutout_angles(&moved), None);
    }

    #[test]
    fn alignment_round_trip_and_rigidity() {
        let w = Iso3::new(Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.0, 0.0, 0.7));
        let text = alignment_text("s", &w);
        let back = parse_alignment(Path::new("a.txt"), &text).unwrap();
        assert!((back.to_homogeneous() - w.to_homogeneous()).abs().max() < 1e-12);
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        lines[7] = "2 0 0 0".into();
        let e = parse_alignment(Path::new("a.txt"), &lines.join("\n")).unwrap_err();
        assert!(matches!(e, InlocError::NotRigid { .. }) && e.to_string().contains("a.txt"), "{e}");
        let e = parse_alignment(Path::new("b.txt"), "1\n2\n").unwrap_err();
        assert!(e.to_string().contains("b.txt") && e.to_string().contains("line 8"), "{e}");
    }
}
