//! The tiny built-in dataset, exported to the InLoc layout and read back with `InlocDataset`,
//! gives the records of the native import; damaged InLoc files are refused, naming the file.

use rp_core::Iso3;
use rp_dataset::NativeDataset;
use rp_inloc::{InlocDataset, InlocError, InlocOptions, export_native_as_inloc};
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

/// Largest pose difference (m, rad) between the native and the InLoc import.
const MAX_POSE_DIFF: f64 = 1e-9;
/// Intrinsics travel as doubles in `Kcut`; allow only rounding.
const MAX_INTRINSICS_DIFF: f64 = 1e-12;

struct Fixture {
    native: PathBuf,
    inloc: PathBuf,
}

/// Generated once per test process under the target directory, in a folder of its own (nextest
/// runs each test in its own process, concurrently); folders of finished processes are removed
/// first (a static is never dropped, so a temporary directory would leak).
static TINY: LazyLock<Fixture> = LazyLock::new(|| {
    let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("rp-inloc-roundtrip");
    if let Ok(entries) = std::fs::read_dir(&base) {
        for e in entries.flatten() {
            let pid = e.file_name().to_string_lossy().parse::<u32>().ok();
            if pid.is_some_and(|p| !Path::new(&format!("/proc/{p}")).exists()) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let dir = base.join(std::process::id().to_string());
    let _ = std::fs::remove_dir_all(&dir);
    let native = dir.join("native");
    let inloc = dir.join("inloc");
    rp_dataset::generate_to_dir(&rp_synth::SynthConfig::preset("tiny").unwrap(), &native).unwrap();
    let ds = NativeDataset::open(&native).unwrap();
    let report = export_native_as_inloc(&ds, &inloc).unwrap();
    assert_eq!(report.scans, ds.num_scans());
    assert_eq!(report.db_images, ds.num_db_images());
    Fixture { native, inloc }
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

/// A scratch copy of the exported dataset to damage.
fn scratch() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("copy");
    copy_dir(&TINY.inloc, &root);
    (dir, root)
}

fn opts() -> InlocOptions {
    InlocOptions::for_native_export()
}

fn pose_close(a: &Iso3, b: &Iso3) -> bool {
    (a.translation.vector - b.translation.vector).norm() < MAX_POSE_DIFF
        && a.rotation.angle_to(&b.rotation) < MAX_POSE_DIFF
}

fn same_f32(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y || (x.is_nan() && y.is_nan()))
}

fn assert_names(err: &InlocError, file: &str) {
    let text = err.to_string();
    assert!(text.contains(file), "error {text:?} should name {file}");
}

/// Opens and validates `root`, expecting an error that names `file`.
fn expect_error(root: &Path, file: &str) -> InlocError {
    let err = match InlocDataset::open(root, &opts()) {
        Err(e) => e,
        Ok(ds) => ds.validate_all().expect_err("damaged dataset validated"),
    };
    assert_names(&err, file);
    err
}

fn first_file(dir: &Path, suffix: &str) -> PathBuf {
    let mut stack = vec![dir.to_path_buf()];
    let mut found = vec![];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().ends_with(suffix) {
                found.push(p);
            }
        }
    }
    found.sort();
    found.into_iter().next().unwrap_or_else(|| panic!("no {suffix} under {}", dir.display()))
}

