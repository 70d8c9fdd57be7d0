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

/// InLoc's scan → panorama rotation (`R_s2p` of `P_db.m`): rows are the panorama axes in scan
/// coordinates.
pub const SCAN_TO_PANORAMA: [[f64; 3]; 3] = [[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]];

/// A cut-out's `camera_from_scan` from the angles of its name `<scene>_cutout_<id>_<θ>_<φ>`,
/// exactly as InLoc's `P_db.m` builds it: camera at the scan origin, rotation
/// `R_p2c · R_s2p` with `R_s2p` = [`SCAN_TO_PANORAMA`] and `R_p2c = R_rpy(0, φ, θ)`, where
/// `R_rpy` negates each angle and multiplies `Rr(−roll) · Rp(−pitch) · Ry(−yaw)` (`Rp` about x,
/// `Ry` about y). Seen from the scan: the camera looks along azimuth `180° − θ` (counter-clockwise
/// about +z from +x) at elevation `φ` (positive up), image x horizontal, image y as close to scan
/// −z as possible; at θ = φ = 0 it looks along scan −x with image x = scan +y.
pub fn cutout_camera_from_scan(theta_deg: f64, phi_deg: f64) -> Iso3 {
    let (sp, cp) = (-phi_deg.to_radians()).sin_cos();
    let (sy, cy) = (-theta_deg.to_radians()).sin_cos();
    let rp = Matrix3::new(1.0, 0.0, 0.0, 0.0, cp, -sp, 0.0, sp, cp);
    let ry = Matrix3::new(cy, 0.0, sy, 0.0, 1.0, 0.0, -sy, 0.0, cy);
    let s = SCAN_TO_PANORAMA;
    let s2p = Matrix3::new(s[0][0], s[0][1], s[0][2], s[1][0], s[1][1], s[1][2], s[2][0], s[2][1], s[2][2]);
    let r = rp * ry * s2p;
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Iso3::from_parts(Translation3::identity(), rot)
}

/// Largest camera offset from the scan origin (m) and rotation difference (rad) accepted when a
/// pose is turned back into a cut-out name.
pub const CUTOUT_POSE_TOLERANCE: f64 = 1e-9;

/// θ in `[0, 360)` and φ (degrees) of a `camera_from_scan` in the convention of
/// [`cutout_camera_from_scan`], if it is a cut-out pose (camera at the scan origin, no roll)
/// within [`CUTOUT_POSE_TOLERANCE`]; angles that are within 1e-9° of a multiple of 1e-6° are
/// snapped to it so that file names stay short.
pub fn cutout_angles(camera_from_scan: &Iso3) -> Option<(f64, f64)> {
    if camera_from_scan.translation.vector.norm() > CUTOUT_POSE_TOLERANCE {
        return None;
    }
    let m = camera_from_scan.rotation.to_rotation_matrix().into_inner();
    let s = SCAN_TO_PANORAMA;
    let s2p = Matrix3::new(s[0][0], s[0][1], s[0][2], s[1][0], s[1][1], s[1][2], s[2][0], s[2][1], s[2][2]);
    // n = Rp(a) · Ry(b) with a = −φ, b = −θ: n[0] = (cos b, 0, sin b), n[2][1] = sin a, n[1][1] = cos a.
    let n = m * s2p.transpose();
    let phi = -n[(2, 1)].atan2(n[(1, 1)]).to_degrees();
    let theta = -n[(0, 2)].atan2(n[(0, 0)]).to_degrees();
    let snap = |d: f64| {
        let r = (d * 1e6).round() / 1e6;
        if (r - d).abs() < 1e-9 { r } else { d }
    };
    let mut theta = snap(if theta < 0.0 { theta + 360.0 } else { theta });
    if theta >= 360.0 {
        theta -= 360.0;
    }
    let phi = snap(phi) + 0.0; // + 0.0 turns −0 into 0
    let theta = theta + 0.0;
    let back = cutout_camera_from_scan(theta, phi);
    (back.rotation.angle_to(&camera_from_scan.rotation) <= CUTOUT_POSE_TOLERANCE).then_some((theta, phi))
}

/// The range of the angles of a cut-out name: θ in `[0, 360)`, φ in `[−90, 90]` (InLoc's are
/// θ = 0, 30, …, 330 and φ = −30, 0, 30). `None` when both are in range, else the reason.
pub fn cutout_angle_range_error(theta_deg: f64, phi_deg: f64) -> Option<String> {
    if !(0.0..360.0).contains(&theta_deg) {
        Some(format!("theta {theta_deg} is outside [0, 360)"))
    } else if !(-90.0..=90.0).contains(&phi_deg) {
        Some(format!("phi {phi_deg} is outside [-90, 90]"))
    } else {
        None
    }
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
    let text = rp_io::read_text(path, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(path, e))?;
    parse_alignment(path, &text)
}

/// 1-based line where the 4×4 `P_before` starts (lines 2–5).
pub const P_BEFORE_FIRST_LINE: usize = 2;

/// Four whitespace-separated numbers of row `r` of `what` on 1-based line `line_no`.
fn matrix_row(path: &Path, lines: &[&str], line_no: usize, what: &str, first: usize) -> Result<[f64; 4]> {
    let bad = |message: String| InlocError::BadLine { path: path.to_path_buf(), line: line_no, message };
    let line = lines.get(line_no - 1).ok_or_else(|| {
        bad(format!(
            "file has {} lines; InLoc's load_WUSTL_transformation reads {what} from lines {first}-{} by position",
            lines.len(),
            first + 3
        ))
    })?;
    let vals: Vec<&str> = line.split_whitespace().collect();
    if vals.len() != 4 {
        return Err(bad(format!(
            "expected 4 numbers of {what} (lines {first}-{} by position, no comment lines), found {:?}",
            first + 3,
            line.trim()
        )));
    }
    let mut row = [0f64; 4];
    for (c, v) in vals.iter().enumerate() {
        row[c] = v.parse::<f64>().map_err(|_| bad(format!("bad number {v:?} in {what}")))?;
    }
    Ok(row)
}

