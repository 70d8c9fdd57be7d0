//! The kapture path end to end: RGB-D frames rendered from the `tiny` building (a 40×30 depth
//! sensor and a 56×42 colour sensor with their own focal lengths, 4 cm and 1.5° apart on a rig)
//! written as a kapture dataset, imported and run through every stage, give exactly the scores
//! and the table of the same frames written as a native dataset with perspective scans (whose
//! colours and points this test computes itself). And a damaged kapture dataset imports nothing,
//! with one error line naming the file and line.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rp_core::dataset::{Candidate, DbImage, Query, Scan, ScanProjection, Split};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_kapture::write::{PartWriter, candidate_line};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// Candidates kept per query (the localiser's first ones).
const CANDIDATES: usize = 4;

fn depth_k() -> Intrinsics {
    Intrinsics { width: 40, height: 30, fx: 30.0, fy: 30.5, cx: 19.5, cy: 14.5 }
}
fn colour_k() -> Intrinsics {
    Intrinsics { width: 56, height: 42, fx: 44.0, fy: 44.0, cx: 27.25, cy: 20.5 }
}
fn colour_from_rig() -> Iso3 {
    Iso3::from_parts(
        Translation3::new(-0.04, 0.01, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.5f64.to_radians()),
    )
}

/// A pose as it reads back from text (the quaternion normalised again).
fn reread(p: &Iso3) -> Iso3 {
    let (q, t) = rp_core::pose::qt_from_iso(p);
    rp_core::pose::iso_from_qt(q, t).unwrap()
}

fn run(bin: &str, args: &[&str]) -> String {
    let out = Command::new(bin).args(args).current_dir(ROOT).output().expect("binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{bin} {args:?} failed: {stderr}");
    String::from_utf8_lossy(&out.stdout).to_string() + &stderr
}

/// The shipped config with `format` set and paths made absolute (the copy lives elsewhere).
fn config(dir: &Path, name: &str, format: &str) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(ROOT).join("pipeline.toml")).unwrap();
    let csv = Path::new(ROOT).join("data/ade20k_superclasses.csv");
    let text = text
        .replacen("format = \"native\"", &format!("format = \"{format}\""), 1)
        .replacen(
            "superclass_csv = \"data/ade20k_superclasses.csv\"",
            &format!("superclass_csv = \"{}\"", csv.display()),
            1,
        )
        .replacen("train_queries = \"\"", "train_queries = \"train.txt\"", 1);
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn sql(config: &Path, cache: &Path, q: &str) -> String {
    let c = ["--config", config.to_str().unwrap(), "--cache", cache.to_str().unwrap(), "sql", q];
    run(env!("CARGO_BIN_EXE_rp-inspect"), &c)
}

/// One RGB-D frame rendered from a tiny scan at a database image's pose.
#[derive(Clone)]
struct Frame {
    name: String,
    depth_from_world: Iso3,
    colour_from_world: Iso3,
    depth: Grid<f32>,
    colour: Grid<u8>,
}

/// The tiny building's frames (at the database images of the first candidates of every query),
/// its queries without labels and normals, and those candidates.
fn tiny_frames() -> (Vec<Frame>, Vec<Query>, Vec<Candidate>) {
    let (ds, _) = rp_synth::generate_in_memory(&rp_synth::SynthConfig::preset("tiny").unwrap()).unwrap();
    let cands: Vec<Candidate> = ds.candidates.iter().filter(|c| c.rank < CANDIDATES).cloned().collect();
    let wanted: BTreeSet<&str> = cands.iter().map(|c| c.db_image.as_str()).collect();
    let rcfg = rp_geom::RenderConfig::default();
    let mut frames = Vec::new();
    for d in ds.db_images.iter().filter(|d| wanted.contains(d.name.as_str())) {
        let s = ds.scans.iter().find(|s| s.name == d.scan).unwrap();
        let normals = rp_geom::bake_scan_normals(&s.xyz, &rp_geom::NormalsConfig::default()).unwrap();
        let prep = rp_geom::PreparedScan::new(&s.xyz, &s.rgb, &normals, None, &s.world_from_scan, &rcfg).unwrap();
        let depth_from_world = reread(&d.camera_from_world);
        let colour_from_world = reread(&colour_from_rig()) * depth_from_world;
        let depth = rp_geom::render(&[&prep], &depth_from_world, &depth_k(), &rcfg).unwrap().depth;
        let colour = rp_geom::render(&[&prep], &colour_from_world, &colour_k(), &rcfg).unwrap().rgb;
        frames.push(Frame { name: d.name.clone(), depth_from_world, colour_from_world, depth, colour });
    }
    let queries = ds.queries.iter().map(|q| Query { labels: None, normals: None, ..q.clone() }).collect();
    (frames, queries, cands)
}

