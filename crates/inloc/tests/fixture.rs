//! The committed InLoc-layout fixture (written by scipy and Pillow, `tests/data/make_fixture.py`)
//! imports with the default options: PTX column order with a grid sidecar, (0,0,0) and NaN
//! points as no return, doubles as colours, P_after on lines 8–11, cut-out intrinsics fitted
//! from XYZcut (no Kcut), the query's 16-bit labels and pose, an ImgList with a NaN pose.

use nalgebra::Matrix4;
use rp_inloc::{InlocDataset, InlocOptions};
use serde_json::Value;
use std::path::Path;

/// Tolerances: coordinates pass through f32; the fit works on f64 XYZcut.
const MAX_XYZ_DIFF: f64 = 1e-5;
const MAX_FIT_DIFF_PX: f64 = 1e-6;
const MAX_POSE_DIFF: f64 = 1e-9;

fn data() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data"))
}

fn matrix4(v: &Value) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| v[r][c].as_f64().unwrap())
}

#[test]
fn scipy_written_fixture_imports() {
    let exp: Value = serde_json::from_str(&std::fs::read_to_string(data().join("expected.json")).unwrap()).unwrap();
    let ds = InlocDataset::open(&data().join("inloc_tiny"), &InlocOptions::default()).unwrap();
    let report = ds.validate_all().unwrap();
    assert_eq!((report.scans, report.db_images, report.queries, report.candidates), (1, 2, 1, 2));
    assert_eq!(report.failed_candidates, 1);
    assert_eq!(ds.floors(), ["DUC1"]);

    let s = ds.load_scan(0).unwrap();
    let es = &exp["scan"];
    assert_eq!(s.name, es["name"].as_str().unwrap());
    assert_eq!((s.xyz.height, s.xyz.width), (6, 8));
    let p = s.xyz.pixel(3, 1);
    for k in 0..3 {
        assert!((f64::from(p[k]) - es["point_r1_c3"][k].as_f64().unwrap()).abs() < MAX_XYZ_DIFF);
    }
    let rgb: Vec<u8> = es["rgb_r4_c6"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u8).collect();
    assert_eq!(s.rgb.pixel(6, 4), rgb.as_slice());
    for rc in es["invalid"].as_array().unwrap() {
        let (r, c) = (rc[0].as_u64().unwrap() as usize, rc[1].as_u64().unwrap() as usize);
        assert!(s.xyz.pixel(c, r).iter().all(|v| v.is_nan()), "point {r},{c} should be no return");
    }
    assert_eq!(s.valid_points(), 6 * 8 - 2);
    assert!((s.world_from_scan.to_homogeneous() - matrix4(&exp["world_from_scan"])).abs().max() < MAX_POSE_DIFF);

    for (i, ec) in exp["cutouts"].as_array().unwrap().iter().enumerate() {
        let name = ec["name"].as_str().unwrap();
        let idx = ds.cutouts().iter().position(|c| c.name == name).unwrap_or_else(|| panic!("no {name}"));
        assert_eq!(ds.cutout_path(name), Some(ec["file"].as_str().unwrap()));
        let d = ds.load_db_image(idx).unwrap();
        assert_eq!(d.scan, "DUC1_024");
        let k = d.intrinsics;
        assert!((k.fx - ec["fx"].as_f64().unwrap()).abs() < MAX_FIT_DIFF_PX, "cut-out {i}: {k:?}");
        assert!((k.fy - ec["fx"].as_f64().unwrap()).abs() < MAX_FIT_DIFF_PX, "cut-out {i}: {k:?}");
        assert!((k.cx - ec["cx"].as_f64().unwrap()).abs() < MAX_FIT_DIFF_PX, "cut-out {i}: {k:?}");
        assert!((k.cy - ec["cy"].as_f64().unwrap()).abs() < MAX_FIT_DIFF_PX, "cut-out {i}: {k:?}");
        let cfw = matrix4(&ec["camera_from_world"]);
        assert!((d.camera_from_world.to_homogeneous() - cfw).abs().max() < 1e-6, "cut-out {i}");
        let rgb: Vec<u8> = ec["rgb_v3_u5"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u8).collect();
        assert_eq!(d.rgb.pixel(5, 3), rgb.as_slice(), "RGBcut is preferred over the JPEG");
    }

    let q = ds.load_query(0).unwrap();
    let eq = &exp["query"];
    assert_eq!(q.name, eq["name"].as_str().unwrap());
    assert_eq!((q.intrinsics.width, q.intrinsics.height), (32, 24));
    assert!((q.intrinsics.fx - 32.0 * 28.0 / 36.0).abs() < 1e-12);
    assert_eq!(q.labels.as_ref().unwrap().at(3, 2, 0) as u64, eq["labels_v2_u3"].as_u64().unwrap());
    let gt = q.gt_camera_from_world.unwrap();
    let (qq, t) = rp_core::pose::qt_from_iso(&gt);
    let g: Vec<f64> = eq["gt"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert!(qq.iter().chain(&t).zip(&g).all(|(a, b)| (a - b).abs() < MAX_POSE_DIFF), "{qq:?} {t:?}");

    let c = ds.candidates();
    assert_eq!(c[0].db_image, exp["cutouts"][0]["name"].as_str().unwrap());
    assert_eq!(c[0].score, 120.0);
    let pg = &exp["candidates"]["P_good"];
    let m = rp_core::pose::matrix3x4(c[0].camera_from_world.as_ref().unwrap());
    for r in 0..3 {
        for col in 0..4 {
            assert!((m[r * 4 + col] - pg[r][col].as_f64().unwrap()).abs() < MAX_POSE_DIFF);
        }
    }
    assert_eq!(c[1].camera_from_world, None, "NaN pose is a recorded failure");
    assert_eq!((c[0].rank, c[1].rank), (0, 1));
}

#[test]
fn fixture_stays_small() {
    let mut total = 0;
    let mut stack = vec![data().to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() { stack.push(p) } else { total += std::fs::metadata(&p).unwrap().len() }
        }
    }
    assert!(total < 200_000, "fixture is {total} bytes");
}
