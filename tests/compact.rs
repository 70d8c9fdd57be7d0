//! The compact storage forms at the size of the older `inloc` preset: a few scans of 2048 × 4096
//! and cut-outs of 1024 × 768, written once with full `xyz` files and once in the compact forms
//! (millimetre range images, cut-out points resampled from their scans). The cut-out form is
//! lossless; the range form moves points by at most half a millimetre; the points read back from
//! a range image are prepared as ranges and render exactly as when kept as `f32`; the whole
//! pipeline on both, with the cache keeping one copy, gives the same Table 1. The one-copy import gives exactly the scores
//! of an import that copies the bulk into the cache, and a dataset file changed after the
//! import is refused with its name.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use rp_synth::config::{CutoutXyzStorage, ScanStorage};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn run(bin: &str, args: &[&str]) -> (bool, String) {
    let out = Command::new(bin).args(args).current_dir(ROOT).output().expect("binary runs");
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

fn ok(bin: &str, args: &[&str]) -> String {
    let (success, text) = run(bin, args);
    assert!(success, "{bin} {args:?} failed: {text}");
    text
}

/// The `inloc` preset cut down to a handful of its scans and queries, at the older preset's scan
/// and cut-out sizes (a quarter of InLoc's points: the suite's time), with the given storage.
fn few_inloc_scans(scans: ScanStorage, cutouts: CutoutXyzStorage) -> rp_synth::SynthConfig {
    let mut c = rp_synth::SynthConfig::preset("inloc").expect("the inloc preset");
    (c.scans.rows, c.scans.cols) = (2048, 4096);
    (c.cutouts.width, c.cutouts.height) = (1024, 768);
    c.building.rooms_per_floor = 1;
    c.scans.per_room = 1;
    c.scans.corridor_spacing_m = 50.0;
    c.scans.storage = scans;
    c.cutouts.xyz_storage = cutouts;
    c.queries.test = 3;
    c.queries.train = 2;
    c.queries.full_resolution_factor = 1;
    c.candidates.per_query = 3;
    c
}

fn generate(cfg: &rp_synth::SynthConfig, dir: &Path) -> rp_dataset::NativeDataset {
    rp_dataset::generate_to_dir(cfg, dir).expect("generates");
    rp_dataset::NativeDataset::open(dir).expect("opens")
}

/// Every stage on `dataset`; the score rows and Table 1.
fn pipeline(config: &Path, cache: &Path, dataset: &Path, out: &Path) -> (String, String) {
    let scores = common::pipeline_scores(config, cache, dataset, out);
    (scores, std::fs::read_to_string(out.join("table.csv")).expect("table.csv"))
}

fn config_with(dir: &Path, copy_into_cache: bool) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(ROOT).join("pipeline.toml")).unwrap();
    let text = text.replace("copy_into_cache = false", &format!("copy_into_cache = {copy_into_cache}"));
    let text = text.replace("superclass_csv = \"data/", &format!("superclass_csv = \"{ROOT}/data/"));
    common::write_config(dir, if copy_into_cache { "copy.toml" } else { "refer.toml" }, &text)
}

