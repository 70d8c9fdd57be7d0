//! The whole pipeline on the tiny preset through the binaries, as a user runs it: outputs,
//! reruns that compute nothing, incremental reruns after a config edit, determinism across
//! thread counts, and the inspection commands.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::{CONFIG, Out, png_info, stage, summary, tiny_dataset};

/// `(binary, stage name)` in pipeline order.
const STAGES: [(&str, &str); 7] = [
    ("rp-import", "import"),
    ("rp-normals", "normals"),
    ("rp-semantics", "semantics"),
    ("rp-scangraph", "scangraph"),
    ("rp-render", "render"),
    ("rp-score", "score"),
    ("rp-eval", "eval"),
];

const SCORES_SQL: &str = "SELECT query, rank, db_image, method, mode, value, valid_fraction FROM current_scores ORDER BY query, rank, method, mode";

/// Runs every stage in order; import reads the tiny dataset, eval writes into `out`.
fn run_all(config: &Path, cache: &Path, out: &Path, threads: Option<usize>) -> Vec<(&'static str, Out)> {
    let ds = tiny_dataset().display().to_string();
    let out_s = out.display().to_string();
    let t = threads.map(|t| t.to_string());
    STAGES
        .iter()
        .map(|(bin, name)| {
            let mut extra: Vec<&str> = Vec::new();
            if let Some(t) = &t {
                extra.extend(["--threads", t.as_str()]);
            }
            match *name {
                "import" => extra.extend(["--dataset", ds.as_str()]),
                "eval" => extra.extend(["--out", out_s.as_str()]),
                _ => {}
            }
            let o = stage(bin, config, cache, &extra);
            o.assert_ok();
            (*name, o)
        })
        .collect()
}

fn inspect(cache: &Path, args: &[&str]) -> Out {
    stage("rp-inspect", Path::new(CONFIG), cache, args)
}

fn scores(cache: &Path) -> String {
    let o = inspect(cache, &["sql", SCORES_SQL]);
    o.assert_ok();
    o.stdout
}

/// The pipeline run once with `--threads 2` into a cache every test may read (never write).
struct Baseline {
    cache: PathBuf,
    out: PathBuf,
    runs: Vec<(&'static str, Out)>,
    table: String,
    scores: String,
}

fn baseline() -> &'static Baseline {
    static B: OnceLock<Baseline> = OnceLock::new();
    B.get_or_init(|| {
        let dir = common::process_dir("pipeline");
        let (cache, out) = (dir.join("cache"), dir.join("out"));
        let runs = run_all(Path::new(CONFIG), &cache, &out, Some(2));
        let table = runs.last().unwrap().1.stdout.clone();
        let scores = scores(&cache);
        Baseline { cache, out, runs, table, scores }
    })
}

fn manifest() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(tiny_dataset().join("dataset.json")).unwrap()).unwrap()
}

fn test_queries() -> Vec<String> {
    manifest()["queries"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|q| q["split"] == "test")
        .map(|q| q["name"].as_str().unwrap().to_string())
        .collect()
}