#[test]
fn export_reads_back_as_the_native_records() {
    let native = NativeDataset::open(&TINY.native).unwrap();
    let inloc = InlocDataset::open(&TINY.inloc, &opts()).unwrap();
    let report = inloc.validate_all().unwrap();
    assert_eq!(report.scans, native.num_scans());
    assert_eq!(report.db_images, native.num_db_images());
    assert_eq!(report.queries, native.num_queries());
    assert_eq!(inloc.floors(), native.floors());

    for i in 0..native.num_scans() {
        let (a, b) = (native.load_scan(i).unwrap(), inloc.load_scan(i).unwrap());
        assert_eq!((&a.name, &a.floor), (&b.name, &b.floor));
        assert!(pose_close(&a.world_from_scan, &b.world_from_scan), "scan {}", a.name);
        assert_eq!(a.xyz.shape(), b.xyz.shape(), "scan {}", a.name);
        assert!(same_f32(&a.xyz.data, &b.xyz.data), "scan {} xyz", a.name);
        assert_eq!(a.rgb, b.rgb, "scan {} rgb", a.name);
    }
    for i in 0..native.num_db_images() {
        let (a, b) = (native.load_db_image(i).unwrap(), inloc.load_db_image(i).unwrap());
        assert_eq!((&a.name, &a.scan), (&b.name, &b.scan));
        assert!(pose_close(&a.camera_from_world, &b.camera_from_world), "db {}", a.name);
        let (ka, kb) = (a.intrinsics, b.intrinsics);
        assert_eq!((ka.width, ka.height), (kb.width, kb.height));
        for (x, y) in [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)] {
            assert!((x - y).abs() < MAX_INTRINSICS_DIFF, "db {} intrinsics {ka:?} vs {kb:?}", a.name);
        }
        assert_eq!(a.rgb, b.rgb, "db {} rgb", a.name);
        assert!(same_f32(&a.xyz.data, &b.xyz.data), "db {} xyz", a.name);
        assert_eq!(a.labels, b.labels, "db {} labels", a.name);
    }
    for i in 0..native.num_queries() {
        let (a, b) = (native.load_query(i).unwrap(), inloc.load_query(i).unwrap());
        assert_eq!((&a.name, a.split), (&b.name, b.split));
        assert_eq!(a.intrinsics, b.intrinsics, "query {}", a.name);
        assert_eq!(a.rgb, b.rgb, "query {}", a.name);
        match (&a.gt_camera_from_world, &b.gt_camera_from_world) {
            (Some(x), Some(y)) => assert!(pose_close(x, y), "query {}", a.name),
            (None, None) => {}
            _ => panic!("query {}: ground truth presence differs", a.name),
        }
        assert_eq!(a.labels, b.labels, "query {}", a.name);
        assert_eq!(a.normals.as_ref().map(|n| n.shape()), b.normals.as_ref().map(|n| n.shape()));
        if let (Some(x), Some(y)) = (&a.normals, &b.normals) {
            assert!(same_f32(&x.data, &y.data), "query {} normals", a.name);
        }
    }
    let (ca, cb) = (native.candidates(), inloc.candidates());
    assert_eq!(ca.len(), cb.len());
    for (a, b) in ca.iter().zip(cb) {
        assert_eq!((&a.query, a.rank, &a.db_image), (&b.query, b.rank, &b.db_image));
        assert_eq!(a.score, b.score);
        match (&a.camera_from_world, &b.camera_from_world) {
            (Some(x), Some(y)) => assert!(pose_close(x, y), "candidate {} {}", a.query, a.rank),
            (None, None) => {}
            _ => panic!("candidate {} {}: NaN-ness differs", a.query, a.rank),
        }
    }
}

#[test]
fn cutout_intrinsics_are_fitted_when_not_stored() {
    // Without Kcut the intrinsics come from the least-squares fit of XYZcut; they match the
    // generator's to f32 precision and the reprojection check passes.
    let (_d, root) = scratch();
    let mat = first_file(&root.join("database/cutouts"), ".jpg.mat");
    let vars = rp_mat::read_all(&mat).unwrap();
    let keep: Vec<(&str, &rp_mat::Value)> =
        vars.iter().filter(|(n, _)| n != "Kcut").map(|(n, v)| (n.as_str(), v)).collect();
    rp_mat::write_file(&mat, &keep, &rp_mat::WriteOptions::default()).unwrap();
    let ds = InlocDataset::open(&root, &opts()).unwrap();
    let i = ds.cutouts().iter().position(|c| c.mat == mat).unwrap();
    let fitted = ds.load_db_image(i).unwrap().intrinsics;
    let native = NativeDataset::open(&TINY.native).unwrap();
    let stored = native.load_db_image(i).unwrap().intrinsics;
    assert!((fitted.fx - stored.fx).abs() < 1e-3 * stored.fx, "{fitted:?} vs {stored:?}");
    assert!((fitted.cx - stored.cx).abs() < 1e-2 && (fitted.cy - stored.cy).abs() < 1e-2, "{fitted:?}");
}

