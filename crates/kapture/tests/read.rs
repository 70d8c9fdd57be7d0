//! A small kapture dataset written with `PartWriter` (a wall seen by an RGB-D rig whose depth and
//! colour sensors differ in size, focal length and pose) read back: scans keep the depth grid,
//! colours come from projecting into the colour image, database images carry the depth's
//! points, queries their ground truth, candidates their database image; and every kind of
//! damage is one line naming the file and line.

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rp_core::dataset::{ScanProjection, Split};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_kapture::write::{PartWriter, candidate_line};
use rp_kapture::{KaptureDataset, KaptureOptions, Uncoloured};

fn depth_k() -> Intrinsics {
    Intrinsics { width: 16, height: 12, fx: 12.0, fy: 12.5, cx: 7.5, cy: 5.5 }
}
fn colour_k() -> Intrinsics {
    Intrinsics { width: 20, height: 15, fx: 18.0, fy: 18.0, cx: 9.25, cy: 7.0 }
}
/// colour_from_rig: 3 cm to the side, turned 2° about y; the depth sensor is the rig.
fn colour_from_rig() -> Iso3 {
    Iso3::from_parts(
        Translation3::new(-0.03, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2f64.to_radians()),
    )
}
fn rig_from_world(i: u64) -> Iso3 {
    Iso3::from_parts(
        Translation3::new(0.1 * i as f64, -0.2, 0.5),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05 * i as f64),
    )
}

/// A wall at depth 2 m (+0.01 m per column), no return in the first pixel.
fn depth_map() -> Grid<f32> {
    let k = depth_k();
    let mut g = Grid::filled(k.width, k.height, 1, 0f32);
    for v in 0..k.height {
        for u in 0..k.width {
            g.data[v * k.width + u] = 2.0 + 0.01 * u as f32;
        }
    }
    g.data[0] = f32::NAN;
    g
}

/// A colour image whose red and green are the pixel's column and row (×10).
fn colour_image() -> Grid<u8> {
    let k = colour_k();
    let mut g = Grid::filled(k.width, k.height, 3, 0u8);
    for v in 0..k.height {
        for u in 0..k.width {
            let i = (v * k.width + u) * 3;
            g.data[i..i + 3].copy_from_slice(&[(u * 10) as u8, (v * 10) as u8, 200]);
        }
    }
    g
}

fn query_k() -> Intrinsics {
    Intrinsics::centered(24, 18, 20.0)
}

/// Writes the dataset: 3 mapping frames, 3 queries (two with ground truth), candidates.
fn write(root: &Path) {
    let mut m = PartWriter::create(&root.join("mapping")).unwrap();
    m.sensor("depth0", "depth", &depth_k());
    m.sensor("rgb0", "camera", &colour_k());
    m.sensor_line("gps0, , gnss, EPSG:4326");
    m.rig("rig", "depth0", &Iso3::identity());
    m.rig("rig", "rgb0", &colour_from_rig());
    for i in 0..3u64 {
        m.pose(i, "rig", &rig_from_world(i));
        m.depth(i, "depth0", &format!("d/{i:05}.depth"), &depth_map()).unwrap();
        m.image(i, "rgb0", &format!("c/{i:05}.png"), &colour_image()).unwrap();
    }
    m.finish().unwrap();
    let mut q = PartWriter::create(&root.join("query")).unwrap();
    q.sensor("phone", "camera", &query_k());
    let mut img = Grid::filled(24, 18, 3, 0u8);
    img.data.iter_mut().enumerate().for_each(|(i, v)| *v = (i % 251) as u8);
    for (i, name) in ["q_a", "q_b", "q_c"].iter().enumerate() {
        q.image(i as u64, "phone", &format!("query/{name}.png"), &img).unwrap();
        if i < 2 {
            q.pose(i as u64, "phone", &rig_from_world(i as u64));
        }
    }
    q.finish().unwrap();
    let mut c = String::from("# name qw qx qy qz tx ty tz\n");
    c += &candidate_line("q_a.png", Some(&rig_from_world(2)));
    c += &candidate_line("q_a.png", Some(&rig_from_world(0)));
    c += &candidate_line("q_a.png", None);
    c += &format!("query/q_b.png {} 00001 7.5\n", candidate_line("x", Some(&rig_from_world(2)))[2..].trim());
    std::fs::write(root.join("candidates.txt"), c).unwrap();
    std::fs::write(root.join("train.txt"), "# training queries\nq_c\n").unwrap();
}

fn opts() -> KaptureOptions {
    KaptureOptions { train_queries: "train.txt".into(), ..Default::default() }
}

fn fixture() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("k");
    write(&root);
    (dir, root)
}

fn close(a: &Iso3, b: &Iso3) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 1e-12 && a.rotation.angle_to(&b.rotation) < 1e-12
}