/// Writes the frames, queries and candidates as a kapture dataset.
fn write_kapture(root: &Path, frames: &[Frame], queries: &[Query], cands: &[Candidate]) {
    let mut m = PartWriter::create(&root.join("mapping")).unwrap();
    m.sensor("kinect_depth", "depth", &depth_k());
    m.sensor("kinect_rgb", "camera", &colour_k());
    m.rig("kinect", "kinect_depth", &Iso3::identity());
    m.rig("kinect", "kinect_rgb", &colour_from_rig());
    for (t, f) in frames.iter().enumerate() {
        m.pose(t as u64, "kinect", &f.depth_from_world);
        m.depth(t as u64, "kinect_depth", &format!("depth/{}.depth", f.name), &f.depth).unwrap();
        m.image(t as u64, "kinect_rgb", &format!("rgb/{}.png", f.name), &f.colour).unwrap();
    }
    m.finish().unwrap();
    let mut q = PartWriter::create(&root.join("query")).unwrap();
    for (t, x) in queries.iter().enumerate() {
        let sensor = format!("phone_{}", x.name);
        q.sensor(&sensor, "camera", &x.intrinsics);
        q.image(t as u64, &sensor, &format!("query/{}.png", x.name), &x.rgb).unwrap();
        if let Some(gt) = &x.gt_camera_from_world {
            q.pose(t as u64, &sensor, gt);
        }
    }
    q.finish().unwrap();
    let text: String =
        cands.iter().map(|c| candidate_line(&format!("{}.png", c.query), c.camera_from_world.as_ref())).collect();
    std::fs::write(root.join("candidates.txt"), text).unwrap();
    let train: String = queries.iter().filter(|q| q.split == Split::Train).map(|q| format!("{}\n", q.name)).collect();
    std::fs::write(root.join("train.txt"), train).unwrap();
}

/// The same frames as native records, computed here: the depth grid back-projected, each point
/// coloured by the colour pixel whose centre is nearest its projection (dropped if the colour
/// camera does not see it); database image points by the nearest point per colour pixel.
fn native_records(frames: &[Frame]) -> (Vec<Scan>, Vec<DbImage>) {
    let (kd, kc) = (depth_k(), colour_k());
    let mut scans = Vec::new();
    let mut dbs = Vec::new();
    for f in frames {
        let colour_from_depth = f.colour_from_world * f.depth_from_world.inverse();
        let mut xyz = Grid::filled(kd.width, kd.height, 3, f32::NAN);
        let mut rgb = Grid::filled(kd.width, kd.height, 3, 0u8);
        let mut db_xyz = Grid::filled(kc.width, kc.height, 3, f32::NAN);
        let mut nearest = vec![f64::INFINITY; kc.width * kc.height];
        for v in 0..kd.height {
            for u in 0..kd.width {
                let d = f.depth.data[v * kd.width + u];
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let p = kd.ray(u as f64, v as f64) * d as f64;
                let q = colour_from_depth * Point3::from(p);
                let Some(uv) = kc.project(&q) else { continue };
                let (cu, cv) = ((uv.x + 0.5).floor(), (uv.y + 0.5).floor());
                if cu < 0.0 || cv < 0.0 || cu >= kc.width as f64 || cv >= kc.height as f64 {
                    continue;
                }
                let (i, j) = (v * kd.width + u, cv as usize * kc.width + cu as usize);
                let pf = [p.x as f32, p.y as f32, p.z as f32];
                xyz.data[i * 3..i * 3 + 3].copy_from_slice(&pf);
                rgb.data[i * 3..i * 3 + 3].copy_from_slice(&f.colour.data[j * 3..j * 3 + 3]);
                if q.z < nearest[j] {
                    nearest[j] = q.z;
                    db_xyz.data[j * 3..j * 3 + 3].copy_from_slice(&pf);
                }
            }
        }
        scans.push(Scan {
            name: f.name.clone(),
            floor: "kapture".into(),
            world_from_scan: f.depth_from_world.inverse(),
            xyz,
            rgb,
            projection: ScanProjection::Perspective { intrinsics: kd },
        });
        dbs.push(DbImage {
            name: f.name.clone(),
            scan: f.name.clone(),
            intrinsics: kc,
            camera_from_world: f.colour_from_world,
            rgb: f.colour.clone(),
            xyz: db_xyz,
            labels: None,
        });
    }
    (scans, dbs)
}

