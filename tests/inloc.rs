//! The InLoc path end to end: the tiny built-in dataset exported to the InLoc layout and imported
//! back gives exactly the scores and the table of the native import, and DensePV scores as
//! InLoc's own code scores the export.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn run(bin: &str, args: &[&str]) -> String {
    let out = Command::new(bin).args(args).current_dir(ROOT).output().expect("binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{bin} {args:?} failed: {stderr}");
    String::from_utf8_lossy(&out.stdout).to_string() + &stderr
}

/// Generates the tiny built-in dataset into `t/native` and exports it to `t/inloc`; returns the
/// shipped config's path and both folders.
fn tiny_native_and_inloc(t: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let config: PathBuf = Path::new(ROOT).join("pipeline.toml");
    let native = t.join("native");
    run(
        env!("CARGO_BIN_EXE_rp-synth"),
        &["--config", config.to_str().unwrap(), "--preset", "tiny", "--out", native.to_str().unwrap()],
    );
    let inloc = t.join("inloc");
    run(
        env!("CARGO_BIN_EXE_rp-export"),
        &["layout", "--dataset", native.to_str().unwrap(), "--out", inloc.to_str().unwrap()],
    );
    (config, native, inloc)
}

/// Writes `t/inloc.toml`: `config` reading the InLoc layout (InLoc's query names, their stems).
fn inloc_config(t: &Path, config: &Path) -> PathBuf {
    let text = std::fs::read_to_string(config).unwrap();
    let inloc_text = text.replacen("format = \"native\"", "format = \"inloc\"", 1).replacen(
        "query_naming = \"file-name\"",
        "query_naming = \"stem\"",
        1,
    );
    assert_ne!(inloc_text, text);
    common::write_config(t, "inloc.toml", &inloc_text)
}

#[test]
fn inloc_export_imports_back_to_the_same_scores_and_table() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let (config, native, inloc) = tiny_native_and_inloc(t);
    assert!(inloc.join("database/scans").is_dir() && inloc.join("database/cutouts").is_dir());

    let inloc_config = inloc_config(t, &config);

    let a = common::pipeline_scores(&config, &t.join("cache-native"), &native, &t.join("out-native"));
    let b = common::pipeline_scores(&inloc_config, &t.join("cache-inloc"), &inloc, &t.join("out-inloc"));
    assert!(a.lines().count() > 100, "scores listed: {a}");
    assert_eq!(a, b, "scores differ between the native and the InLoc import");
    densepv_equals_inlocs_own(&t.join("cache-inloc"), INLOC_DENSEPV);
    let ta = std::fs::read_to_string(t.join("out-native/table.txt")).unwrap();
    let tb = std::fs::read_to_string(t.join("out-inloc/table.txt")).unwrap();
    assert!(ta.contains("DensePV"));
    assert_eq!(ta, tb);

    // The re-ranked ImgList for InLoc's MATLAB tools: best DensePV+S (scan graph) score first,
    // InLoc names (cut-out paths) when the dataset is in the InLoc layout.
    let list = t.join("reranked.mat");
    let mut args = vec!["imglist", "--config", inloc_config.to_str().unwrap()];
    let cache = t.join("cache-inloc");
    args.extend(["--cache", cache.to_str().unwrap(), "--method", "DensePV+S@graph", "--out", list.to_str().unwrap()]);
    // rp-export resolves the dataset path from the config; point it at this dataset.
    let cfg_text = std::fs::read_to_string(&inloc_config).unwrap().replacen(
        "path = \"out/demo/dataset\"",
        &format!("path = \"{}\"", inloc.display()),
        1,
    );
    common::write_config(t, "inloc.toml", &cfg_text);
    run(env!("CARGO_BIN_EXE_rp-export"), &args);
    let read = rp_inloc::read_imglist(&list, "ImgList").unwrap();
    assert_eq!(read.len(), 12, "every query with candidates");
    for (q, cands) in &read {
        let scores: Vec<f64> = cands.iter().map(|c| c.1).filter(|v| *v > 0.0).collect();
        assert!(scores.windows(2).all(|w| w[0] >= w[1]), "{q}: not sorted best first: {scores:?}");
        assert!(cands.iter().all(|c| c.0.ends_with(".jpg")), "{q}: InLoc cut-out paths expected: {:?}", cands[0].0);
    }
}

