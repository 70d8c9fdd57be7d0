//! A perspective depth frame as a scan: the manifest's optional `projection` field is written
//! and read back, absent means panoramic, and a camera that does not fit the grid is refused.

use rp_core::dataset::{Scan, ScanProjection};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_dataset::{DatasetError, NativeDataset, write_dataset};
use rp_synth::Dataset;

/// A 6 × 8 depth frame of a wall 2 m in front of the camera, back-projected with `k`.
fn depth_frame(name: &str, projection: ScanProjection) -> Scan {
    let (w, h) = (8, 6);
    let k = Intrinsics::centered(w, h, 7.0);
    let mut xyz = Grid::filled(w, h, 3, f32::NAN);
    let mut rgb = Grid::filled(w, h, 3, 0u8);
    for v in 0..h {
        for u in 0..w {
            let p = k.ray(u as f64, v as f64) * 2.0;
            let i = (v * w + u) * 3;
            xyz.data[i..i + 3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
            rgb.data[i..i + 3].copy_from_slice(&[(u * 30) as u8, (v * 40) as u8, 7]);
        }
    }
    Scan {
        name: name.into(),
        floor: "F1".into(),
        world_from_scan: Iso3::translation(1.0, 2.0, 1.5),
        xyz,
        rgb,
        projection,
    }
}

fn dataset(scans: Vec<Scan>) -> Dataset {
    Dataset { floors: vec!["F1".into()], scans, ..Default::default() }
}

#[test]
fn a_perspective_scan_reads_back_with_its_camera_and_a_panorama_writes_no_field() {
    let k = Intrinsics::centered(8, 6, 7.0);
    let persp = depth_frame("F1_000", ScanProjection::Perspective { intrinsics: k });
    let pano = depth_frame("F1_001", ScanProjection::Panoramic);
    let dir = tempfile::tempdir().unwrap();
    write_dataset(&dataset(vec![persp.clone(), pano.clone()]), dir.path()).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("dataset.json")).unwrap()).unwrap();
    assert_eq!(manifest["scans"][0]["projection"]["kind"], "perspective");
    assert_eq!(manifest["scans"][0]["projection"]["intrinsics"]["fx"], 7.0);
    assert!(manifest["scans"][1].get("projection").is_none(), "a panorama is written as before");
    let ds = NativeDataset::open(dir.path()).unwrap();
    ds.validate_all().unwrap();
    let back = ds.load_scan(0).unwrap();
    assert_eq!(back.projection, ScanProjection::Perspective { intrinsics: k });
    assert_eq!(back.xyz, persp.xyz);
    assert_eq!(back.rgb, persp.rgb);
    assert_eq!(ds.load_scan(1).unwrap().projection, ScanProjection::Panoramic);
}

#[test]
fn an_explicit_panoramic_kind_reads_and_a_camera_of_another_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(&dataset(vec![depth_frame("F1_000", ScanProjection::Panoramic)]), dir.path()).unwrap();
    let path = dir.path().join("dataset.json");
    let original: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = original.clone();
        f(&mut v);
        std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    };
    edit(&|v| v["scans"][0]["projection"] = serde_json::json!({"kind": "panoramic"}));
    assert_eq!(NativeDataset::open(dir.path()).unwrap().load_scan(0).unwrap().projection, ScanProjection::Panoramic);

    let wrong = Intrinsics::centered(6, 8, 7.0);
    edit(&|v| v["scans"][0]["projection"] = serde_json::json!({"kind": "perspective", "intrinsics": wrong}));
    let err = NativeDataset::open(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::Format { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("dataset.json") && text.contains("F1_000") && text.contains("6x8"), "{text}");

    edit(&|v| v["scans"][0]["projection"] = serde_json::json!({"kind": "fisheye"}));
    let err = NativeDataset::open(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::Json { .. }) && err.to_string().contains("dataset.json"), "{err}");

    let err = rp_dataset::write_dataset(
        &dataset(vec![depth_frame("F1_000", ScanProjection::Perspective { intrinsics: wrong })]),
        &dir.path().join("w"),
    )
    .unwrap_err();
    assert!(err.to_string().contains("F1_000.xyz.npy"), "{err}");
}