fn candidate_lines() -> usize {
    std::fs::read_to_string(tiny_dataset().join("candidates.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .count()
}

#[test]
fn every_stage_runs_and_eval_writes_its_files() {
    let b = baseline();
    let m = manifest();
    let n = |k: &str| m[k].as_array().unwrap().len();
    let (scans, dbs, queries) = (n("scans"), n("db_images"), n("queries"));
    for (name, o) in &b.runs {
        let s = summary(&o.stderr, name);
        assert!(s.items > 0 && s.computed > 0, "{name}: {}", o.stderr);
        assert_eq!(s.cached, 0, "{name} in a fresh cache: {}", o.stderr);
        assert_eq!(s.computed + s.skipped, s.items, "{name}: {}", o.stderr);
        assert!(s.reasons.contains("new item"), "{name}: {}", o.stderr);
    }
    let items = |name: &str| summary(&b.runs.iter().find(|(n, _)| *n == name).unwrap().1.stderr, name).items;
    assert_eq!(items("import"), scans + dbs + queries + queries, "one item per scan, db image, query, candidate list");
    assert_eq!(items("normals"), scans, "database normal maps are off by default ([normals] db_normal_maps)");
    let _ = dbs;
    assert_eq!(items("render"), candidate_lines());
    assert_eq!(items("score"), queries);
    assert_eq!(items("eval"), 1);

    for f in ["table.txt", "table.md", "table.csv", "curves.png", "errors.csv", "submission.txt"] {
        let p = b.out.join(f);
        assert!(p.is_file() && std::fs::metadata(&p).unwrap().len() > 0, "{} missing or empty", p.display());
    }
    let txt = std::fs::read_to_string(b.out.join("table.txt")).unwrap();
    assert_eq!(b.table.trim_end(), txt.trim_end(), "printed table differs from table.txt");
    for method in ["DensePE", "DensePV", "PSC", "DensePV+S", "DenseNV", "DensePNV+S", "Oracle"] {
        assert!(txt.contains(method), "table.txt lacks {method}:\n{txt}");
    }
    let md = std::fs::read_to_string(b.out.join("table.md")).unwrap();
    assert!(md.lines().filter(|l| l.starts_with('|')).count() >= 10, "table.md:\n{md}");
    let csv = std::fs::read_to_string(b.out.join("table.csv")).unwrap();
    let widths: Vec<usize> = csv.lines().map(|l| l.split(',').count()).collect();
    assert!(widths.len() >= 10 && widths.iter().all(|w| *w == widths[0] && *w >= 5), "table.csv:\n{csv}");

    let (w, h, _) = png_info(&b.out.join("curves.png"));
    assert!(w >= 200 && h >= 150, "curves.png is {w}x{h}");

    let tests = test_queries();
    assert!(!tests.is_empty());
    let errors = std::fs::read_to_string(b.out.join("errors.csv")).unwrap();
    let mut lines = errors.lines();
    assert_eq!(lines.next(), Some("method,query,rank,db_image,position_error_m,orientation_error_deg"));
    let rows: Vec<&str> = lines.collect();
    // 15 table rows + the oracle + the candidate recall (its nearest candidate), one line per test
    // query each.
    assert_eq!(rows.len(), 17 * tests.len(), "errors.csv:\n{errors}");
    let recall = rows.iter().filter(|l| l.starts_with("Candidate recall,")).count();
    assert_eq!(recall, tests.len(), "errors.csv:\n{errors}");

    let sub = std::fs::read_to_string(b.out.join("submission.txt")).unwrap();
    let sub_lines: Vec<&str> = sub.lines().collect();
    assert_eq!(sub_lines.len(), tests.len(), "submission.txt:\n{sub}");
    let mut named: Vec<String> = Vec::new();
    for l in &sub_lines {
        let fields: Vec<&str> = l.split_whitespace().collect();
        assert_eq!(fields.len(), 8, "submission line '{l}'");
        for f in &fields[1..] {
            f.parse::<f64>().unwrap_or_else(|_| panic!("submission field '{f}' in '{l}'"));
        }
        let q: Vec<f64> = fields[1..5].iter().map(|f| f.parse().unwrap()).collect();
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "quaternion of '{l}' is not unit");
        named.push(fields[0].to_string());
    }
    named.sort();
    let mut want = tests.clone();
    want.sort();
    assert_eq!(named, want);
}

#[test]
fn a_second_run_computes_nothing_and_prints_the_same_table() {
    let b = baseline();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    common::copy_dir(&b.cache, &cache);
    let runs = run_all(Path::new(CONFIG), &cache, &dir.path().join("out"), None);
    for (name, o) in &runs {
        let s = summary(&o.stderr, name);
        assert_eq!(s.computed, 0, "{name} recomputed: {}", o.stderr);
        let first = summary(&b.runs.iter().find(|(n, _)| n == name).unwrap().1.stderr, name);
        assert_eq!(
            (s.items, s.cached, s.skipped),
            (first.items, first.computed, first.skipped),
            "{name}: {}",
            o.stderr
        );
    }
    assert_eq!(runs.last().unwrap().1.stdout, b.table, "second run printed another table");
    for f in ["table.txt", "table.md", "table.csv", "curves.png", "errors.csv", "submission.txt"] {
        assert_eq!(
            std::fs::read(dir.path().join("out").join(f)).unwrap(),
            std::fs::read(b.out.join(f)).unwrap(),
            "{f} differs on the second run"
        );
    }
}

#[test]
fn normals_are_fitted_over_the_angle_of_five_rendered_pixels() {
    // The paper's 5 x 5 patch of the rendered view (the query's pixels) as a scan-grid window:
    // 5 pixels' angle over the scan's angle between adjacent rows, to the nearest odd count.
    let b = baseline();
    let rows_of = |sql: &str| {
        let o = inspect(&b.cache, &["sql", sql]);
        o.assert_ok();
        o.stdout
            .lines()
            .skip(1)
            .map(|l| l.split('\t').map(|v| v.parse::<f64>().unwrap()).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    };
    let mut px: Vec<f64> =
        rows_of("SELECT fx, fy FROM queries").iter().map(|r| 0.5 * (1.0 / r[0] + 1.0 / r[1])).collect();
    px.sort_by(f64::total_cmp);
    let px = px[px.len() / 2];
    let grid_rows = rows_of("SELECT DISTINCT rows FROM scans");
    assert_eq!(grid_rows.len(), 1, "{grid_rows:?}");
    let cells = 5.0 * px / (std::f64::consts::PI / grid_rows[0][0]);
    let expected = 2 * (((cells - 1.0) / 2.0).round().max(1.0) as usize) + 1;
    let stderr = &b.runs[1].1.stderr;
    let line =
        stderr.lines().find(|l| l.starts_with("normals: fitted over windows of")).unwrap_or_else(|| panic!("{stderr}"));
    assert!(line.starts_with(&format!("normals: fitted over windows of {expected} rows × ")), "{cells} cells: {line}");
    assert!(line.contains("(5 rendered pixels,"), "{line}");
    // Each scan keeps the window it was fitted over: its rows, then columns per grid row.
    let first = inspect(&b.cache, &["items", "normals"]);
    let scan =
        first.stdout.lines().find(|l| l.starts_with("scan/")).unwrap().split_whitespace().next().unwrap().to_string();
    let show = inspect(&b.cache, &["show", "normals", &scan]);
    show.assert_ok();
    let rows = grid_rows[0][0] as usize;
    assert!(
        show.stdout.lines().any(|l| l.trim_start().starts_with("window") && l.contains(&format!("[{}]", rows + 1))),
        "{}",
        show.stdout
    );
}

/// A copy of pipeline.toml with one [normals] number changed.
fn edited_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(CONFIG).unwrap();
    let old = "max_neighbor_distance_m = 0.1\n";
    assert_eq!(text.matches(old).count(), 1, "pipeline.toml no longer has '{old}'");
    common::write_config(dir, "pipeline-edited.toml", &text.replace(old, "max_neighbor_distance_m = 0.12\n"))
}

#[test]
fn editing_a_normals_number_reruns_normals_and_what_depends_on_it() {
    let b = baseline();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    common::copy_dir(&b.cache, &cache);
    let edited = edited_config(dir.path());

    // Before rerunning, `why` names the change (and computes nothing).
    let why = stage("rp-inspect", &edited, &cache, &["why", "normals", "semantics"]);
    why.assert_ok();
    let normals_line =
        why.stdout.lines().find(|l| l.contains("would be computed")).unwrap_or_else(|| panic!("{}", why.stdout));
    assert!(normals_line.contains("config changed: max_neighbor_distance_m"), "{}", why.stdout);
    let semantics_line = why.stdout.lines().find(|l| l.starts_with("semantics:")).unwrap();
    assert!(semantics_line.contains("nothing to recompute"), "{}", why.stdout);
    let n = summary(&b.runs[1].1.stderr, "normals").items;
    assert!(why.stdout.contains(&format!("{n} would be computed")), "{}", why.stdout);
    let still = stage("rp-inspect", &edited, &cache, &["why", "normals"]);
    assert_eq!(
        still.stdout,
        why.stdout.lines().take_while(|l| !l.starts_with("semantics:")).map(|l| format!("{l}\n")).collect::<String>(),
        "why changed the cache"
    );

    // A downstream stage refuses to run on stale upstream output, naming what to do.
    let early = stage("rp-scangraph", &edited, &cache, &[]);
    early.assert_failed();
    assert!(early.stderr.contains("normals") && early.stderr.contains("max_neighbor_distance_m"), "{}", early.stderr);

    let runs = run_all(&edited, &cache, &dir.path().join("out"), None);
    let get = |name: &str| &runs.iter().find(|(n, _)| *n == name).unwrap().1;
    for name in ["import", "semantics"] {
        let s = summary(&get(name).stderr, name);
        assert_eq!(s.computed, 0, "{name}: {}", get(name).stderr);
    }
    let s = summary(&get("normals").stderr, "normals");
    assert_eq!(s.computed, s.items, "{}", get("normals").stderr);
    assert!(s.reasons.contains("config changed: max_neighbor_distance_m"), "{}", get("normals").stderr);
    for name in ["scangraph", "render", "score", "eval"] {
        let s = summary(&get(name).stderr, name);
        assert!(s.computed > 0, "{name}: {}", get(name).stderr);
        assert!(s.reasons.contains("input changed"), "{name}: {}", get(name).stderr);
    }
    let sg = summary(&get("scangraph").stderr, "scangraph");
    assert!(sg.reasons.contains("input changed: normals"), "{}", get("scangraph").stderr);
    // Nothing left to do with the edited config; the stores still agree with themselves.
    let why = stage("rp-inspect", &edited, &cache, &["why", "normals", "scangraph", "render", "score", "eval"]);
    why.assert_ok();
    assert_eq!(why.stdout.matches("nothing to recompute").count(), 5, "{}", why.stdout);

    // The runs record why.
    let runs_out = inspect(&cache, &["runs", "normals", "--limit", "1"]);
    runs_out.assert_ok();
    assert!(
        runs_out.stdout.contains("computed: config changed: max_neighbor_distance_m: 0.1 → 0.12"),
        "{}",
        runs_out.stdout
    );

    // gc: unreferenced blobs none; with --items the superseded normals (and what only they fed) go.
    let gc = inspect(&cache, &["gc"]);
    gc.assert_ok();
    assert!(gc.stdout.starts_with("removed 0 items, 0 blobs"), "{}", gc.stdout);
    let gc = inspect(&cache, &["gc", "--items"]);
    gc.assert_ok();
    let removed: usize = gc.stdout.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(removed >= n, "gc --items removed {removed} items: {}", gc.stdout);
    let check = inspect(&cache, &["check"]);
    check.assert_ok();
    assert!(check.stdout.contains("cache is consistent"), "{}", check.stdout);
    let again = stage("rp-normals", &edited, &cache, &[]);
    again.assert_ok();
    assert_eq!(summary(&again.stderr, "normals").computed, 0, "{}", again.stderr);
    // The original config again: the old normals were collected, so they are computed afresh.
    let back = stage("rp-normals", Path::new(CONFIG), &cache, &[]);
    back.assert_ok();
    let s = summary(&back.stderr, "normals");
    assert_eq!(s.computed, s.items, "{}", back.stderr);
    assert!(s.reasons.contains("config changed: max_neighbor_distance_m"), "{}", back.stderr);

    // A damaged blob: check names it and fails; the next run recomputes exactly that item.
    let show = inspect(&cache, &["show", "normals", "scan/F1_000"]);
    show.assert_ok();
    let blob = show
        .stdout
        .lines()
        .find(|l| l.trim_start().starts_with("normals "))
        .and_then(|l| l.split_whitespace().last())
        .map(PathBuf::from)
        .unwrap_or_else(|| panic!("{}", show.stdout));
    let mut bytes = std::fs::read(&blob).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xFF;
    std::fs::write(&blob, &bytes).unwrap();
    let check = inspect(&cache, &["check"]);
    check.assert_failed();
    assert!(
        check.stdout.contains(&blob.display().to_string()[blob.display().to_string().len() - 20..]),
        "{}",
        check.stdout
    );
    let redo = stage("rp-normals", Path::new(CONFIG), &cache, &[]);
    redo.assert_ok();
    let s = summary(&redo.stderr, "normals");
    assert_eq!(s.computed, 1, "{}", redo.stderr);
    assert!(s.reasons.contains("cached output corrupt"), "{}", redo.stderr);
    inspect(&cache, &["check"]).assert_ok();
}

/// Bug (see the report): `rp-inspect why` plans each stage against the current heads, so after
/// a [normals] edit it says the downstream stages have nothing to recompute, though the rerun
/// recomputes them.
#[test]
fn why_predicts_the_downstream_recomputation() {
    let b = baseline();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    common::copy_dir(&b.cache, &cache);
    let edited = edited_config(dir.path());
    let why = stage("rp-inspect", &edited, &cache, &["why", "normals", "scangraph", "render", "score", "eval"]);
    why.assert_ok();
    for name in ["scangraph", "render", "score", "eval"] {
        let line = why.stdout.lines().find(|l| l.starts_with(&format!("{name}:"))).unwrap();
        assert!(!line.contains("nothing to recompute"), "why says {name} is up to date:\n{}", why.stdout);
    }
}

/// Issue 13, item 6: `rp-inspect why` without stage names plans every stage but import (whose
/// dataset folder is rp-import's argument), as the README says; `why import` plans it.
#[test]
fn why_without_stage_names_leaves_import_out() {
    let b = baseline();
    // The config's [dataset] path is not the folder the baseline imported: planning import
    // against it would report changes that propagate to every stage.
    let why = inspect(&b.cache, &["why"]);
    why.assert_ok();
    assert!(!why.stdout.lines().any(|l| l.starts_with("import:")), "why planned import:\n{}", why.stdout);
    for (_, name) in STAGES.iter().filter(|(_, n)| *n != "import") {
        let line = why
            .stdout
            .lines()
            .find(|l| l.starts_with(&format!("{name}:")))
            .unwrap_or_else(|| panic!("no line for {name}:\n{}", why.stdout));
        assert!(line.contains("nothing to recompute"), "{name} after a full run:\n{}", why.stdout);
    }
    // rp-train never ran on the baseline: its stages are planned too.
    assert!(why.stdout.lines().any(|l| l.starts_with("trainset:")), "{}", why.stdout);
    let named = inspect(&b.cache, &["why", "import"]);
    named.assert_ok();
    assert!(named.stdout.starts_with("import:"), "{}", named.stdout);
}

#[test]
fn one_thread_gives_the_same_table_and_scores_as_two() {
    let b = baseline();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let runs = run_all(Path::new(CONFIG), &cache, &dir.path().join("out"), Some(1));
    assert_eq!(runs.last().unwrap().1.stdout, b.table, "--threads 1 printed another table");
    let one = scores(&cache);
    assert!(one.lines().count() > 100, "too few score rows:\n{one}");
    assert_eq!(one, b.scores, "scores differ between --threads 1 and --threads 2");
    for f in ["errors.csv", "submission.txt", "table.csv"] {
        assert_eq!(
            std::fs::read(dir.path().join("out").join(f)).unwrap(),
            std::fs::read(b.out.join(f)).unwrap(),
            "{f}"
        );
    }
    // The runs recorded the thread count they used.
    let (_, rows) = rp_store::Store::open(&cache, &rp_store::StoreOptions::default())
        .unwrap()
        .query_strings("SELECT DISTINCT threads FROM runs")
        .unwrap();
    assert_eq!(rows, vec![vec!["1".to_string()]]);
}

#[test]
fn inspect_commands_work_on_the_result() {
    let b = baseline();
    let cache = &b.cache;
    let dir = tempfile::tempdir().unwrap();

    let st = inspect(cache, &["stages"]);
    st.assert_ok();
    for (_, name) in STAGES {
        let line = st
            .stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("{}", st.stdout));
        let f: Vec<&str> = line.split_whitespace().collect();
        assert!(f[1].parse::<usize>().unwrap() > 0 && f[2] == "ok", "stages line '{line}'");
    }

    let runs = inspect(cache, &["runs", "render"]);
    runs.assert_ok();
    assert!(runs.stdout.contains(" render v") && runs.stdout.contains("computed: new item"), "{}", runs.stdout);
    let render_skipped = summary(&b.runs[4].1.stderr, "render").skipped;
    assert!(render_skipped > 0, "the tiny preset has failed localiser poses: {}", b.runs[4].1.stderr);
    assert!(runs.stdout.contains(&format!("{render_skipped} skipped: new item")), "{}", runs.stdout);

    let items = inspect(cache, &["items", "render"]);
    items.assert_ok();
    assert_eq!(items.stdout.lines().count(), candidate_lines(), "{}", items.stdout);
    let only = inspect(cache, &["items", "render", "test_0000/"]);
    only.assert_ok();
    let per_query = std::fs::read_to_string(tiny_dataset().join("candidates.txt"))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("test_0000 "))
        .count();
    assert!(per_query > 0);
    assert_eq!(only.stdout.lines().count(), per_query, "{}", only.stdout);
    assert!(only.stdout.lines().all(|l| l.starts_with("test_0000/")), "{}", only.stdout);

    let show = inspect(cache, &["show", "render", "test_0000/00"]);
    show.assert_ok();
    for part in ["fingerprint", "graph.rgb", "single.depth_mm", "inputs:", "import/query/test_0000", "scangraph/db/"] {
        assert!(show.stdout.contains(part), "show lacks '{part}':\n{}", show.stdout);
    }
    let missing = inspect(cache, &["show", "render", "no_such/00"]);
    missing.assert_failed();
    assert!(missing.stderr.contains("no_such/00"), "{}", missing.stderr);

    let (qw, qh) = common::query_size(tiny_dataset(), "test_0000");
    let exports: [(&str, &str, &str, (u32, u32)); 3] = [
        ("render", "test_0000/00", "graph.rgb", (qw, qh)),
        ("semantics", "query/test_0000", "mask_c", (qw, qh)),
        ("normals", "scan/F1_000", "normals", scan_size("F1_000")),
    ];
    for (st, item, art, size) in exports {
        let png = dir.path().join(format!("{}.png", art.replace('.', "_")));
        let o = inspect(cache, &["export", st, item, art, "--out", &png.display().to_string()]);
        o.assert_ok();
        let (w, h, colour) = png_info(&png);
        assert_eq!((w, h), size, "{st}/{item} {art}");
        assert_eq!(colour, 2, "{st}/{item} {art}: expected an RGB PNG");
    }
    let bad = inspect(
        cache,
        &[
            "export",
            "render",
            "test_0000/00",
            "no_such_artifact",
            "--out",
            &dir.path().join("x.png").display().to_string(),
        ],
    );
    bad.assert_failed();
    assert!(bad.stderr.contains("no_such_artifact") && !dir.path().join("x.png").exists(), "{}", bad.stderr);

    let cmp = dir.path().join("compare.png");
    let o = inspect(cache, &["compare", "test_0000", "0", "--out", &cmp.display().to_string()]);
    o.assert_ok();
    let (w, h, _) = png_info(&cmp);
    assert_eq!((w, h), (5 * qw + 4 * 4, qh), "compare = photo | rgb | depth | normals | labels");

    // explain: one line per candidate with both modes' rendered fractions and scores, and each
    // merged render's pixels by scan, which add up to its rendered fraction.
    let ex = inspect(cache, &["explain", "test_0000"]);
    ex.assert_ok();
    let (table, merged) = ex.stdout.split_once("\nscans of the merged").expect("two parts");
    let numbered = |text: &str| {
        text.lines().filter(|l| l.split_whitespace().next().is_some_and(|t| t.parse::<i64>().is_ok())).count()
    };
    assert!(ex.stdout.starts_with("query test_0000 (test, "), "{}", ex.stdout);
    assert_eq!(numbered(table), per_query, "{}", ex.stdout);
    assert!(numbered(merged) > 0 && merged.contains(" %"), "{}", ex.stdout);
    assert_eq!(table.matches('*').count() - 1, 6, "one top-1 mark per method and mode:\n{}", ex.stdout);
    let db = rp_store::Store::open_read_only(cache, &rp_store::StoreOptions::default()).unwrap();
    let (_, sums) = db
        .query_strings(
            "SELECT r.valid_fraction, SUM(s.fraction) FROM current_renders r JOIN current_render_sources s \
             ON s.query = r.query AND s.rank = r.rank AND s.mode = r.mode GROUP BY r.query, r.rank, r.mode",
        )
        .unwrap();
    assert!(!sums.is_empty());
    for row in &sums {
        let (v, s): (f64, f64) = (row[0].parse().unwrap(), row[1].parse().unwrap());
        assert!((v - s).abs() < 1e-9, "rendered fraction {v} vs sources {s}");
    }
    let none = inspect(cache, &["explain", "no_such_query"]);
    none.assert_failed();
    assert!(none.stderr.contains("no_such_query"), "{}", none.stderr);

    let check = inspect(cache, &["check"]);
    check.assert_ok();
    assert!(check.stdout.contains("cache is consistent"), "{}", check.stdout);

    // gc on a copy (the baseline is shared): nothing is unreferenced in a fresh cache.
    let copy = dir.path().join("cache");
    common::copy_dir(cache, &copy);
    let gc = inspect(&copy, &["gc"]);
    gc.assert_ok();
    assert!(gc.stdout.starts_with("removed 0 items, 0 blobs (0 bytes)"), "{}", gc.stdout);
    let gc = inspect(&copy, &["gc", "--items"]);
    gc.assert_ok();
    assert!(gc.stdout.starts_with("removed 0 items, 0 blobs (0 bytes)"), "{}", gc.stdout);

    // sql refuses writes.
    let w = inspect(cache, &["sql", "DELETE FROM heads"]);
    w.assert_failed();
    let (_, rows) = rp_store::Store::open(cache, &rp_store::StoreOptions::default())
        .unwrap()
        .query_strings("SELECT COUNT(*) FROM heads")
        .unwrap();
    assert_ne!(rows[0][0], "0");
}

