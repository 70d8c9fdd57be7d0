//! Writing the tiny dataset and reading it back gives the same records; every kind of damage is
//! reported with the file it is in.

use rp_dataset::{DatasetError, NativeDataset, write_dataset};
use rp_synth::{Dataset, SynthConfig, generate_in_memory};
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

/// Largest difference accepted between a written and a re-read pose (quaternion renormalisation).
const MAX_POSE_DIFF: f64 = 1e-12;

struct Fixture {
    dataset: Dataset,
    _dir: tempfile::TempDir,
    root: PathBuf,
}

static TINY: LazyLock<Fixture> = LazyLock::new(|| {
    let (dataset, _) = generate_in_memory(&SynthConfig::preset("tiny").unwrap()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("tiny");
    write_dataset(&dataset, &root).unwrap();
    Fixture { dataset, _dir: dir, root }
});

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// A scratch copy of the tiny dataset to damage.
fn scratch() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("copy");
    copy_dir(&TINY.root, &root);
    (dir, root)
}

fn pose_close(a: &rp_core::Iso3, b: &rp_core::Iso3) -> bool {
    (a.translation.vector - b.translation.vector).norm() < MAX_POSE_DIFF
        && a.rotation.angle_to(&b.rotation) < MAX_POSE_DIFF * 10.0
}

fn assert_names_file(err: &DatasetError, file: &str) {
    let text = err.to_string();
    assert!(text.contains(file), "error {text:?} should name {file}");
}

