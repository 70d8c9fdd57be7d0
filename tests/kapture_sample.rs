//! kapture's own RGB-D data as it is shipped (issue 22): the 7-Scenes "stairs" sample of kapture
//! 1.1.12's source archive (mapping = seq-02/03, query = seq-01/04, 640 × 480 depth and colour),
//! imported with only the options it needs (the depth sensor of two, the images folder beside
//! the kapture folder, the "no measurement" depth code) and run through every stage to Table 1.
//! The sample is not committed: `tools/kapture_sample/run.sh` fetches it as pip does; this test
//! runs when it is there (RP_KAPTURE_SAMPLE=<…>/kapture-1.1.12/samples/7scenes, default
//! out/kapture-sample/kapture-1.1.12/samples/7scenes) and says it skipped otherwise.

mod common;

use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn sample() -> Option<PathBuf> {
    let dir = std::env::var_os("RP_KAPTURE_SAMPLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(ROOT).join("out/kapture-sample/kapture-1.1.12/samples/7scenes"));
    dir.join("kapture/stairs/mapping/sensors/sensors.txt").exists().then_some(dir)
}

fn sql(config: &Path, cache: &Path, q: &str) -> String {
    let o = common::stage("rp-inspect", config, cache, &["sql", q]);
    o.assert_ok();
    o.stdout
}

#[test]
fn kapture_7scenes_stairs_sample_end_to_end() {
    let Some(sample) = sample() else {
        eprintln!("skipped: no kapture 7-Scenes sample (run tools/kapture_sample/run.sh)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let ds = sample.join("kapture/stairs");
    let cands = t.join("candidates.txt");
    let py = std::process::Command::new("python3")
        .arg(Path::new(ROOT).join("tools/kapture_sample/candidates.py"))
        .args([&ds, &cands])
        .status()
        .expect("python3 runs");
    assert!(py.success());
    // The shipped config with the options the sample needs, and nothing for names.
    let text = std::fs::read_to_string(Path::new(ROOT).join("pipeline.toml")).unwrap();
    let text = text
        .replacen("format = \"native\"", "format = \"kapture\"", 1)
        .replacen("superclass_csv = \"data/", &format!("superclass_csv = \"{ROOT}/data/"), 1)
        .replacen("candidates = \"candidates.txt\"", &format!("candidates = \"{}\"", cands.display()), 1)
        .replacen("depth_sensor = []", "depth_sensor = \"kinect_depth\"", 1)
        .replacen("images = \"\"", "images = \"../../microsoft/stairs\"", 1)
        .replacen("max_depth_m = 0.0", "max_depth_m = 10.0", 1);
    let cfg = common::write_config(t, "kapture.toml", &text);
    let (cache, out) = (t.join("cache"), t.join("out"));
    let scores = common::pipeline_scores(&cfg, &cache, &ds, &out);

    // Six frames of two sequences whose frame names repeat: unique names from the paths.
    let scans = sql(&cfg, &cache, "SELECT name, projection, rows, cols, fx FROM current_scans ORDER BY 1");
    assert!(scans.contains("seq-02_frame-000000") && scans.contains("seq-03_frame-000002"), "{scans}");
    assert_eq!(scans.lines().filter(|l| l.contains("perspective")).count(), 6, "{scans}");
    assert!(scans.contains("585"), "the raw depth camera's focal length: {scans}");
    let queries = sql(&cfg, &cache, "SELECT name, split, tx IS NOT NULL FROM current_queries ORDER BY 1");
    assert_eq!(queries.lines().filter(|l| l.contains("seq-0")).count(), 6, "{queries}");
    // Nearly every candidate (3 moved reference poses + 6 database poses per query) has a
    // DensePV score in both modes (a moved pose that sees nothing of its scan has none).
    let pv = scores
        .lines()
        .map(|l| l.split('\t').collect::<Vec<_>>())
        .filter(|f| f.len() >= 5 && f[2] == "DensePV" && f[4] != "NULL" && !f[4].is_empty())
        .count();
    assert!(pv >= 2 * 6 * 8, "{pv} DensePV scores:\n{scores}");
    // DensePV picks the 0.05 m candidate over the 0.25 m and 1 m ones (rank 2 of 0, 1, 2) for
    // most queries; the localiser's own order (DensePE) always picks the 1 m one.
    let picks =
        sql(&cfg, &cache, "SELECT query, rank FROM current_eval_choices WHERE method = 'DensePV@single' ORDER BY 1");
    let best = picks.lines().filter(|l| l.split('\t').nth(1) == Some("2")).count();
    let table = std::fs::read_to_string(out.join("table.txt")).unwrap();
    eprintln!("{table}\nDensePV (single) top-1 picks:\n{picks}");
    assert!(best >= 4, "DensePV picked the 0.05 m candidate for {best} of 6 queries:\n{picks}\n{table}");
}