fn scan_size(name: &str) -> (u32, u32) {
    let m = manifest();
    let s = m["scans"].as_array().unwrap().iter().find(|s| s["name"] == name).unwrap();
    (s["cols"].as_u64().unwrap() as u32, s["rows"].as_u64().unwrap() as u32)
}

/// Hard links of a dataset folder (files replaced later are removed first, never written through).
fn linked_copy(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        let to = dst.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            linked_copy(&e.path(), &to);
        } else if std::fs::hard_link(e.path(), &to).is_err() {
            std::fs::copy(e.path(), &to).unwrap();
        }
    }
}

/// Defects 4 and 5 of issue 14 and the Table 1 denominator: a scan with no valid point, a
/// training query and a test query without candidates. With `on_bad_item = "skip"` every stage
/// finishes: the scan's skip reaches render, rp-train trains without the query, and the test
/// query without candidates counts as a failure in the evaluation.
#[test]
fn bad_items_propagate_as_skips_through_every_stage() {
    let dir = common::process_dir("badprop");
    let ds = dir.join("ds");
    linked_copy(tiny_dataset(), &ds);
    let m = manifest();
    let cands_text = std::fs::read_to_string(ds.join("candidates.txt")).unwrap();
    let lines: Vec<&str> = cands_text.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()).collect();
    // The scan behind the first candidate's database image loses every point.
    let db0 = lines[0].split_whitespace().nth(1).unwrap();
    let db = m["db_images"].as_array().unwrap().iter().find(|d| d["name"] == db0).unwrap();
    let scan_name = db["scan"].as_str().unwrap().to_string();
    let scan = m["scans"].as_array().unwrap().iter().find(|s| s["name"] == scan_name.as_str()).unwrap();
    let xyz_path = ds.join(scan["xyz"].as_str().unwrap());
    let mut npy = std::fs::read(&xyz_path).unwrap();
    let data_at = 10 + u16::from_le_bytes([npy[8], npy[9]]) as usize;
    for c in npy[data_at..].chunks_exact_mut(4) {
        c.copy_from_slice(&f32::NAN.to_le_bytes());
    }
    std::fs::remove_file(&xyz_path).unwrap();
    std::fs::write(&xyz_path, &npy).unwrap();
    // One training and one test query lose their candidates.
    let first_of = |split: &str| {
        m["queries"].as_array().unwrap().iter().find(|q| q["split"] == split).unwrap()["name"]
            .as_str()
            .unwrap()
            .to_string()
    };
    let (train_q, test_q) = (first_of("train"), first_of("test"));
    let kept: String = cands_text
        .lines()
        .filter(|l| {
            let q = l.split_whitespace().next().unwrap_or("");
            q != train_q && q != test_q
        })
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::remove_file(ds.join("candidates.txt")).unwrap();
    std::fs::write(ds.join("candidates.txt"), kept).unwrap();
    // One epoch is enough to show training runs.
    let text = std::fs::read_to_string(CONFIG).unwrap().replacen("epochs = 10", "epochs = 1", 1);
    let config = common::write_config(&dir, "pipeline.toml", &text);
    let cache = dir.join("cache");
    let out = dir.join("out");
    let ds_s = ds.display().to_string();
    let out_s = out.display().to_string();
    let import = stage("rp-import", &config, &cache, &["--dataset", &ds_s]);
    import.assert_ok();
    let normals = stage("rp-normals", &config, &cache, &[]);
    normals.assert_ok();
    assert!(summary(&normals.stderr, "normals").skipped >= 1, "{}", normals.stderr);
    for bin in ["rp-semantics", "rp-scangraph", "rp-render", "rp-score"] {
        stage(bin, &config, &cache, &[]).assert_ok();
    }
    let train = std::process::Command::new(env!("CARGO_BIN_EXE_rp-train"))
        .current_dir(common::ROOT)
        .args(["--config", &config.display().to_string(), "--cache", &cache.display().to_string()])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(train.status.success(), "rp-train failed: {}", String::from_utf8_lossy(&train.stderr));
    let eval = stage("rp-eval", &config, &cache, &["--out", &out_s]);
    eval.assert_ok();
    let errors = std::fs::read_to_string(out.join("errors.csv")).unwrap();
    let dense_pe_rows: Vec<&str> = errors.lines().filter(|l| l.starts_with("DensePE,")).collect();
    assert_eq!(dense_pe_rows.len(), test_queries().len(), "every test query is evaluated:\n{errors}");
    assert!(
        errors.lines().any(|l| l.starts_with(&format!("DensePE,{test_q},,"))),
        "the query without candidates is not a failure:\n{errors}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs a binary of the package from `cwd` (not the package folder) with `--config` and
/// `--cache`.
fn stage_in(bin: &str, cwd: &Path, config: &Path, cache: &Path, extra: &[&str]) -> Out {
    let mut c = common::command(bin);
    c.current_dir(cwd).arg("--config").arg(config).arg("--cache").arg(cache).args(extra);
    let o = c.stdin(std::process::Stdio::null()).output().unwrap();
    Out {
        what: format!("{bin} (in {})", cwd.display()),
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).to_string(),
        stderr: String::from_utf8_lossy(&o.stderr).to_string(),
    }
}