#[test]
fn default_options_name_queries_by_file() {
    let ds = InlocDataset::open(&TINY.inloc, &InlocOptions::default()).unwrap();
    let q = &ds.queries()[0];
    assert!(q.name.ends_with(".png"), "{}", q.name);
    assert!(q.gt_camera_from_world.is_some());
    assert!(ds.candidates().iter().all(|c| c.query.ends_with(".png")));
}

#[test]
fn scaled_queries_follow_intrinsics() {
    // The export's photos are 8x the working size; the 1/8 shrink gives InLoc's camera:
    // fl = W_full * 28/36 / 8, principal point W/2 (continuous) = (W - 1)/2 (0-based).
    let ds = InlocDataset::open(&TINY.inloc, &opts()).unwrap();
    let q = ds.load_query(0).unwrap();
    let k = q.intrinsics;
    assert_eq!((k.width, k.height), (128, 96));
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (1024.0 * 28.0 / 36.0 / 8.0, 1024.0 * 28.0 / 36.0 / 8.0, 63.5, 47.5));
    assert_eq!(k, rp_core::Intrinsics::iphone7(128, 96));
    assert_eq!((q.rgb.width, q.rgb.height), (q.intrinsics.width, q.intrinsics.height));
    assert_eq!(q.labels.as_ref().map(|l| (l.width, l.height)), Some((q.rgb.width, q.rgb.height)));
    assert_eq!(q.normals.as_ref().map(|l| (l.width, l.height)), Some((q.rgb.width, q.rgb.height)));
}

#[test]
fn reranked_imglist_round_trips() {
    let (_d, root) = scratch();
    let ds = InlocDataset::open(&root, &opts()).unwrap();
    let mut per_query: Vec<rp_inloc::ImgListQuery> = vec![];
    for c in ds.candidates() {
        if per_query.last().is_none_or(|l| l.0 != c.query) {
            per_query.push((c.query.clone(), vec![]));
        }
        per_query.last_mut().unwrap().1.push((c.db_image.clone(), c.score, c.camera_from_world));
    }
    for (_, cands) in &mut per_query {
        cands.reverse(); // a "re-ranking"
    }
    let out = root.join("reranked.mat");
    ds.write_imglist(&out, &per_query).unwrap();
    let again = InlocDataset::open(&root, &InlocOptions { candidates: Some(out), ..opts() }).unwrap();
    let first = &per_query[0];
    let got: Vec<&str> =
        again.candidates().iter().filter(|c| c.query == first.0).map(|c| c.db_image.as_str()).collect();
    let want: Vec<&str> = first.1.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(got, want);
    let e = ds.write_imglist(&root.join("x.mat"), &[("nope".into(), vec![])]).unwrap_err();
    assert!(e.to_string().contains("nope"));
}

// ----- damaged inputs -----

#[test]
fn truncated_scan_is_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/scans"), ".ptx.mat");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = expect_error(&root, p.file_name().unwrap().to_str().unwrap());
    assert!(e.to_string().contains("truncated") || e.to_string().contains("corrupt"), "{e}");
}

#[test]
fn truncated_cutout_mat_is_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/cutouts"), ".jpg.mat");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    expect_error(&root, p.file_name().unwrap().to_str().unwrap());
}