/// The candidates as the kapture reader associates them: the database image whose camera centre
/// is nearest the candidate's, score n − rank.
fn native_candidates(cands: &[Candidate], dbs: &[DbImage]) -> Vec<Candidate> {
    let centre = |p: &Iso3| p.inverse().translation.vector;
    let mut out = Vec::new();
    for c in cands {
        let n = cands.iter().filter(|x| x.query == c.query).count();
        let pose = c.camera_from_world.as_ref().map(reread);
        let db = match &pose {
            Some(p) => {
                let mut best = (f64::INFINITY, 0);
                for (i, d) in dbs.iter().enumerate() {
                    let e = (centre(&reread(&d.camera_from_world)) - centre(p)).norm_squared();
                    if e < best.0 {
                        best = (e, i);
                    }
                }
                best.1
            }
            None => 0,
        };
        out.push(Candidate {
            query: c.query.clone(),
            rank: c.rank,
            db_image: dbs[db].name.clone(),
            camera_from_world: pose,
            score: (n - c.rank) as f64,
        });
    }
    out
}

fn write_native(root: &Path, frames: &[Frame], queries: &[Query], cands: &[Candidate]) {
    let (scans, mut dbs) = native_records(frames);
    dbs.sort_by(|a, b| a.name.cmp(&b.name));
    let candidates = native_candidates(cands, &dbs);
    let ds = rp_synth::Dataset {
        floors: vec!["kapture".into()],
        scans,
        db_images: dbs,
        queries: queries.to_vec(),
        candidates,
        query_photos: vec![],
    };
    rp_dataset::write_dataset(&ds, root).unwrap();
}