#[test]
fn damaged_inloc_dataset_imports_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let (config, _native, inloc) = tiny_native_and_inloc(t);
    // A P_after that is not a rigid transform.
    let trans =
        walk(&inloc.join("database/alignments")).into_iter().find(|p| p.to_string_lossy().ends_with(".txt")).unwrap();
    let lines: Vec<String> = std::fs::read_to_string(&trans).unwrap().lines().map(str::to_string).collect();
    let mut bad = lines.clone();
    bad[7] = "2 0 0 0".into();
    std::fs::write(&trans, bad.join("\n")).unwrap();
    let cfg = std::fs::read_to_string(&config).unwrap().replacen("format = \"native\"", "format = \"inloc\"", 1);
    common::write_config(t, "inloc.toml", &cfg);
    let cache = t.join("cache");
    let out = Command::new(env!("CARGO_BIN_EXE_rp-import"))
        .args([
            "--config",
            t.join("inloc.toml").to_str().unwrap(),
            "--cache",
            cache.to_str().unwrap(),
            "--dataset",
            inloc.to_str().unwrap(),
        ])
        .current_dir(ROOT)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains(trans.file_name().unwrap().to_str().unwrap()), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    assert!(!cache.exists(), "nothing written");
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        if e.path().is_dir() {
            out.extend(walk(&e.path()));
        } else {
            out.push(e.path());
        }
    }
    out.sort();
    out
}

/// InLoc_demo's DensePV (its `parfor_densePV`, unmodified, under Octave with VLFeat 0.9.21) on
/// the tiny export, as `tools/inloc_reference/run_densepv.sh` wrote it: one row per candidate
/// in ImgList (= rank) order, `status` ok (a score) or where InLoc's code gives none
/// (`no_pose`: a NaN pose, scored 0; `no_point`, `no_frame`: its code stops with an error).
const INLOC_DENSEPV: &str = include_str!("data/inloc_reference/tiny_densepv.csv");
/// Largest tolerated relative difference from InLoc's DensePV score (it computes in single
/// precision; measured here: ~1e-7 wherever the render is the same).
const MAX_DENSEPV_REL_DIFF: f64 = 1e-4;

/// The check below on an export the committed fixture never saw: `RP_REFERENCE_EXPORT` is an
/// InLoc-layout dataset, `RP_REFERENCE_CSV` InLoc_demo's DensePV of it (`run_densepv.sh`'s
/// output); the export goes through every stage as the test above takes the tiny one.
/// `tools/inloc_reference/check_unseen.sh` makes both and runs it.
#[test]
#[ignore = "needs InLoc_demo under Octave: tools/inloc_reference/check_unseen.sh runs it"]
fn densepv_equals_inlocs_own_on_another_export() {
    let var = |k: &str| std::env::var(k).unwrap_or_else(|_| panic!("{k} is not set (see check_unseen.sh)"));
    let (csv, export) = (var("RP_REFERENCE_CSV"), var("RP_REFERENCE_EXPORT"));
    let text = std::fs::read_to_string(&csv).unwrap_or_else(|e| panic!("{csv}: {e}"));
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let config = inloc_config(t, &Path::new(ROOT).join("pipeline.toml"));
    common::pipeline_scores(&config, &t.join("cache"), Path::new(&export), &t.join("out"));
    densepv_equals_inlocs_own(&t.join("cache"), &text);
}