#[test]
fn read_back_equals_the_generated_dataset() {
    let ds = NativeDataset::open(&TINY.root).unwrap();
    let report = ds.validate_all().unwrap();
    let orig = &TINY.dataset;
    assert_eq!(report.scans, orig.scans.len());
    assert_eq!(report.db_images, orig.db_images.len());
    assert_eq!(report.queries, orig.queries.len());
    let back = ds.load_all().unwrap();
    assert_eq!(back.floors, orig.floors);
    let mut scans = orig.scans.clone();
    scans.sort_by(|a, b| a.name.cmp(&b.name));
    for (a, b) in scans.iter().zip(&back.scans) {
        assert_eq!((&a.name, &a.floor, &a.rgb), (&b.name, &b.floor, &b.rgb));
        assert_eq!(a.xyz.shape(), b.xyz.shape());
        assert!(a.xyz.data.iter().zip(&b.xyz.data).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(pose_close(&a.world_from_scan, &b.world_from_scan));
    }
    let mut dbs = orig.db_images.clone();
    dbs.sort_by(|a, b| a.name.cmp(&b.name));
    assert_eq!(dbs.len(), back.db_images.len());
    for (a, b) in dbs.iter().zip(&back.db_images) {
        assert_eq!(
            (&a.name, &a.scan, &a.intrinsics, &a.rgb, &a.labels),
            (&b.name, &b.scan, &b.intrinsics, &b.rgb, &b.labels)
        );
        assert!(a.xyz.data.iter().zip(&b.xyz.data).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(pose_close(&a.camera_from_world, &b.camera_from_world));
    }
    let mut queries = orig.queries.clone();
    queries.sort_by(|a, b| a.name.cmp(&b.name));
    for (a, b) in queries.iter().zip(&back.queries) {
        assert_eq!(
            (&a.name, a.split, &a.intrinsics, &a.rgb, &a.labels, &a.normals),
            (&b.name, b.split, &b.intrinsics, &b.rgb, &b.labels, &b.normals)
        );
        assert!(pose_close(a.gt_camera_from_world.as_ref().unwrap(), b.gt_camera_from_world.as_ref().unwrap()));
    }
    let mut cands = orig.candidates.clone();
    cands.sort_by(|a, b| a.query.cmp(&b.query).then(a.rank.cmp(&b.rank)));
    assert_eq!(cands.len(), back.candidates.len());
    for (a, b) in cands.iter().zip(&back.candidates) {
        assert_eq!((&a.query, a.rank, &a.db_image, a.score), (&b.query, b.rank, &b.db_image, b.score));
        match (&a.camera_from_world, &b.camera_from_world) {
            (Some(x), Some(y)) => assert!(pose_close(x, y)),
            (None, None) => {}
            _ => panic!("failure flag of {}/{} changed", a.query, a.db_image),
        }
    }
}

fn all_files(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = vec![];
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(root).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn streaming_writer_is_byte_identical_on_one_thread() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("streamed");
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    // the in-memory writer stores cut-out points; the preset leaves them out (compared in
    // tests/compact.rs at the root): compare like with like
    let mut cfg = SynthConfig::preset("tiny").unwrap();
    cfg.cutouts.xyz_storage = rp_synth::config::CutoutXyzStorage::Stored;
    pool.install(|| rp_dataset::generate_to_dir(&cfg, &root)).unwrap();
    let a = all_files(&TINY.root);
    let b = all_files(&root);
    assert_eq!(a.len(), b.len());
    for ((pa, da), (pb, db)) in a.iter().zip(&b) {
        assert_eq!(pa, pb);
        assert!(da == db, "{} differs", pa.display());
    }
}

#[test]
fn missing_file_is_named() {
    let (_d, root) = scratch();
    let victim = "db/F1_000_yaw000_pitch+00.png";
    std::fs::remove_file(root.join(victim)).unwrap();
    let err = NativeDataset::open(&root).unwrap().validate_all().unwrap_err();
    assert!(matches!(err, DatasetError::Missing { .. }), "{err}");
    assert_names_file(&err, victim);
    std::fs::remove_file(root.join("candidates.txt")).unwrap();
    let err = NativeDataset::open(&root).unwrap_err();
    assert_names_file(&err, "candidates.txt");
}

#[test]
fn partial_loads_are_the_parts_of_the_whole() {
    use rp_core::dataset::DbParts;
    let ds = NativeDataset::open(&TINY.root).unwrap();
    for i in [0, ds.num_db_images() - 1] {
        let all = ds.load_db_image(i).unwrap();
        let none = DbParts { rgb: false, xyz: false, labels: false };
        for (parts, rgb, xyz, labels) in [
            (DbParts { xyz: true, ..none }, false, true, false),
            (DbParts { labels: true, ..none }, false, false, true),
            (DbParts { rgb: true, ..none }, true, false, false),
            (none, false, false, false),
        ] {
            let d = ds.load_db_parts(i, parts).unwrap();
            assert_eq!(
                (&d.name, &d.scan, &d.intrinsics, &d.camera_from_world),
                (&all.name, &all.scan, &all.intrinsics, &all.camera_from_world)
            );
            assert_eq!(d.rgb.data.is_empty(), !rgb);
            assert!(!rgb || d.rgb == all.rgb);
            assert_eq!(d.xyz.data.is_empty(), !xyz);
            assert!(!xyz || d.xyz.data.iter().zip(&all.xyz.data).all(|(a, b)| a.to_bits() == b.to_bits()));
            assert_eq!(d.labels.as_ref(), if labels { all.labels.as_ref() } else { None });
        }
    }
    for i in 0..ds.num_scans() {
        let (points, whole) = (ds.load_scan_points(i).unwrap(), ds.load_scan(i).unwrap().xyz);
        assert_eq!(points.shape(), whole.shape());
        assert!(points.data.iter().zip(&whole.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}

#[test]
fn truncated_image_and_npy_are_named() {
    let (_d, root) = scratch();
    let png = root.join("queries/test_0000.full.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    let err = NativeDataset::open(&root).unwrap().validate_all().unwrap_err();
    assert!(matches!(err, DatasetError::Image { .. }), "{err}");
    assert_names_file(&err, "queries/test_0000.full.png");
    let (_d, root) = scratch();
    let npy = root.join("scans/F1_000.xyz.npy");
    let bytes = std::fs::read(&npy).unwrap();
    std::fs::write(&npy, &bytes[..bytes.len() - 7]).unwrap();
    let err = NativeDataset::open(&root).unwrap().validate_all().unwrap_err();
    assert!(matches!(err, DatasetError::Npy { .. }), "{err}");
    assert_names_file(&err, "scans/F1_000.xyz.npy");
}

fn edit_manifest(root: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = root.join("dataset.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn a_pose_that_is_not_a_rotation_is_named() {
    let (_d, root) = scratch();
    edit_manifest(&root, |v| {
        v["db_images"][3]["camera_from_world"]["q_wxyz"] = serde_json::json!([1.0, 1.0, 0.0, 0.0])
    });
    let err = NativeDataset::open(&root).unwrap_err();
    assert!(matches!(err, DatasetError::Pose { .. }), "{err}");
    assert_names_file(&err, "dataset.json");
}

#[test]
fn duplicate_names_and_wrong_format_are_rejected() {
    let (_d, root) = scratch();
    edit_manifest(&root, |v| {
        let q = v["queries"][0].clone();
        v["queries"].as_array_mut().unwrap().push(q);
    });
    let err = NativeDataset::open(&root).unwrap_err();
    assert!(matches!(err, DatasetError::DuplicateName { .. }), "{err}");
    let (_d, root) = scratch();
    edit_manifest(&root, |v| v["version"] = serde_json::json!(99));
    let err = NativeDataset::open(&root).unwrap_err();
    assert!(matches!(err, DatasetError::Format { .. }), "{err}");
}

#[test]
fn mismatched_image_and_xyz_sizes_are_named() {
    let (_d, root) = scratch();
    let victim = "db/F1_000_yaw030_pitch+00.xyz.npy";
    let k = &TINY.dataset.db_images[0].intrinsics;
    let (w, h) = (k.width, k.height - 1);
    rp_dataset::npy::write_f32(&root.join(victim), &[h, w, 3], &vec![0.0; w * h * 3]).unwrap();
    let err = NativeDataset::open(&root).unwrap().validate_all().unwrap_err();
    assert!(matches!(err, DatasetError::SizeMismatch { .. }), "{err}");
    assert_names_file(&err, victim);
}

#[test]
fn labels_out_of_range_are_named() {
    let (_d, root) = scratch();
    let victim = root.join("queries/test_0001.labels.png");
    let k = &TINY.dataset.queries[0].intrinsics;
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(
        k.width as u32,
        k.height as u32,
        image::Luma([200]),
    );
    img.save(&victim).unwrap();
    let err = NativeDataset::open(&root).unwrap().validate_all().unwrap_err();
    assert!(matches!(err, DatasetError::BadLabel { value: 200, .. }), "{err}");
    assert_names_file(&err, "test_0001.labels.png");
}

fn edit_candidates(root: &Path, f: impl FnOnce(&mut Vec<String>)) {
    let p = root.join("candidates.txt");
    let mut lines: Vec<String> = std::fs::read_to_string(&p).unwrap().lines().map(String::from).collect();
    f(&mut lines);
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
}

#[test]
fn unknown_names_in_candidates_are_named_with_their_line() {
    let (_d, root) = scratch();
    edit_candidates(&root, |l| l.push("nosuch_query F1_000_yaw000_pitch+00 1 0 0 0 0 0 0 5".into()));
    let err = NativeDataset::open(&root).unwrap_err();
    assert!(matches!(err, DatasetError::UnknownName { kind: "query", .. }), "{err}");
    assert_names_file(&err, "candidates.txt");
    let (_d, root) = scratch();
    edit_candidates(&root, |l| l.push("test_0000 F9_999_yaw000_pitch+00 1 0 0 0 0 0 0 5".into()));
    let err = NativeDataset::open(&root).unwrap_err();
    assert!(matches!(err, DatasetError::UnknownName { kind: "database image", .. }), "{err}");
}

#[test]
fn bad_number_names_its_line() {
    let (_d, root) = scratch();
    edit_candidates(&root, |l| {
        // line 4 of the file (two comment lines first)
        let mut f: Vec<String> = l[3].split(' ').map(String::from).collect();
        f[6] = "1.2.3".into();
        l[3] = f.join(" ");
    });
    let err = NativeDataset::open(&root).unwrap_err();
    assert!(matches!(err, DatasetError::BadNumber { line: 4, field: "tx", .. }), "{err}");
    assert_names_file(&err, "candidates.txt");
}

#[test]
fn nan_pose_is_a_recorded_failure_not_an_error() {
    let (_d, root) = scratch();
    edit_candidates(&root, |l| l.push("test_0000 F1_000_yaw000_pitch+00 NaN NaN NaN NaN NaN NaN NaN 3".into()));
    let ds = NativeDataset::open(&root).unwrap();
    let last = ds.candidates().iter().rfind(|c| c.query == "test_0000").unwrap();
    assert_eq!(last.db_image, "F1_000_yaw000_pitch+00");
    assert!(last.camera_from_world.is_none());
    assert_eq!(last.score, 3.0);
}