#[test]
fn kapture_rgbd_frames_score_as_the_same_frames_in_the_native_format() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let (frames, queries, cands) = tiny_frames();
    assert!(frames.len() >= 10, "{} frames", frames.len());
    write_kapture(&t.join("kapture"), &frames, &queries, &cands);
    write_native(&t.join("native"), &frames, &queries, &cands);
    let kc = config(t, "kapture.toml", "kapture");
    let nc = config(t, "native.toml", "native");
    let a = common::pipeline_scores(&nc, &t.join("cache-native"), &t.join("native"), &t.join("out-native"));
    let b = common::pipeline_scores(&kc, &t.join("cache-kapture"), &t.join("kapture"), &t.join("out-kapture"));
    let rows = a.lines().filter(|l| l.contains("DensePV")).count();
    assert!(rows >= 2 * queries.len(), "DensePV rows listed: {a}");
    assert_eq!(a, b, "scores differ between the native and the kapture import");
    let ta = std::fs::read_to_string(t.join("out-native/table.txt")).unwrap();
    let tb = std::fs::read_to_string(t.join("out-kapture/table.txt")).unwrap();
    assert!(ta.contains("DensePV"));
    assert_eq!(ta, tb);
    // The scans are perspective depth frames with the depth camera; DensePV has scores.
    let s =
        sql(&kc, &t.join("cache-kapture"), "SELECT DISTINCT projection, rows, cols, fx, fy, cx, cy FROM current_scans");
    assert!(s.contains("perspective") && s.contains("30") && s.contains("40") && s.contains("30.5"), "{s}");
    assert!(!s.contains("panoramic"), "{s}");
    let scored = sql(
        &kc,
        &t.join("cache-kapture"),
        "SELECT COUNT(*) FROM current_scores WHERE method = 'DensePV' AND value IS NOT NULL",
    );
    let n: usize = scored.lines().filter_map(|l| l.trim().parse().ok()).next().unwrap_or(0);
    assert!(n >= queries.len(), "DensePV scores: {scored}");
    // One copy (issue 22): the import holds references, not the frames' points and colours,
    // and a frame changed after the import is refused by the next stage to read it.
    let kept = sql(
        &kc,
        &t.join("cache-kapture"),
        "SELECT a.name, COUNT(*) FROM heads h JOIN artifacts a USING(fingerprint) WHERE h.stage = 'import' \
         AND (h.item LIKE 'scan/%' OR h.item LIKE 'db/%') GROUP BY 1 ORDER BY 1",
    );
    assert!(kept.contains("source") && !kept.contains("xyz") && !kept.contains("rgb"), "{kept}");
    let png = t.join("kapture/mapping/sensors/records_data/rgb").join(format!("{}.png", frames[0].name));
    let mut img = image::open(&png).unwrap().to_rgb8();
    img.get_pixel_mut(0, 0).0[0] ^= 0xff;
    img.save(&png).unwrap();
    let edited = std::fs::read_to_string(&kc).unwrap().replace("min_neighbors = 6", "min_neighbors = 7");
    std::fs::write(t.join("edited.toml"), edited).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rp-normals"))
        .args([
            "--config",
            t.join("edited.toml").to_str().unwrap(),
            "--cache",
            t.join("cache-kapture").to_str().unwrap(),
        ])
        .current_dir(ROOT)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("the files of scan {} in ", frames[0].name))
            && stderr.contains("changed since it was imported; rerun rp-import"),
        "{stderr}"
    );
    eprintln!(
        "kapture: {} frames, {} queries, {} candidates, {n} DensePV scores; same as native",
        frames.len(),
        queries.len(),
        cands.len()
    );
}

/// A kapture dataset to damage: three frames, two queries.
fn small_kapture(root: &Path) {
    let (frames, queries, cands) = SMALL.get_or_init(tiny_frames_small).clone();
    write_kapture(root, &frames, &queries, &cands);
}

type Small = (Vec<Frame>, Vec<Query>, Vec<Candidate>);
static SMALL: std::sync::OnceLock<Small> = std::sync::OnceLock::new();

fn tiny_frames_small() -> Small {
    let (frames, queries, cands) = tiny_frames();
    let queries: Vec<Query> = queries.into_iter().take(2).collect();
    let names: BTreeSet<String> = queries.iter().map(|q| q.name.clone()).collect();
    let cands: Vec<Candidate> = cands.into_iter().filter(|c| names.contains(&c.query)).collect();
    (frames.into_iter().take(3).collect(), queries, cands)
}