/// Issue 13, item 5: relative paths in a config file are relative to the file's folder, whatever
/// the working directory; command-line paths stay relative to the working directory; the
/// fingerprints do not depend on where the config file is.
#[test]
fn config_paths_are_relative_to_the_config_file() {
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    linked_copy(tiny_dataset(), &t.join("ds"));
    let text = std::fs::read_to_string(CONFIG).unwrap();
    assert_eq!(text.matches("path = \"out/demo/dataset\"").count(), 1);
    let text = text.replacen("path = \"out/demo/dataset\"", "path = \"../ds\"", 1);
    // conf/pipeline.toml with conf/data linked: superclass_csv = "data/..." as in the package.
    let config = common::write_config(&t.join("conf"), "pipeline.toml", &text);
    let cache = t.join("cache");
    let elsewhere = t.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    // Started in a folder holding neither the dataset nor the mapping, without --dataset.
    let import = stage_in("rp-import", &elsewhere, &config, &cache, &[]);
    import.assert_ok();
    assert!(summary(&import.stderr, "import").items > 0, "{}", import.stderr);
    stage_in("rp-normals", &elsewhere, &config, &cache, &[]).assert_ok();
    let sem = stage_in("rp-semantics", &elsewhere, &config, &cache, &[]);
    sem.assert_ok();
    assert!(summary(&sem.stderr, "semantics").computed > 0, "{}", sem.stderr);
    // The package's own config (the same text, another folder) finds everything up to date.
    let again = stage("rp-semantics", Path::new(CONFIG), &cache, &[]);
    again.assert_ok();
    assert_eq!(summary(&again.stderr, "semantics").computed, 0, "{}", again.stderr);
    // --dataset is relative to the working directory, not to the config's folder.
    let wrong = stage_in("rp-import", &t.join("conf"), &config, &cache, &["--dataset", "ds"]);
    wrong.assert_failed();
    assert!(wrong.stderr.contains("ds"), "{}", wrong.stderr);
    stage_in("rp-import", t, &config, &cache, &["--dataset", "ds"]).assert_ok();
}