#[test]
fn missing_variable_is_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/cutouts"), ".jpg.mat");
    let rgb = rp_mat::read_variable(&p, "RGBcut").unwrap();
    rp_mat::write_file(&p, &[("RGBcut", &rgb)], &rp_mat::WriteOptions::default()).unwrap();
    let e = expect_error(&root, p.file_name().unwrap().to_str().unwrap());
    assert!(e.to_string().contains("XYZcut"), "{e}");
    // and a scan without `A`
    let (_d2, root2) = scratch();
    let s = first_file(&root2.join("database/scans"), ".ptx.mat");
    rp_mat::write_file(&s, &[("B", &rp_mat::Value::scalar(1.0))], &rp_mat::WriteOptions::default()).unwrap();
    let e = expect_error(&root2, s.file_name().unwrap().to_str().unwrap());
    assert!(e.to_string().contains("`A`"), "{e}");
}

fn rewrite_xyzcut(p: &Path, dims: Vec<usize>) {
    let n: usize = dims.iter().product();
    let xyz = rp_mat::Value::Numeric(rp_mat::NumericArray::new(dims, vec![1.0f64; n]).unwrap());
    rp_mat::write_file(p, &[("XYZcut", &xyz)], &rp_mat::WriteOptions::default()).unwrap();
}

#[test]
fn xyzcut_of_the_wrong_shape_is_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/cutouts"), ".jpg.mat");
    rewrite_xyzcut(&p, vec![48, 64, 2]);
    let e = expect_error(&root, p.file_name().unwrap().to_str().unwrap());
    assert!(e.to_string().contains("XYZcut") && e.to_string().contains("H×W×3"), "{e}");
    // the right shape but not the JPEG's size
    rewrite_xyzcut(&p, vec![47, 64, 3]);
    let e = expect_error(&root, p.file_name().unwrap().to_str().unwrap());
    assert!(matches!(e, InlocError::SizeMismatch { .. }), "{e}");
}

#[test]
fn p_after_that_is_not_rigid_is_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/alignments"), ".txt");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[7] = "1.5 0 0 2".into(); // scaled first row
    std::fs::write(&p, lines.join("\n")).unwrap();
    let e = InlocDataset::open(&root, &opts()).unwrap_err();
    assert!(matches!(e, InlocError::NotRigid { .. }), "{e}");
    assert_names(&e, p.file_name().unwrap().to_str().unwrap());
}

#[test]
fn candidate_of_an_unknown_database_image_is_refused() {
    let (_d, root) = scratch();
    let ds = InlocDataset::open(&root, &opts()).unwrap();
    let q = ds.queries()[0].name.clone();
    // text form
    let txt = root.join("bad.txt");
    std::fs::write(&txt, format!("{q} F9_999_yaw000_pitch+00 1 0 0 0 0 0 0 5\n")).unwrap();
    let e = InlocDataset::open(&root, &InlocOptions { candidates: Some(txt), ..opts() }).unwrap_err();
    assert_names(&e, "bad.txt");
    assert!(e.to_string().contains("F9_999"), "{e}");
    // ImgList form
    let mat = root.join("bad.mat");
    rp_inloc::write_imglist(&mat, &[(q, vec![("F1/000/F_cutout_000_7_0.jpg".into(), 1.0, None)])]).unwrap();
    let e = InlocDataset::open(&root, &InlocOptions { candidates: Some(mat), ..opts() }).unwrap_err();
    assert_names(&e, "bad.mat");
    assert!(matches!(e, InlocError::UnknownName { .. }) && e.to_string().contains("F_cutout_000_7_0"), "{e}");
}