fn edit_line(path: &Path, line: usize, f: impl FnOnce(&str) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[line - 1] = f(&lines[line - 1]);
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

/// rp-import on a damaged copy: exit non-zero, one line `rp-import: error: …` naming the file
/// and line, no cache folder.
fn refused(name: &str, damage: impl FnOnce(&Path), needles: &[&str]) {
    refused_with(name, &[], damage, needles)
}

/// [`refused`] with `[dataset.kapture]` lines replaced (`(from, to)`).
fn refused_with(name: &str, options: &[(&str, &str)], damage: impl FnOnce(&Path), needles: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("k");
    small_kapture(&root);
    damage(&root.join("mapping/sensors"));
    let config = config(tmp.path(), "k.toml", "kapture");
    let mut text = std::fs::read_to_string(&config).unwrap();
    for (from, to) in options {
        assert!(text.contains(from), "{from}");
        text = text.replacen(from, to, 1);
    }
    std::fs::write(&config, text).unwrap();
    let cache = tmp.path().join("cache");
    let out = Command::new(env!("CARGO_BIN_EXE_rp-import"))
        .args([
            "--config",
            config.to_str().unwrap(),
            "--cache",
            cache.to_str().unwrap(),
            "--dataset",
            root.to_str().unwrap(),
        ])
        .current_dir(ROOT)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{name}: imported: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{name}: one line: {stderr}");
    assert!(lines[0].starts_with("rp-import: error: "), "{name}: {}", lines[0]);
    for n in needles {
        assert!(lines[0].contains(n), "{name}: error does not name {n:?}: {}", lines[0]);
    }
    assert!(!cache.exists(), "{name}: a cache folder was created");
}

#[test]
fn damaged_kapture_datasets_import_nothing() {
    // sensors.txt: 1 version, 2 header, 3 kinect_depth, 4 kinect_rgb.
    refused(
        "missing sensor",
        |s| edit_line(&s.join("sensors.txt"), 4, |_| String::new()),
        &["mapping/sensors/rigs.txt:4:", "sensor \"kinect_rgb\" is not in sensors.txt"],
    );
    refused(
        "depth map of the wrong size",
        |s| {
            let f = s.join("records_data/depth");
            let first = std::fs::read_dir(&f).unwrap().map(|e| e.unwrap().path()).min().unwrap();
            std::fs::write(first, vec![0u8; 40 * 29 * 4]).unwrap();
        },
        &["mapping/sensors/records_depth.txt:3:", "has 4640 bytes, expected 40 x 30 x 4 = 4800"],
    );
    refused(
        "unknown sensor type",
        |s| edit_line(&s.join("sensors.txt"), 3, |l| l.replace(", depth, ", ", sonar, ")),
        &["mapping/sensors/sensors.txt:3:", "unknown sensor type \"sonar\""],
    );
    refused(
        "record without a pose",
        |s| edit_line(&s.join("trajectories.txt"), 4, |l| l.replacen("1, kinect", "99, kinect", 1)),
        &["mapping/sensors/records_depth.txt:4:", "record without a pose", "timestamp 1"],
    );
    refused(
        "malformed line",
        |s| edit_line(&s.join("records_camera.txt"), 5, |l| l.replace(", kinect_rgb,", " kinect_rgb,")),
        &["mapping/sensors/records_camera.txt:5:", "expected 3 fields"],
    );
}

/// The `i`-th (0-based) comma-separated field of a line set to `value`.
fn set_field(path: &Path, line: usize, i: usize, value: &str) {
    edit_line(path, line, |l| {
        let mut f: Vec<String> = l.split(',').map(|x| x.trim().to_string()).collect();
        f[i] = value.to_string();
        f.join(", ")
    });
}

fn first_depth_map(sensors: &Path) -> PathBuf {
    let dir = sensors.join("records_data/depth");
    std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).min().unwrap()
}

fn zero_device_instead_of(file: &Path) {
    std::fs::remove_file(file).unwrap();
    std::os::unix::fs::symlink("/dev/zero", file).unwrap();
}