/// Parses the text of an alignment file the way InLoc's `load_WUSTL_transformation.m` reads it,
/// by line position: line 1 a header, lines 2–5 the 4×4 `P_before`, line 6 anything, line 7 a
/// header, lines 8–11 the 4×4 `P_after` (scan → world, returned, checked rigid). A file with
/// extra lines before them (comments) or a matrix of three rows is an error naming the file and
/// the line.
pub fn parse_alignment(path: &Path, text: &str) -> Result<Iso3> {
    let lines: Vec<&str> = text.lines().collect();
    for r in 0..4 {
        matrix_row(path, &lines, P_BEFORE_FIRST_LINE + r, "P_before", P_BEFORE_FIRST_LINE)?;
    }
    let mut m = Matrix4::zeros();
    for r in 0..4 {
        let row = matrix_row(path, &lines, P_AFTER_FIRST_LINE + r, "P_after", P_AFTER_FIRST_LINE)?;
        for (c, v) in row.iter().enumerate() {
            m[(r, c)] = *v;
        }
    }
    rp_core::pose::iso_from_matrix4(&m).map_err(|source| InlocError::NotRigid {
        path: path.to_path_buf(),
        what: "P_after (lines 8-11)".into(),
        source,
    })
}

/// The text of an alignment file in the positional format InLoc reads (see
/// [`parse_alignment`]): header, `P_before` = identity, a line naming the scan, header, `P_after`
/// = `world_from_scan`; numbers in Rust's shortest round-trip form.
pub fn alignment_text(scan: &str, world_from_scan: &Iso3) -> String {
    let mut s = String::from("P_before\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let _ = writeln!(s, "scan {scan}");
    s.push_str("P_after\n");
    let m = world_from_scan.to_homogeneous();
    for r in 0..4 {
        let _ = writeln!(s, "{} {} {} {}", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]);
    }
    s
}

/// Reads a grid-shape sidecar: `rows cols [column-major|row-major]`, `#` comments allowed.
pub fn read_grid_sidecar(path: &Path) -> Result<GridShape> {
    let text = rp_io::read_text(path, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(path, e))?;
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
        // P_db at θ = φ = 0: looking along scan −x, scan +z is image up, image x is scan +y.
        assert!((p.transform_point(&Point3::new(-2.0, 0.0, 0.0)) - Point3::new(0.0, 0.0, 2.0)).norm() < 1e-12);
        assert!(p.transform_vector(&Vector3::z()).y < -0.99);
        assert!(p.transform_vector(&Vector3::y()).x > 0.99);
        // θ = 90 looks along +y; φ = 30 looks up; θ = 30 looks at azimuth 150°.
        let p = cutout_camera_from_scan(90.0, 30.0);
        let f = p.inverse_transform_vector(&Vector3::z());
        assert!((f - Vector3::new(0.0, 30f64.to_radians().cos(), 0.5)).norm() < 1e-12);
        let f = cutout_camera_from_scan(30.0, 0.0).inverse_transform_vector(&Vector3::z());
        let a = 150f64.to_radians();
        assert!((f - Vector3::new(a.cos(), a.sin(), 0.0)).norm() < 1e-12);
        // The literal matrix P_db.m builds at θ = 0, φ = 0 is R_s2p itself.
        let m = cutout_camera_from_scan(0.0, 0.0).rotation.to_rotation_matrix().into_inner();
        for (r, row) in SCAN_TO_PANORAMA.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                assert!((m[(r, c)] - v).abs() < 1e-15);
            }
        }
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
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!((lines.len(), lines[0], lines[1], lines[6]), (11, "P_before", "1 0 0 0", "P_after"));
        let back = parse_alignment(Path::new("a.txt"), &text).unwrap();
        assert_eq!(back.to_homogeneous(), w.to_homogeneous());
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        lines[7] = "2 0 0 0".into();
        let e = parse_alignment(Path::new("a.txt"), &lines.join("\n")).unwrap_err();
        assert!(matches!(e, InlocError::NotRigid { .. }) && e.to_string().contains("a.txt"), "{e}");
        let e = parse_alignment(Path::new("b.txt"), "1\n2\n").unwrap_err();
        assert!(e.to_string().contains("b.txt") && e.to_string().contains("line 2"), "{e}");
    }

    #[test]
    fn alignment_with_comment_lines_or_three_rows_is_refused() {
        let w = Iso3::new(Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.0, 0.0, 0.7));
        // The old export: two comment lines first (InLoc's reader takes line 2 as a P_before row).
        let commented = format!("# alignment of scan s\n# lines 8-11: P_after\n{}", alignment_text("s", &w));
        let e = parse_alignment(Path::new("c.txt"), &commented).unwrap_err().to_string();
        assert!(e.starts_with("c.txt: line 2:") && e.contains("P_before") && !e.contains('\n'), "{e}");
        // P_after of three rows.
        let full = alignment_text("s", &w);
        let three: Vec<&str> = full.lines().take(10).collect();
        let e = parse_alignment(Path::new("t.txt"), &three.join("\n")).unwrap_err().to_string();
        assert!(e.starts_with("t.txt: line 11:") && e.contains("P_after"), "{e}");
    }
}