/// Issue 13, items 2 and 4: a dataset whose queries have neither labels nor normals and with no
/// training query. rp-train finishes (its stages run with no items), also with TrainPV
/// disabled; the table shows "n/a" (not 0.0) for the methods without any score with a note of
/// what is missing; the submission falls back to `submission_fallback` with a warning, or,
/// without a fallback, rp-eval fails and writes nothing.
#[test]
fn missing_inputs_show_na_and_no_training_queries_still_train_and_evaluate() {
    let dir = common::process_dir("noinputs");
    let ds = dir.join("ds");
    linked_copy(tiny_dataset(), &ds);
    let mut m = manifest();
    for q in m["queries"].as_array_mut().unwrap() {
        let q = q.as_object_mut().unwrap();
        q.remove("labels");
        q.remove("normals");
        q.insert("split".into(), "test".into());
    }
    std::fs::remove_file(ds.join("dataset.json")).unwrap();
    std::fs::write(ds.join("dataset.json"), serde_json::to_string_pretty(&m).unwrap()).unwrap();
    let text = std::fs::read_to_string(CONFIG).unwrap();
    let config = common::write_config(&dir, "pipeline.toml", &text);
    let cache = dir.join("cache");
    let ds_s = ds.display().to_string();
    stage("rp-import", &config, &cache, &["--dataset", &ds_s]).assert_ok();
    for bin in ["rp-normals", "rp-semantics", "rp-scangraph", "rp-render", "rp-score"] {
        stage(bin, &config, &cache, &[]).assert_ok();
    }
    let train = |config: &Path| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rp-train"))
            .current_dir(common::ROOT)
            .args(["--config", &config.display().to_string(), "--cache", &cache.display().to_string()])
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "rp-train failed: {err}");
        err
    };
    let err = train(&config);
    assert_eq!(summary(&err, "trainset").items, 0, "{err}");
    let tr = summary(&err, "train");
    let n = rp_pipeline::trainpv::VARIANTS.len();
    assert_eq!((tr.items, tr.skipped), (n, n), "no model without training queries: {err}");

    let out = dir.join("out");
    let eval = stage("rp-eval", &config, &cache, &["--out", &out.display().to_string()]);
    eval.assert_ok();
    let table = std::fs::read_to_string(out.join("table.txt")).unwrap();
    assert_eq!(eval.stdout.trim_end(), table.trim_end(), "rp-eval prints the table");
    let row = |label: &str, section: &str| -> Vec<String> {
        let from = table.find(&format!("-- {section} --")).unwrap_or_else(|| panic!("no {section}:\n{table}"));
        let line = table[from..].lines().find(|l| l.split("  ").next() == Some(label)).unwrap_or_else(|| {
            panic!("no row {label} in {section}:\n{table}");
        });
        line[label.len()..].split_whitespace().map(|c| c.trim_end_matches('*').to_string()).collect()
    };
    for section in ["w/o scan-graph", "w/ scan-graph"] {
        for na in ["PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"] {
            assert_eq!(row(na, section), ["n/a"; 4], "{na} {section}:\n{table}");
        }
        assert!(row("DensePV", section).iter().all(|c| c.parse::<f64>().is_ok()), "{table}");
    }
    for (label, what) in [
        ("TrainPV (random)", "TrainPV"),
        ("TrainPV (DPE)", "TrainPV"),
        ("TrainPNV+S (random)", "TrainPNV+S"),
        ("TrainPNV+S (DPE)", "TrainPNV+S"),
    ] {
        assert_eq!(row(label, "trained"), ["n/a"; 4], "{what}:\n{table}");
    }
    assert!(table.contains("\nn/a: no test query has predicted normals"), "{table}");
    assert!(table.contains("TrainPNV+S have no score"), "{table}");
    assert!(table.contains("\nn/a: no test query has semantic labels"), "{table}");
    assert!(table.contains("\ntied top-1 picks (equal scores; the lower localiser rank wins): "), "{table}");
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("w/ scan-graph,DensePNV,n/a,n/a,n/a,n/a,")), "{csv}");
    // The default submission method (DensePV+S@graph) has nothing: DensePV@graph with a warning.
    assert!(
        eval.stderr.contains("rp-eval: warning: submission.txt holds DensePV@graph ([eval] submission_fallback)"),
        "{}",
        eval.stderr
    );
    assert!(table.contains("\nsubmission.txt: DensePV@graph\n"), "{table}");
    let sub = std::fs::read_to_string(out.join("submission.txt")).unwrap();
    let tests = manifest()["queries"].as_array().unwrap().len();
    assert!(sub.lines().count() > 0 && sub.lines().count() <= tests, "submission.txt:\n{sub}");
    // The percentages of n/a methods are not recorded as numbers.
    let rows = inspect(&cache, &["sql", "SELECT COUNT(*) FROM current_eval_summary WHERE method = 'DenseNV@graph'"]);
    rows.assert_ok();
    assert_eq!(rows.stdout.lines().nth(1), Some("0"), "{}", rows.stdout);

    // Without a fallback rp-eval fails, one line, and writes nothing.
    let strict = common::write_config(
        &dir,
        "strict.toml",
        &text.replacen("submission_fallback = \"DensePV@graph\"", "submission_fallback = \"\"", 1),
    );
    let out2 = dir.join("out-strict");
    let failed = stage("rp-eval", &strict, &cache, &["--out", &out2.display().to_string()]);
    failed.assert_failed();
    assert_eq!(failed.stderr.trim_end().lines().count(), 1, "{}", failed.stderr);
    assert!(
        failed.stderr.contains("submission_method 'DensePV+S@graph' has no pose for any query")
            && failed.stderr.contains("submission_fallback is empty"),
        "{}",
        failed.stderr
    );
    assert!(!out2.exists(), "a failed rp-eval wrote {:?}", common::list_files(&out2));

    // TrainPV disabled: rp-train runs its stages with no items, and eval has no trained rows.
    let off = common::write_config(
        &dir,
        "off.toml",
        &text.replacen("[trainpv]\nenabled = true", "[trainpv]\nenabled = false", 1),
    );
    assert_ne!(std::fs::read_to_string(&off).unwrap(), text);
    train(&off);
    let out3 = dir.join("out-off");
    let e = stage("rp-eval", &off, &cache, &["--out", &out3.display().to_string()]);
    e.assert_ok();
    assert!(!e.stdout.contains("-- trained --"), "{}", e.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scan cache too small for the scans one merged render needs at once is refused before any
/// work, naming the item and the size to set — only when something is to be rendered.
#[test]
fn a_scan_cache_below_one_merged_render_is_refused_up_front() {
    let b = baseline();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    common::copy_dir(&b.cache, &cache);
    let text = std::fs::read_to_string(CONFIG).unwrap();
    assert_eq!(text.matches("scan_cache_mb = 3072\n").count(), 1, "pipeline.toml no longer has scan_cache_mb = 3072");
    let small = text.replace("scan_cache_mb = 3072\n", "scan_cache_mb = 1\n");
    // Nothing to render: the small cache is no reason to fail.
    let same = common::write_config(dir.path(), "small.toml", &small);
    let o = stage("rp-render", &same, &cache, &[]);
    o.assert_ok();
    assert_eq!(summary(&o.stderr, "render").computed, 0, "{}", o.stderr);
    // Something to render: refused, with nothing written.
    let before = inspect(&cache, &["dump"]).stdout;
    assert_eq!(text.matches("occlusion_tolerance_m = 0.05\n").count(), 1);
    let edited = common::write_config(
        dir.path(),
        "small-edited.toml",
        &small.replace("occlusion_tolerance_m = 0.05\n", "occlusion_tolerance_m = 0.06\n"),
    );
    let o = stage("rp-render", &edited, &cache, &[]);
    o.assert_failed();
    let msg = o.stderr.trim();
    assert!(
        msg.contains("scan_cache_mb = 1 cannot hold the") && msg.contains("set scan_cache_mb to at least"),
        "{msg}"
    );
    assert_eq!(msg.lines().count(), 1, "{msg}");
    assert_eq!(inspect(&cache, &["dump"]).stdout, before, "a refused run changed the store");
}