/// Every candidate's single-scan DensePV in `cache` equals the reference's (`reference`: the CSV
/// `run_densepv.sh` writes), its render covers as many pixels as InLoc's, where InLoc gives no
/// score the project gives none either (the candidate ranks last), and each query's top-1 is the
/// same.
fn densepv_equals_inlocs_own(cache: &Path, reference: &str) {
    let db = rusqlite::Connection::open(cache.join(rp_store::INDEX_FILE)).unwrap();
    let lookup = |sql: &str, q: &str, rank: i64| -> Option<Option<f64>> {
        db.query_row(sql, rusqlite::params![q, rank], |r| r.get::<_, Option<f64>>(0)).ok()
    };
    let stem = |s: &str| Path::new(s).file_stem().unwrap().to_string_lossy().into_owned();
    let mut lines = reference.lines();
    assert_eq!(lines.next(), Some("query,db,status,score,mask_pixels,query_width,query_height"));
    let mut rank_of: std::collections::BTreeMap<String, i64> = Default::default();
    let mut best: std::collections::BTreeMap<String, [(f64, i64); 2]> = Default::default();
    let (mut compared, mut worst) = (0, (0.0f64, String::new()));
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let q = stem(f[0]);
        let rank = *rank_of.entry(q.clone()).and_modify(|r| *r += 1).or_insert(0);
        let what = format!("{q} rank {rank} ({})", f[1]);
        // The cut-out InLoc scored is the candidate's database image (else the fixture is stale:
        // regenerate it with tools/inloc_reference/run_densepv.sh on a fresh export).
        let file = Path::new(f[1]).file_name().unwrap().to_str().unwrap();
        let (_, id, theta, phi) = rp_inloc::layout::parse_cutout_file(file).unwrap();
        let floor = f[1].split('/').next().unwrap();
        let want_db = rp_inloc::layout::db_image_name(&rp_inloc::layout::scan_name(floor, &id), theta, phi);
        let got_db: String = db
            .query_row(
                "SELECT db_image FROM current_candidates WHERE query = ?1 AND rank = ?2",
                rusqlite::params![q, rank],
                |r| r.get(0),
            )
            .unwrap_or_else(|e| panic!("{what}: no candidate ({e}); is the fixture stale?"));
        assert_eq!(got_db, want_db, "{what}: the fixture is stale (regenerate it)");
        let ours = lookup(
            "SELECT value FROM current_scores WHERE query = ?1 AND rank = ?2 AND method = 'DensePV' AND mode = 'single'",
            &q,
            rank,
        )
        .unwrap_or_else(|| panic!("{what}: no DensePV row"));
        if f[2] != "ok" {
            assert_eq!(ours, None, "{what}: InLoc gives no score ({}), the project {ours:?}", f[2]);
            continue;
        }
        let theirs: f64 = f[3].parse().unwrap();
        let ours = ours.unwrap_or_else(|| panic!("{what}: InLoc scores {theirs}, the project gives none"));
        let rel = (ours - theirs).abs() / theirs;
        if rel > worst.0 {
            worst = (rel, what.clone());
        }
        let coverage = lookup(
            "SELECT valid_fraction FROM current_renders WHERE query = ?1 AND rank = ?2 AND mode = 'single'",
            &q,
            rank,
        )
        .flatten()
        .unwrap();
        let (w, h): (f64, f64) = (f[5].parse().unwrap(), f[6].parse().unwrap());
        assert_eq!((coverage * w * h).round(), f[4].parse::<f64>().unwrap(), "{what}: rendered pixels");
        let b = best.entry(q).or_insert([(f64::NEG_INFINITY, -1); 2]);
        for (slot, v) in b.iter_mut().zip([theirs, ours]) {
            if v > slot.0 {
                *slot = (v, rank);
            }
        }
        compared += 1;
    }
    println!(
        "DensePV vs InLoc's own: {compared} candidates, largest relative difference {:.2e} ({})",
        worst.0, worst.1
    );
    assert!(compared >= 100, "{compared} candidates compared");
    assert!(worst.0 <= MAX_DENSEPV_REL_DIFF, "largest relative difference {:.2e} at {}", worst.0, worst.1);
    for (q, [theirs, ours]) in &best {
        assert_eq!(theirs.1, ours.1, "{q}: InLoc's top-1 is rank {}, the project's {}", theirs.1, ours.1);
    }
}