#[test]
fn compact_forms_at_inloc_size_round_trip_and_keep_the_table() {
    let t = tempfile::tempdir().unwrap();
    let full = generate(&few_inloc_scans(ScanStorage::Xyz, CutoutXyzStorage::Stored), &t.path().join("full"));
    let derived = generate(&few_inloc_scans(ScanStorage::Xyz, CutoutXyzStorage::FromScan), &t.path().join("derived"));
    let compact =
        generate(&few_inloc_scans(ScanStorage::RangeMm, CutoutXyzStorage::FromScan), &t.path().join("compact"));
    assert!(full.num_scans() >= 2, "{} scans", full.num_scans());
    assert_eq!(full.manifest().scans[0].rows, 2048);
    assert_eq!(full.manifest().db_images[0].intrinsics.width, 1024);
    assert_eq!(full.manifest().version, 2);
    assert_eq!(compact.manifest().version, 3);

    // cut-out points resampled from the scan: exactly the stored ones
    for i in 0..full.num_db_images() {
        let (a, b) = (full.load_db_image(i).unwrap(), derived.load_db_image(i).unwrap());
        assert!(a.xyz.data.iter().zip(&b.xyz.data).all(|(x, y)| x.to_bits() == y.to_bits()), "{}", a.name);
    }
    // range images: every point within half a millimetre, the same cells valid
    let mut worst = 0.0f32;
    for i in 0..full.num_scans() {
        let (a, b) = (full.load_scan(i).unwrap(), compact.load_scan(i).unwrap());
        assert_eq!(a.rgb, b.rgb);
        for (p, q) in a.xyz.data.chunks_exact(3).zip(b.xyz.data.chunks_exact(3)) {
            assert_eq!(p[0].is_nan(), q[0].is_nan());
            if !p[0].is_nan() {
                worst = worst.max((0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>().sqrt());
            }
        }
    }
    assert!(worst <= 0.000_501, "a point moved by {worst} m");
    // The points the reader decodes from a range image are prepared as ranges (18 bytes a point),
    // those of an xyz file are not, and the two forms of the same points render the same bits.
    let scan = compact.load_scan(0).unwrap();
    let normals = rp_core::Grid::filled(scan.xyz.width, scan.xyz.height, 3, f32::NAN);
    let cfg = rp_geom::RenderConfig::default();
    let prepare = |s: &rp_core::dataset::Scan, storage| {
        rp_geom::PreparedScan::with_storage(&s.xyz, &s.rgb, &normals, None, &s.world_from_scan, &cfg, storage).unwrap()
    };
    let ranges = prepare(&scan, rp_geom::PointStorage::Auto);
    let plain = prepare(&scan, rp_geom::PointStorage::Xyz);
    assert!(ranges.holds_ranges() && !plain.holds_ranges());
    assert!(!prepare(&full.load_scan(0).unwrap(), rp_geom::PointStorage::Auto).holds_ranges());
    assert!(ranges.heap_bytes() * 100 < plain.heap_bytes() * 70, "{} vs {}", ranges.heap_bytes(), plain.heap_bytes());
    let db = (0..compact.num_db_images())
        .map(|i| compact.load_db_image(i).unwrap())
        .find(|d| d.scan == scan.name)
        .expect("a cut-out of the scan");
    let k = rp_core::Intrinsics::iphone7(504, 378);
    let (a, b) = (
        rp_geom::render(&[&ranges], &db.camera_from_world, &k, &cfg).unwrap(),
        rp_geom::render(&[&plain], &db.camera_from_world, &k, &cfg).unwrap(),
    );
    assert!(a.valid_pixels() > k.width * k.height / 2, "{} pixels", a.valid_pixels());
    let bits = |r: &rp_geom::Render| r.depth.data.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!((&a.rgb, &a.valid, &a.source_scan), (&b.rgb, &b.valid, &b.source_scan));
    // bytes on disk: the compact dataset is a fraction of the full one
    let size = |d: &str| common::list_files(&t.path().join(d)).iter().map(|(_, n)| n).sum::<u64>();
    let (full_bytes, compact_bytes) = (size("full"), size("compact"));
    assert!(compact_bytes * 4 < full_bytes, "compact {compact_bytes} vs full {full_bytes} bytes");

    let refer = config_with(t.path(), false);
    let (s_full, table_full) = pipeline(&refer, &t.path().join("c-full"), &t.path().join("full"), &t.path().join("o1"));
    let (s_compact, table_compact) =
        pipeline(&refer, &t.path().join("c-compact"), &t.path().join("compact"), &t.path().join("o2"));
    assert!(s_full.lines().count() > 10, "{s_full}");
    // Half a millimetre moves the scores a little (DensePV up to about 1e-2, DenseNV 3e-3): every
    // method picks the same candidate for every query, except where its two best candidates are
    // within 1e-4 of each other in both stores (DenseNV with 9 x 9-cell normal windows has a pair
    // 1e-5 apart); with no such flip, Table 1 is the same.
    let (picks_full, picks_compact) = (top_picks(&s_full), top_picks(&s_compact));
    assert_eq!(picks_full.len(), picks_compact.len());
    let mut near_ties = Vec::new();
    for (key, (rank_f, scores_f)) in &picks_full {
        let (rank_c, scores_c) = &picks_compact[key];
        if rank_f != rank_c {
            let gap = |s: &std::collections::BTreeMap<i64, f64>| (s[rank_f] - s[rank_c]).abs();
            assert!(
                gap(scores_f) < 1e-4 && gap(scores_c) < 1e-4,
                "{key:?}: rank {rank_f} with the full files, {rank_c} with the compact ones ({scores_f:?} vs {scores_c:?})"
            );
            near_ties.push(key.clone());
        }
    }
    assert!(near_ties.len() <= 2, "{near_ties:?}");
    if near_ties.is_empty() {
        assert_eq!(table_full, table_compact, "Table 1 moved with the compact forms");
    }
}

/// Per (query, method, mode): the top-1 rank (highest score, the lower rank on a tie) and every
/// rank's score, from `query rank method mode value …` rows.
#[allow(clippy::type_complexity)]
fn top_picks(
    scores: &str,
) -> std::collections::BTreeMap<(String, String, String), (i64, std::collections::BTreeMap<i64, f64>)> {
    let mut by: std::collections::BTreeMap<(String, String, String), std::collections::BTreeMap<i64, f64>> =
        Default::default();
    for line in scores.lines().skip(1) {
        let f: Vec<&str> = line.split('\t').collect();
        let Ok(v) = f[4].parse::<f64>() else { continue };
        by.entry((f[0].to_string(), f[2].to_string(), f[3].to_string())).or_default().insert(f[1].parse().unwrap(), v);
    }
    by.into_iter()
        .map(|(k, s)| {
            let best = s.iter().fold(None, |b: Option<(i64, f64)>, (&r, &v)| match b {
                Some((_, bv)) if bv >= v => b,
                _ => Some((r, v)),
            });
            (k, (best.unwrap().0, s))
        })
        .collect()
}

#[test]
fn one_copy_import_scores_as_a_copying_import_and_refuses_changed_files() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("tiny");
    common::copy_dir(common::tiny_dataset(), &data);
    let (refer, copy) = (config_with(t.path(), false), config_with(t.path(), true));
    let (s_refer, table_refer) = pipeline(&refer, &t.path().join("c-refer"), &data, &t.path().join("o1"));
    let (s_copy, table_copy) = pipeline(&copy, &t.path().join("c-copy"), &data, &t.path().join("o2"));
    assert_eq!(s_refer, s_copy);
    assert_eq!(table_refer, table_copy);
    let cache_bytes = |c: &str| common::list_files(&t.path().join(c)).iter().map(|(_, n)| n).sum::<u64>();
    assert!(cache_bytes("c-refer") * 3 / 2 < cache_bytes("c-copy"), "the one-copy cache is not smaller");

    // a scan file changed after the import: the next stage to read it names it and fails
    let ds = rp_dataset::NativeDataset::open(&data).unwrap();
    let victim = ds.manifest().scans[0].rgb.clone();
    let name = ds.manifest().scans[0].name.clone();
    let img = image::open(data.join(&victim)).unwrap().to_rgb8();
    let mut img = img;
    img.get_pixel_mut(0, 0).0[0] ^= 0xff;
    img.save(data.join(&victim)).unwrap();
    let c =
        ["--config", refer.to_str().unwrap(), "--cache", t.path().join("c-refer").to_str().unwrap().to_string().leak()];
    // normals are cached; a changed normals config makes the stage read the scans again
    let edited = std::fs::read_to_string(&refer).unwrap().replace("min_neighbors = 6", "min_neighbors = 7");
    let edited = common::write_config(t.path(), "edited.toml", &edited);
    let c2 = ["--config", edited.to_str().unwrap(), c[2], c[3]];
    let (success, text) = run(env!("CARGO_BIN_EXE_rp-normals"), &c2);
    assert!(!success, "{text}");
    assert!(
        text.contains(&name) && text.contains("changed since it was imported") && text.contains("rp-import"),
        "{text}"
    );
    // importing again picks the change up
    ok(env!("CARGO_BIN_EXE_rp-import"), &[&c2[..], &["--dataset", data.to_str().unwrap()]].concat());
    ok(env!("CARGO_BIN_EXE_rp-normals"), &c2);

    // Issue 22. Each case runs rp-semantics with another [semantics] setting, so that it reads
    // the scans and database images again.
    let semantics = |file: &str, from: &str, to: &str| {
        let text = std::fs::read_to_string(&refer).unwrap().replace(from, to);
        let cfg = common::write_config(t.path(), file, &text);
        run(env!("CARGO_BIN_EXE_rp-semantics"), &["--config", cfg.to_str().unwrap(), c[2], c[3]])
    };
    // A scan's points change: blamed on the scan, not on a database image of it (whose content
    // includes its scan's points when they are resampled from it).
    let points = data.join(ds.manifest().scans[0].points_file());
    let mut bytes = std::fs::read(&points).unwrap();
    let last = bytes.len() - 2;
    bytes[last] ^= 0x01;
    std::fs::write(&points, &bytes).unwrap();
    let (success, text) = semantics("sem-b.toml", "mask_variant = \"C\"", "mask_variant = \"B\"");
    assert!(!success, "{text}");
    assert!(
        text.contains(&format!("the files of scan {name} in ")) && text.contains("changed since it was imported"),
        "{text}"
    );
    bytes[last] ^= 0x01;
    std::fs::write(&points, &bytes).unwrap();
    // A database image's file deleted: the same hint as a changed one.
    let db = ds.manifest().db_images.iter().find(|d| d.labels.is_some()).unwrap();
    let labels = data.join(db.labels.as_ref().unwrap());
    let kept = std::fs::read(&labels).unwrap();
    std::fs::remove_file(&labels).unwrap();
    let (success, text) = semantics("sem-a.toml", "mask_variant = \"C\"", "mask_variant = \"A\"");
    assert!(!success, "{text}");
    assert!(
        text.contains(&format!("the files of database image {} in ", db.name))
            && text.contains("changed since it was imported")
            && text.contains("rerun rp-import"),
        "{text}"
    );
    std::fs::write(&labels, kept).unwrap();
    // The dataset folder moved: the same hint.
    std::fs::rename(&data, t.path().join("tiny-moved")).unwrap();
    let (success, text) = semantics("sem-class.toml", "psc_level = \"superclass\"", "psc_level = \"class\"");
    assert!(!success, "{text}");
    assert!(
        text.contains(&format!("the dataset {}", data.display()))
            && text.contains("changed since it was imported (moved or deleted?")
            && text.contains("rerun rp-import"),
        "{text}"
    );
}