#[test]
fn nan_candidate_pose_is_a_recorded_failure() {
    let (_d, root) = scratch();
    let ds = InlocDataset::open(&root, &opts()).unwrap();
    let q = ds.queries()[0].name.clone();
    let db = ds.cutouts()[0].name.clone();
    let good = ds.candidates()[0].camera_from_world.unwrap();
    let mat = root.join("nan.mat");
    ds.write_imglist(&mat, &[(q.clone(), vec![(db.clone(), 3.0, None), (db.clone(), 2.0, Some(good))])]).unwrap();
    let ds = InlocDataset::open(&root, &InlocOptions { candidates: Some(mat), ..opts() }).unwrap();
    let r = ds.validate_all().unwrap();
    assert_eq!((r.candidates, r.failed_candidates), (2, 1));
    assert_eq!(ds.candidates()[0].camera_from_world, None);
    assert_eq!(ds.candidates()[0].rank, 0);
    assert!(ds.candidates()[1].camera_from_world.is_some());
    // the same in the text form: NaN quaternion and translation
    let txt = root.join("nan.txt");
    std::fs::write(&txt, format!("{q} {db} NaN NaN NaN NaN NaN NaN NaN 4\n")).unwrap();
    let ds = InlocDataset::open(&root, &InlocOptions { candidates: Some(txt), ..opts() }).unwrap();
    assert_eq!(ds.candidates()[0].camera_from_world, None);
}

#[test]
fn unreadable_jpeg_is_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/cutouts"), ".jpg");
    std::fs::write(&p, b"\xff\xd8\xff\xe0 not really a jpeg").unwrap();
    expect_error(&root, p.file_name().unwrap().to_str().unwrap());
    let (_d2, root2) = scratch();
    let q = root2.join("query/iphone7/test_0000.png");
    std::fs::write(&q, b"garbage").unwrap();
    expect_error(&root2, q.file_name().unwrap().to_str().unwrap());
}

/// A JPEG with an EXIF APP1 segment holding only `Orientation = orientation`.
fn jpeg_with_orientation(img: &image::RgbImage, orientation: u16) -> Vec<u8> {
    let mut jpg = vec![];
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpg, 95).encode_image(img).unwrap();
    let mut tiff = b"II*\0\x08\0\0\0\x01\0".to_vec(); // little-endian TIFF, IFD at 8, 1 entry
    tiff.extend_from_slice(&[0x12, 0x01, 3, 0, 1, 0, 0, 0]); // tag 0x0112, SHORT, count 1
    tiff.extend_from_slice(&orientation.to_le_bytes());
    tiff.extend_from_slice(&[0, 0, 0, 0, 0, 0]); // value padding, no next IFD
    let mut app1 = b"Exif\0\0".to_vec();
    app1.extend_from_slice(&tiff);
    let len = (app1.len() + 2) as u16;
    let mut out = jpg[..2].to_vec(); // SOI
    out.extend_from_slice(&[0xFF, 0xE1]);
    out.extend_from_slice(&len.to_be_bytes());
    out.extend_from_slice(&app1);
    out.extend_from_slice(&jpg[2..]);
    out
}

#[test]
fn query_with_exif_orientation_6_is_turned_upright_and_truncated_jpeg_is_named() {
    let (_d, root) = scratch();
    // Stored 768 x 1024 (portrait) with a white block at the stored top-left; orientation 6
    // (turn 90 degrees clockwise to view) makes it 1024 x 768 with the block at the top-right.
    let stored =
        image::RgbImage::from_fn(
            768,
            1024,
            |x, y| if x < 128 && y < 128 { image::Rgb([255; 3]) } else { image::Rgb([0; 3]) },
        );
    let png = root.join("query/iphone7/test_0000.png");
    std::fs::remove_file(&png).unwrap();
    let jpg = root.join("query/iphone7/test_0000.JPG");
    std::fs::write(&jpg, jpeg_with_orientation(&stored, 6)).unwrap();
    std::fs::remove_file(root.join("candidates.mat")).unwrap(); // they name test_0000.png
    std::fs::remove_dir_all(root.join("outputs")).unwrap();
    let ds = InlocDataset::open(&root, &opts()).unwrap();
    let i = ds.queries().iter().position(|q| q.name == "test_0000").unwrap();
    let q = ds.load_query(i).unwrap();
    assert_eq!((q.rgb.width, q.rgb.height), (128, 96));
    assert_eq!(q.intrinsics, rp_core::Intrinsics::iphone7(128, 96));
    assert!(
        q.rgb.pixel(126, 1)[0] > 200 && q.rgb.pixel(1, 1)[0] < 50,
        "{:?} {:?}",
        q.rgb.pixel(126, 1),
        q.rgb.pixel(1, 1)
    );
    assert!(q.gt_camera_from_world.is_some());
    // Truncated: a one-line error naming the file.
    let bytes = std::fs::read(&jpg).unwrap();
    std::fs::write(&jpg, &bytes[..bytes.len() / 2]).unwrap();
    let e = ds.load_query(i).unwrap_err();
    assert_names(&e, "test_0000.JPG");
    assert!(!e.to_string().contains('\n'), "{e}");
}