/// Issue 22's fault trials: files far larger than they can be, endless text files, implausible
/// values and missing files are refused at import with the file (and line), reading nothing
/// whole.
#[test]
fn oversized_endless_and_implausible_kapture_inputs_import_nothing() {
    refused(
        "depth map that is /dev/zero",
        |s| zero_device_instead_of(&first_depth_map(s)),
        &[
            "mapping/sensors/records_depth.txt:3:",
            "more than the 4800 bytes a 40 x 30 float32 depth map (sensor \"kinect_depth\") has (not a regular file)",
        ],
    );
    refused(
        "depth map three times too large",
        |s| std::fs::write(first_depth_map(s), vec![0u8; 40 * 30 * 4 * 3]).unwrap(),
        &["mapping/sensors/records_depth.txt:3:", "14400 bytes, more than the 4800 bytes a 40 x 30 float32 depth map"],
    );
    for file in ["records_depth.txt", "trajectories.txt", "sensors.txt", "rigs.txt", "records_camera.txt"] {
        refused(
            &format!("{file} that is /dev/zero"),
            |s| zero_device_instead_of(&s.join(file)),
            &[&format!("mapping/sensors/{file}: line 1 is longer than 65536 bytes")],
        );
    }
    refused(
        "candidates.txt that is /dev/zero",
        |s| zero_device_instead_of(&s.join("../../candidates.txt")),
        &["candidates.txt: line 1 is longer than 65536 bytes"],
    );
    // Translations beyond 100 km (trajectories: timestamp, device, qw, qx, qy, qz, tx, ty, tz).
    refused(
        "trajectory translation of 1e20 m",
        |s| set_field(&s.join("trajectories.txt"), 4, 6, "1e20"),
        &["mapping/sensors/trajectories.txt:4:", "translation (1e20, ", "beyond the 1e5 m"],
    );
    refused(
        "rig translation of 1e308 m",
        |s| set_field(&s.join("rigs.txt"), 4, 8, "1e308"),
        &["mapping/sensors/rigs.txt:4:", "is 1e308 m long, beyond the 1e5 m"],
    );
    refused(
        "candidate translation of 1e20 m",
        |s| {
            let c = s.join("../../candidates.txt");
            let text = std::fs::read_to_string(&c).unwrap();
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            let mut f: Vec<String> = lines[1].split_whitespace().map(String::from).collect();
            f[5] = "-1e20".into();
            lines[1] = f.join(" ");
            std::fs::write(&c, lines.join("\n") + "\n").unwrap();
        },
        &["candidates.txt:2:", "translation (-1e20, ", "beyond the 1e5 m"],
    );
    // Principal points far outside the image (sensors.txt line 3: kinect_depth, PINHOLE w h fx fy cx cy).
    refused(
        "principal point at -1e9",
        |s| set_field(&s.join("sensors.txt"), 3, 8, "-1e9"),
        &[
            "mapping/sensors/sensors.txt:3:",
            "principal point cx = -1000000000 of sensor \"kinect_depth\"",
            "10 image sizes",
        ],
    );
    refused(
        "principal point at 1e12",
        |s| set_field(&s.join("sensors.txt"), 4, 9, "1e12"),
        &["mapping/sensors/sensors.txt:4:", "principal point cy = 1000000000000 of sensor \"kinect_rgb\""],
    );
    // Missing files: how many, the first ones by line, in one error.
    refused(
        "three missing files",
        |s| {
            let rgb: Vec<PathBuf> = {
                let mut v: Vec<PathBuf> =
                    std::fs::read_dir(s.join("records_data/rgb")).unwrap().map(|e| e.unwrap().path()).collect();
                v.sort();
                v
            };
            std::fs::remove_file(&rgb[0]).unwrap();
            std::fs::remove_file(&rgb[2]).unwrap();
            std::fs::remove_file(first_depth_map(s)).unwrap();
        },
        &[
            "mapping/sensors/records_camera.txt:3: 3 records point to missing files: ",
            "mapping/sensors/records_camera.txt:3 mapping/sensors/records_data/rgb/",
            "mapping/sensors/records_camera.txt:5 mapping/sensors/records_data/rgb/",
            "mapping/sensors/records_depth.txt:3 mapping/sensors/records_data/depth/",
        ],
    );
}

/// A depth frame without a single valid depth point imports (an empty scan) with one counted
/// warning naming the records file and line.
#[test]
fn a_depth_frame_without_a_valid_point_is_one_counted_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("k");
    small_kapture(&root);
    std::fs::write(first_depth_map(&root.join("mapping/sensors")), vec![0u8; 40 * 30 * 4]).unwrap();
    let config = config(tmp.path(), "k.toml", "kapture");
    let cache = tmp.path().join("cache");
    let args = ["--config", config.to_str().unwrap(), "--cache", cache.to_str().unwrap()];
    let out = run(env!("CARGO_BIN_EXE_rp-import"), &[&args[..], &["--dataset", root.to_str().unwrap()]].concat());
    let warnings: Vec<&str> = out.lines().filter(|l| l.contains("warning")).collect();
    assert_eq!(warnings.len(), 1, "{out}");
    assert!(
        warnings[0].starts_with("rp-import: warning: ")
            && warnings[0].contains("mapping/sensors/records_depth.txt: 1 of 3 depth frames have no valid depth point")
            && warnings[0].ends_with("lines 3"),
        "{out}"
    );
}

