//! The InLoc path end to end: the tiny built-in dataset exported to the InLoc layout and imported
//! back gives exactly the scores and the table of the native import.

use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn run(bin: &str, args: &[&str]) -> String {
    let out = Command::new(bin).args(args).current_dir(ROOT).output().expect("binary runs");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{bin} {args:?} failed: {stderr}");
    String::from_utf8_lossy(&out.stdout).to_string() + &stderr
}

fn pipeline(config: &Path, cache: &Path, dataset: &Path, out: &Path) -> String {
    let c = ["--config", config.to_str().unwrap(), "--cache", cache.to_str().unwrap()];
    let mut args = c.to_vec();
    args.extend(["--dataset", dataset.to_str().unwrap()]);
    run(env!("CARGO_BIN_EXE_rp-import"), &args);
    for bin in [
        env!("CARGO_BIN_EXE_rp-normals"),
        env!("CARGO_BIN_EXE_rp-semantics"),
        env!("CARGO_BIN_EXE_rp-scangraph"),
        env!("CARGO_BIN_EXE_rp-render"),
        env!("CARGO_BIN_EXE_rp-score"),
    ] {
        run(bin, &c);
    }
    let mut e = c.to_vec();
    e.extend(["--out", out.to_str().unwrap()]);
    run(env!("CARGO_BIN_EXE_rp-eval"), &e);
    run(
        env!("CARGO_BIN_EXE_rp-inspect"),
        &[
            &c[..],
            &["sql", "SELECT query, rank, method, mode, value, valid_fraction FROM current_scores ORDER BY 1, 2, 3, 4"],
        ]
        .concat(),
    )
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

#[test]
fn inloc_export_imports_back_to_the_same_scores_and_table() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let (config, native, inloc) = tiny_native_and_inloc(t);
    assert!(inloc.join("database/scans").is_dir() && inloc.join("database/cutouts").is_dir());

    let text = std::fs::read_to_string(&config).unwrap();
    let inloc_text = text.replacen("format = \"native\"", "format = \"inloc\"", 1).replacen(
        "query_naming = \"file-name\"",
        "query_naming = \"stem\"",
        1,
    );
    assert_ne!(inloc_text, text);
    let inloc_config = t.join("inloc.toml");
    std::fs::write(&inloc_config, inloc_text).unwrap();

    let a = pipeline(&config, &t.join("cache-native"), &native, &t.join("out-native"));
    let b = pipeline(&inloc_config, &t.join("cache-inloc"), &inloc, &t.join("out-inloc"));
    assert!(a.lines().count() > 100, "scores listed: {a}");
    assert_eq!(a, b, "scores differ between the native and the InLoc import");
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
    std::fs::write(&inloc_config, cfg_text).unwrap();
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
    std::fs::write(t.join("inloc.toml"), cfg).unwrap();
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