#[test]
fn cutout_name_that_does_not_parse_or_angle_out_of_range_is_refused() {
    for (to, why) in [
        ("_x_0.jpg", "is not <scene>_cutout_"),
        ("_400_0.jpg", "theta 400 is outside"),
        ("_0_95.jpg", "phi 95 is outside"),
    ] {
        let (_d, root) = scratch();
        let jpg = first_file(&root.join("database/cutouts"), "_0_0.jpg");
        let name = jpg.file_name().unwrap().to_str().unwrap().to_string();
        let renamed = name.replace("_0_0.jpg", to);
        std::fs::rename(&jpg, jpg.with_file_name(&renamed)).unwrap();
        let e = InlocDataset::open(&root, &opts()).unwrap_err();
        assert_names(&e, &renamed);
        assert!(e.to_string().contains(why) && !e.to_string().contains('\n'), "{e}");
    }
}

#[test]
fn cutout_named_with_the_wrong_angle_fails_the_reprojection_check() {
    let (_d, root) = scratch();
    let jpg = first_file(&root.join("database/cutouts"), "_0_0.jpg");
    let dir = jpg.parent().unwrap();
    let name = jpg.file_name().unwrap().to_str().unwrap().to_string();
    let renamed = name.replace("_0_0.jpg", "_15_0.jpg");
    std::fs::rename(&jpg, dir.join(&renamed)).unwrap();
    std::fs::rename(dir.join(format!("{name}.mat")), dir.join(format!("{renamed}.mat"))).unwrap();
    std::fs::remove_file(root.join("candidates.mat")).unwrap(); // they name the old file
    std::fs::remove_dir_all(root.join("outputs")).unwrap();
    let e = expect_error(&root, &format!("{renamed}.mat"));
    assert!(matches!(e, InlocError::Cutout { .. }) && e.to_string().contains("residual"), "{e}");
}

#[test]
fn missing_alignment_and_mat_are_refused() {
    let (_d, root) = scratch();
    let p = first_file(&root.join("database/alignments"), ".txt");
    std::fs::remove_file(&p).unwrap();
    let e = InlocDataset::open(&root, &opts()).unwrap_err();
    assert_names(&e, p.file_name().unwrap().to_str().unwrap());
    let (_d2, root2) = scratch();
    let m = first_file(&root2.join("database/cutouts"), ".jpg.mat");
    std::fs::remove_file(&m).unwrap();
    let e = InlocDataset::open(&root2, &opts()).unwrap_err();
    assert_names(&e, m.file_name().unwrap().to_str().unwrap());
}

#[test]
fn cutout_convention_and_names_match_the_generator() {
    for (yaw, pitch) in [(0.0, 0.0), (30.0, -30.0), (330.0, 30.0), (120.0, 12.5)] {
        let a = rp_inloc::cutout_camera_from_scan(yaw, pitch);
        let b = rp_synth::capture::cutout_camera_from_scan(f64::to_radians(yaw), f64::to_radians(pitch));
        assert!(a.rotation.angle_to(&b.rotation) < 1e-12 && b.translation.vector.norm() < 1e-12);
        assert_eq!(
            rp_inloc::layout::db_image_name("F1_000", yaw, pitch),
            rp_synth::db_image_name("F1_000", yaw, pitch)
        );
    }
}