/// A second depth sensor registered to the colour camera (kinect_rgb's intrinsics, on the rig at
/// its pose), with a depth map per frame, as 7-Scenes in kapture has (`kinect_depth_reg`).
fn add_registered_depth(sensors: &Path) {
    let text = std::fs::read_to_string(sensors.join("sensors.txt")).unwrap();
    let rgb = text.lines().find(|l| l.starts_with("kinect_rgb,")).unwrap();
    let reg = rgb.replacen("kinect_rgb", "kinect_depth_reg", 1).replacen(", camera,", ", depth,", 1);
    std::fs::write(sensors.join("sensors.txt"), format!("{text}{reg}\n")).unwrap();
    let rigs = std::fs::read_to_string(sensors.join("rigs.txt")).unwrap();
    let rgb = rigs.lines().find(|l| l.starts_with("kinect, kinect_rgb,")).unwrap();
    let reg = rgb.replacen("kinect_rgb", "kinect_depth_reg", 1);
    std::fs::write(sensors.join("rigs.txt"), format!("{rigs}{reg}\n")).unwrap();
    let records = std::fs::read_to_string(sensors.join("records_depth.txt")).unwrap();
    let mut extra = String::new();
    for l in records.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = l.split(", ").collect();
        let path = format!("{}.reg", f[2]);
        let k = colour_k();
        std::fs::write(sensors.join("records_data").join(&path), vec![0u8; k.width * k.height * 4]).unwrap();
        extra.push_str(&format!("{}, kinect_depth_reg, {path}\n", f[0]));
    }
    std::fs::write(sensors.join("records_depth.txt"), records + &extra).unwrap();
}

/// Issue 22: which depth sensor (and colour camera) to pair when a kapture dataset has several.
#[test]
fn several_depth_sensors_need_a_choice_that_exists() {
    refused(
        "two depth sensors, none chosen",
        add_registered_depth,
        &[
            "mapping/sensors/records_depth.txt: records of 2 depth sensors: kinect_depth (3 records), kinect_depth_reg (3 records); set [dataset.kapture] depth_sensor to the one to pair (or a list in order of preference)",
        ],
    );
    refused_with(
        "a chosen sensor that does not exist",
        &[("depth_sensor = []", "depth_sensor = \"kinect_dpeth\"")],
        add_registered_depth,
        &[
            "mapping/sensors/sensors.txt: [dataset.kapture] depth_sensor names \"kinect_dpeth\", which is not a depth sensor here (depth sensors: kinect_depth, kinect_depth_reg)",
        ],
    );
    refused_with(
        "a camera that is a depth sensor",
        &[("camera = []", "camera = [\"kinect_depth\"]")],
        |_| {},
        &[
            "[dataset.kapture] camera names \"kinect_depth\", which is not a camera sensor here (camera sensors: kinect_rgb)",
        ],
    );
    // Chosen (a list in order of preference, the first with records wins): the registered
    // depth maps are read with their own sensor (colour intrinsics, colour pose) like any other.
    for (choice, cols) in
        [("[\"kinect_depth_reg\", \"kinect_depth\"]", colour_k().width), ("\"kinect_depth\"", depth_k().width)]
    {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("k");
        small_kapture(&root);
        add_registered_depth(&root.join("mapping/sensors"));
        let cfg = config(tmp.path(), "k.toml", "kapture");
        let text = std::fs::read_to_string(&cfg).unwrap().replacen(
            "depth_sensor = []",
            &format!("depth_sensor = {choice}"),
            1,
        );
        std::fs::write(&cfg, text).unwrap();
        let cache = tmp.path().join("cache");
        let args = ["--config", cfg.to_str().unwrap(), "--cache", cache.to_str().unwrap()];
        run(env!("CARGO_BIN_EXE_rp-import"), &[&args[..], &["--dataset", root.to_str().unwrap()]].concat());
        let rows = sql(&cfg, &cache, "SELECT DISTINCT cols FROM current_scans");
        assert!(rows.lines().any(|l| l.trim() == cols.to_string()), "{choice}: {rows}");
        if cols == colour_k().width {
            // the registered maps are all zero here: every scan is empty
            let n = sql(&cfg, &cache, "SELECT SUM(valid_points) FROM current_scans");
            assert!(n.lines().any(|l| l.trim() == "0"), "{n}");
        }
    }
}