#[test]
fn depth_frames_become_perspective_scans_coloured_through_the_colour_camera() {
    let (_d, root) = fixture();
    let ds = KaptureDataset::open(&root, &opts()).unwrap();
    let report = ds.validate_all().unwrap();
    assert_eq!((report.scans, report.db_images, report.queries, report.candidates), (3, 3, 3, 4));
    assert_eq!(report.failed_candidates, 1);
    let s = ds.load_scan(1).unwrap();
    assert_eq!(s.name, "00001");
    assert_eq!(s.floor, "kapture");
    assert_eq!(s.projection, ScanProjection::Perspective { intrinsics: depth_k() });
    assert!(close(&s.world_from_scan, &rig_from_world(1).inverse()));
    let (kd, kc) = (depth_k(), colour_k());
    let colour_from_depth = colour_from_rig();
    let (mut coloured, mut dropped) = (0, 0);
    for v in 0..kd.height {
        for u in 0..kd.width {
            let i = (v * kd.width + u) * 3;
            let p = &s.xyz.data[i..i + 3];
            let d = 2.0 + 0.01 * u as f64;
            if (u, v) == (0, 0) {
                assert!(p[0].is_nan(), "no return stays no point");
                continue;
            }
            let expect = kd.ray(u as f64, v as f64) * d;
            let q = colour_from_depth * Point3::from(expect);
            let uv = kc.project(&q).unwrap();
            let inside = uv.x >= -0.5 && uv.y >= -0.5 && uv.x < kc.width as f64 - 0.5 && uv.y < kc.height as f64 - 0.5;
            if !inside {
                assert!(p[0].is_nan(), "a point the colour camera does not see is dropped");
                dropped += 1;
                continue;
            }
            assert!((Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - expect).norm() < 1e-5);
            let c = &s.rgb.data[i..i + 3];
            // The colour is that of the colour pixel nearest the projection.
            assert!(
                (c[0] as f64 / 10.0 - uv.x).abs() <= 0.5 && (c[1] as f64 / 10.0 - uv.y).abs() <= 0.5,
                "{c:?} {uv:?}"
            );
            assert_eq!(c[2], 200);
            coloured += 1;
        }
    }
    assert!(coloured > 100 && dropped > 10, "coloured {coloured}, dropped {dropped}");

    let black =
        KaptureDataset::open(&root, &KaptureOptions { uncoloured_points: Uncoloured::Black, ..opts() }).unwrap();
    let sb = black.load_scan(1).unwrap();
    assert_eq!(sb.valid_points(), kd.width * kd.height - 1, "kept, black");
    assert_eq!(s.valid_points(), coloured);
}

#[test]
fn database_images_are_colour_frames_with_the_depths_points() {
    let (_d, root) = fixture();
    let ds = KaptureDataset::open(&root, &opts()).unwrap();
    let d = ds.load_db_image(2).unwrap();
    assert_eq!((d.name.as_str(), d.scan.as_str()), ("00002", "00002"));
    assert_eq!(d.intrinsics, colour_k());
    assert!(close(&d.camera_from_world, &(colour_from_rig() * rig_from_world(2))));
    assert_eq!(d.rgb, colour_image());
    let kc = colour_k();
    let mut with_point = 0;
    for v in 0..kc.height {
        for u in 0..kc.width {
            let p = &d.xyz.data[(v * kc.width + u) * 3..][..3];
            if p[0].is_nan() {
                continue;
            }
            // A scan-frame (depth camera) point; it projects into this very pixel.
            let q = colour_from_rig() * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let uv = kc.project(&q).unwrap();
            assert!((uv.x - u as f64).abs() <= 0.5 + 1e-6 && (uv.y - v as f64).abs() <= 0.5 + 1e-6);
            with_point += 1;
        }
    }
    assert!(with_point > 100, "{with_point} pixels with a point");
}

#[test]
fn queries_candidates_and_the_training_list() {
    let (_d, root) = fixture();
    let ds = KaptureDataset::open(&root, &opts()).unwrap();
    let names: Vec<&str> = ds.queries().iter().map(|q| q.name.as_str()).collect();
    assert_eq!(names, ["q_a", "q_b", "q_c"]);
    let q = ds.load_query(1).unwrap();
    assert_eq!((q.split, q.intrinsics), (Split::Test, query_k()));
    assert!(close(&q.gt_camera_from_world.unwrap(), &rig_from_world(1)));
    let c = ds.load_query(2).unwrap();
    assert_eq!(c.split, Split::Train);
    assert!(c.gt_camera_from_world.is_none() && c.labels.is_none() && c.normals.is_none());
    let cands = ds.candidates();
    let got: Vec<(&str, usize, &str, f64, bool)> = cands
        .iter()
        .map(|c| (c.query.as_str(), c.rank, c.db_image.as_str(), c.score, c.camera_from_world.is_some()))
        .collect();
    // Nearest database image by camera centre; NaN pose = failure (first database image);
    // explicit database image and score columns.
    assert_eq!(
        got,
        vec![
            ("q_a", 0, "00002", 3.0, true),
            ("q_a", 1, "00000", 2.0, true),
            ("q_a", 2, "00000", 1.0, false),
            ("q_b", 0, "00001", 7.5, true),
        ]
    );
}

/// Opens a damaged copy and returns the error text.
fn damaged(edit: impl FnOnce(&Path)) -> String {
    let (_d, root) = fixture();
    edit(&root);
    match KaptureDataset::open(&root, &opts()).and_then(|ds| ds.validate_all()) {
        Ok(_) => panic!("damaged dataset accepted"),
        Err(e) => e.to_string(),
    }
}

fn edit_line(path: &Path, line: usize, f: impl FnOnce(&str) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[line - 1] = f(&lines[line - 1]);
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

fn ends(err: &str, file: &str, rest: &str) {
    assert!(!err.contains('\n'), "one line: {err}");
    assert!(err.contains(file) && err.contains(rest), "{err:?} should name {file} and say {rest:?}");
}

#[test]
fn damage_is_one_line_naming_file_and_line() {
    let s = |root: &Path, f: &str| root.join("mapping/sensors").join(f);
    // sensors.txt lines: 1 version, 2 header, 3 depth0, 4 rgb0, 5 gps0.
    let e = damaged(|r| {
        edit_line(&s(r, "sensors.txt"), 4, |_| "rgb1, , camera, PINHOLE, 20, 15, 18, 18, 9.75, 7.5".into())
    });
    ends(&e, "mapping/sensors/rigs.txt:4", "sensor \"rgb0\" is not in sensors.txt");
    let e = damaged(|r| edit_line(&s(r, "sensors.txt"), 5, |_| "sonar0, , sonar".into()));
    ends(&e, "mapping/sensors/sensors.txt:5", "unknown sensor type \"sonar\"");
    let e = damaged(|r| {
        edit_line(&s(r, "sensors.txt"), 4, |l| {
            l.replace("PINHOLE, 20, 15, 18, 18, 9.75, 7.5", "OPENCV, 20, 15, 14, 14, 9.75, 7.5, 0.1, 0, 0, 0")
        })
    });
    ends(&e, "mapping/sensors/sensors.txt:4", "non-zero distortion");
    let e = damaged(|r| edit_line(&s(r, "trajectories.txt"), 4, |l| l.replace(", rig,", " rig,")));
    ends(&e, "mapping/sensors/trajectories.txt:4", "expected 9 fields");
    let e = damaged(|r| edit_line(&s(r, "trajectories.txt"), 5, |l| l.replacen("2, rig", "7, rig", 1)));
    ends(&e, "mapping/sensors/records_depth.txt:5", "record without a pose: sensor \"depth0\" has none at timestamp 2");
    let e = damaged(|r| edit_line(&s(r, "records_camera.txt"), 3, |l| l.replace("rgb0", "rgb9")));
    ends(&e, "mapping/sensors/records_camera.txt:3", "sensor \"rgb9\" is not in sensors.txt");
    let e = damaged(|r| edit_line(&s(r, "records_depth.txt"), 4, |l| l.replace("depth0", "rgb0")));
    ends(&e, "mapping/sensors/records_depth.txt:4", "sensor \"rgb0\" is not a depth sensor");
    let e = damaged(|r| std::fs::write(s(r, "records_data/d/00001.depth"), [0u8; 100]).unwrap());
    ends(&e, "mapping/sensors/records_depth.txt:4", "has 100 bytes, expected 16 x 12 x 4 = 768");
    let e = damaged(|r| std::fs::remove_file(s(r, "records_data/c/00002.png")).unwrap());
    ends(
        &e,
        "mapping/sensors/records_camera.txt:5",
        "1 record points to missing files: mapping/sensors/records_camera.txt:5 mapping/sensors/records_data/c/00002.png",
    );
    let e = damaged(|r| std::fs::remove_file(s(r, "sensors.txt")).unwrap());
    ends(&e, "mapping/sensors/sensors.txt", "missing file");
    let e = damaged(|r| edit_line(&s(r, "trajectories.txt"), 3, |l| l.replace("0, rig, ", "0, rig, 2, ")));
    ends(&e, "mapping/sensors/trajectories.txt:3", "expected 9 fields");
    let e = damaged(|r| edit_line(&s(r, "sensors.txt"), 1, |_| "# kapture format: 3.0".into()));
    ends(&e, "mapping/sensors/sensors.txt:1", "kapture format \"3.0\" is not supported");
    let e = damaged(|r| edit_line(&r.join("candidates.txt"), 2, |l| l.replacen("q_a.png", "nobody.png", 1)));
    ends(&e, "candidates.txt:2", "unknown query \"nobody.png\"");
    let e = damaged(|r| edit_line(&r.join("candidates.txt"), 5, |l| l.replace("00001", "00009")));
    ends(&e, "candidates.txt:5", "unknown database image \"00009\"");
    let e = damaged(|r| edit_line(&r.join("candidates.txt"), 3, |l| l.replacen(' ', " 2 ", 1)));
    ends(&e, "candidates.txt:3", "pose is not a rotation");
    let e = damaged(|r| std::fs::write(r.join("train.txt"), "q_z\n").unwrap());
    ends(&e, "train.txt", "training query \"q_z\" is not a query");
    let e = damaged(|r| edit_line(&s(r, "records_camera.txt"), 5, |l| l.replacen("2, ", "1, ", 1)));
    ends(&e, "mapping/sensors/records_camera.txt:5", "second colour record at timestamp 1 (first on line 4)");
}
