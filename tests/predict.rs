//! rp-predict through the binaries on the tiny preset, as a user runs it: on a dataset imported
//! without query labels and normals, the predicted maps (tiny ONNX models of
//! crates/predict/tests/models) flow through semantics and score and make the +S, NV and PSC
//! methods score; reruns are cached until a model, a setting or the photo changes; the dataset's
//! own maps win unless `replace_dataset`; bad models and photos fail with one line naming the
//! file and nothing written to the cache.

mod common;

use std::path::{Path, PathBuf};

use common::{CONFIG, Out, ROOT, stage, summary, tiny_dataset};

fn models_dir() -> PathBuf {
    Path::new(ROOT).join("crates/predict/tests/models")
}

/// `text` with `key = value` set in `[section]` (the key must be written there).
fn set(text: &str, section: &str, key: &str, value: &str) -> String {
    let head = format!("\n[{section}]\n");
    let start = text.find(&head).unwrap_or_else(|| panic!("no [{section}]")) + head.len();
    let end = text[start..].find("\n[").map_or(text.len(), |i| start + i);
    let at = text[start..end]
        .match_indices(&format!("\n{key} = "))
        .next()
        .map(|(i, _)| start + i + 1)
        .or_else(|| text[start..end].starts_with(&format!("{key} = ")).then_some(start))
        .unwrap_or_else(|| panic!("no {key} in [{section}]"));
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    format!("{}{key} = {value}{}", &text[..at], &text[line_end..])
}

/// A config in `dir` with predict on: the tiny models copied to `dir/models` and named relative
/// to the config's folder, input at the tiny query size, normalisation as the models expect.
fn predict_config(dir: &Path, edits: &[(&str, &str, &str)]) -> PathBuf {
    std::fs::create_dir_all(dir.join("models")).unwrap();
    for m in ["seg_tiny.onnx", "normals_tiny.onnx"] {
        std::fs::copy(models_dir().join(m), dir.join("models").join(m)).unwrap();
    }
    let mut t = std::fs::read_to_string(CONFIG).unwrap();
    let csv = format!("\"{}\"", Path::new(ROOT).join("data/ade20k_superclasses.csv").display());
    t = set(&t, "semantics", "superclass_csv", &csv);
    t = set(&t, "predict", "enabled", "true");
    for (sec, model) in [("predict.segmentation", "seg_tiny.onnx"), ("predict.normals", "normals_tiny.onnx")] {
        t = set(&t, sec, "model", &format!("\"models/{model}\""));
        t = set(&t, sec, "input_width", "64");
        t = set(&t, sec, "input_height", "48");
        t = set(&t, sec, "mean", "[0.5, 0.5, 0.5]");
        t = set(&t, sec, "std", "[0.5, 0.5, 0.5]");
    }
    for (sec, key, value) in edits {
        t = set(&t, sec, key, value);
    }
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, t).unwrap();
    path
}

/// The tiny dataset with every query's labels and normals removed from the manifest.
fn dataset_without_query_maps(dir: &Path) -> PathBuf {
    let ds = dir.join("ds");
    common::copy_dir(tiny_dataset(), &ds);
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("dataset.json")).unwrap()).unwrap();
    for q in m["queries"].as_array_mut().unwrap() {
        q["labels"] = serde_json::Value::Null;
        q["normals"] = serde_json::Value::Null;
    }
    std::fs::write(ds.join("dataset.json"), serde_json::to_string_pretty(&m).unwrap()).unwrap();
    ds
}

fn queries() -> usize {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tiny_dataset().join("dataset.json")).unwrap()).unwrap();
    m["queries"].as_array().unwrap().len()
}

fn sql(cache: &Path, q: &str) -> String {
    let o = stage("rp-inspect", Path::new(CONFIG), cache, &["sql", q]);
    o.assert_ok();
    o.stdout
}

fn import(config: &Path, cache: &Path, ds: &Path) {
    stage("rp-import", config, cache, &["--dataset", &ds.display().to_string()]).assert_ok();
}

/// Scored candidates per method and mode (rows with a value).
fn scored(cache: &Path) -> std::collections::BTreeMap<String, usize> {
    sql(cache, "SELECT method || '@' || mode, COUNT(value) FROM current_scores GROUP BY 1 ORDER BY 1")
        .lines()
        .filter_map(|l| {
            let cols: Vec<&str> = l.split('\t').collect();
            match cols.as_slice() {
                [m, n] => n.parse().ok().map(|n| (m.to_string(), n)),
                _ => None,
            }
        })
        .collect()
}

fn run_rest(config: &Path, cache: &Path, out: &Path) -> Vec<Out> {
    let mut outs = Vec::new();
    for bin in ["rp-normals", "rp-semantics", "rp-scangraph", "rp-render", "rp-score", "rp-eval"] {
        let extra: Vec<String> =
            if bin == "rp-eval" { vec!["--out".into(), out.display().to_string()] } else { vec![] };
        let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
        let o = stage(bin, config, cache, &extra);
        o.assert_ok();
        outs.push(o);
    }
    outs
}

/// The artifacts of the predict heads: `item name dtype shape blob`, sorted.
fn predicted(cache: &Path) -> String {
    sql(
        cache,
        "SELECT h.item, a.name, a.dtype, a.shape, a.blob FROM heads h JOIN artifacts a ON a.fingerprint = h.fingerprint \
         WHERE h.stage = 'predict' ORDER BY h.item, a.name",
    )
}

const CHANGED: [&str; 6] = ["DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S", "DensePV+S", "PSC"];

#[test]
fn predicted_maps_flow_downstream_and_make_the_semantic_and_normal_methods_score() {
    let dir = common::process_dir("predict-flow");
    let ds = dataset_without_query_maps(&dir);
    let cfg = predict_config(&dir.join("cfg"), &[]);
    // The same config with predict off (so the two runs differ in [predict] only).
    let shipped = &predict_config(&dir.join("off"), &[("predict", "enabled", "false")]);
    let (cache, out_a, out_b) = (dir.join("cache"), dir.join("out-a"), dir.join("out-b"));

    // Without predictions (the shipped config: predict off; rp-predict does nothing).
    import(shipped, &cache, &ds);
    let idle = stage("rp-predict", shipped, &cache, &[]);
    idle.assert_ok();
    assert!(idle.stderr.contains("nothing to do"), "{}", idle.stderr);
    let before_runs = run_rest(shipped, &cache, &out_a);
    let before = scored(&cache);
    let table_before = before_runs.last().unwrap().stdout.clone();
    for m in CHANGED {
        for mode in ["single", "graph"] {
            assert_eq!(before.get(&format!("{m}@{mode}")).copied().unwrap_or(0), 0, "{m}@{mode} scored: {before:?}");
        }
    }
    assert!(before["DensePV@single"] > 0, "{before:?}");

    // Semantics refuses to read predictions that were never made.
    let early = stage("rp-semantics", &cfg, &cache, &[]);
    early.assert_failed();
    assert!(early.stderr.contains("predict") && early.stderr.contains("never run"), "{}", early.stderr);

    // With predictions.
    let p = stage("rp-predict", &cfg, &cache, &[]);
    p.assert_ok();
    let s = summary(&p.stderr, "predict");
    assert_eq!((s.items, s.computed), (queries(), queries()), "{}", p.stderr);
    let arts = predicted(&cache);
    let rows: Vec<Vec<&str>> = arts.lines().skip(1).map(|l| l.split('\t').collect()).collect();
    for (name, channels) in [("labels", "1"), ("normals", "3")] {
        let of: Vec<&Vec<&str>> = rows.iter().filter(|r| r[1] == name).collect();
        assert_eq!(of.len(), queries(), "{name}: {arts}");
        for r in of {
            let dims: Vec<&str> = r[3].split(|c: char| !c.is_ascii_digit()).filter(|d| !d.is_empty()).collect();
            assert_eq!(dims, ["96", "128", channels], "{name} at the working resolution: {arts}");
        }
    }
    let after_runs = run_rest(&cfg, &cache, &out_b);
    let sem = summary(&after_runs[1].stderr, "semantics");
    assert_eq!(sem.computed, queries(), "semantics computes (only) the query masks: {}", after_runs[1].stderr);
    assert_eq!(summary(&after_runs[3].stderr, "render").computed, 0, "{}", after_runs[3].stderr);
    let sc = summary(&after_runs[4].stderr, "score");
    assert!(sc.computed > 0 && sc.reasons.contains("input changed"), "{}", after_runs[4].stderr);
    let after = scored(&cache);
    for m in CHANGED {
        for mode in ["single", "graph"] {
            let k = format!("{m}@{mode}");
            assert!(after.get(&k).copied().unwrap_or(0) > 0, "{k} has no score with predictions: {after:?}");
        }
    }
    assert_eq!(after["DensePV@single"], before["DensePV@single"]);
    let table_after = after_runs.last().unwrap().stdout.clone();
    assert_ne!(table_before, table_after);
    let row = |t: &str, m: &str| t.lines().find(|l| l.trim_start().starts_with(m)).map(str::to_string);
    assert_ne!(row(&table_before, "DenseNV"), row(&table_after, "DenseNV"), "{table_before}\n{table_after}");
    eprintln!("without predictions:\n{table_before}\nwith predictions:\n{table_after}");

    // A second run reuses everything; 1 thread gives the same artifacts as 2.
    let again = stage("rp-predict", &cfg, &cache, &["--threads", "2"]);
    again.assert_ok();
    let s = summary(&again.stderr, "predict");
    assert_eq!((s.computed, s.cached), (0, queries()), "{}", again.stderr);
    let cache1 = dir.join("cache1");
    import(shipped, &cache1, &ds);
    stage("rp-predict", &cfg, &cache1, &["--threads", "1"]).assert_ok();
    assert_eq!(predicted(&cache1), arts, "1 and 2 threads differ");

    // A setting changes: every item again, saying why.
    let cfg2 = predict_config(&dir.join("cfg2"), &[("predict.normals", "mean", "[0.4, 0.5, 0.5]")]);
    let o = stage("rp-predict", &cfg2, &cache1, &[]);
    o.assert_ok();
    let s = summary(&o.stderr, "predict");
    assert_eq!(s.computed, queries(), "{}", o.stderr);
    assert!(s.reasons.contains("config changed") && s.reasons.contains("mean"), "{}", o.stderr);
    // The model file's content changes (same path): recomputed; moved (same content): reused.
    std::fs::copy(models_dir().join("seg_wrong_classes.onnx"), dir.join("cfg2/models/seg_tiny.onnx")).unwrap();
    let bad = stage("rp-predict", &cfg2, &cache1, &[]);
    bad.assert_failed();
    // rp-predict failed on the new model: the stages reading predictions refuse the old ones
    // (issue 22: rp-semantics used to report them cached).
    let stale = stage("rp-semantics", &cfg2, &cache1, &[]);
    stale.assert_failed();
    assert!(
        stale.stderr.contains("stage predict is out of date (its config changed: segmentation.model_blake3:")
            && stale.stderr.contains("run it before semantics"),
        "{}",
        stale.stderr
    );
    let mut text = std::fs::read_to_string(&cfg2).unwrap();
    text = set(&text, "predict.segmentation", "model", "\"moved/seg.onnx\"");
    std::fs::create_dir_all(dir.join("cfg2/moved")).unwrap();
    std::fs::copy(models_dir().join("seg_tiny.onnx"), dir.join("cfg2/moved/seg.onnx")).unwrap();
    std::fs::write(&cfg2, &text).unwrap();
    let moved = stage("rp-predict", &cfg2, &cache1, &[]);
    moved.assert_ok();
    assert_eq!(summary(&moved.stderr, "predict").computed, 0, "{}", moved.stderr);
    // A different segmentation model (the SegFormer-architecture one, uncompressed here).
    let z = std::fs::read(models_dir().join("segformer_mini.onnx.zst")).unwrap();
    let raw = zstd::decode_all(&z[..]).unwrap();
    std::fs::write(dir.join("cfg2/moved/seg.onnx"), raw).unwrap();
    let other = stage("rp-predict", &cfg2, &cache1, &[]);
    other.assert_ok();
    let s = summary(&other.stderr, "predict");
    assert_eq!(s.computed, queries(), "{}", other.stderr);
    assert!(s.reasons.contains("config changed") && s.reasons.contains("model_blake3"), "{}", other.stderr);
}

#[test]
fn the_dataset_maps_win_unless_replace_dataset() {
    let dir = common::process_dir("predict-replace");
    let cache = dir.join("cache");
    let keep = predict_config(&dir.join("keep"), &[]);
    import(&keep, &cache, tiny_dataset());
    let p = stage("rp-predict", &keep, &cache, &[]);
    p.assert_ok();
    assert_eq!(summary(&p.stderr, "predict").items, 0, "every query has labels and normals: {}", p.stderr);
    let replace = predict_config(&dir.join("replace"), &[("predict", "replace_dataset", "true")]);
    let p = stage("rp-predict", &replace, &cache, &[]);
    p.assert_ok();
    assert_eq!(summary(&p.stderr, "predict").computed, queries(), "{}", p.stderr);
    stage("rp-semantics", &replace, &cache, &[]).assert_ok();
    let lineage = sql(
        &cache,
        "SELECT DISTINCT l.input_stage FROM heads h JOIN lineage l ON l.fingerprint = h.fingerprint \
         WHERE h.stage = 'semantics' AND h.item LIKE 'query/%' ORDER BY 1",
    );
    assert!(lineage.contains("predict") && !lineage.contains("import"), "{lineage}");
    // Database cut-outs too when asked: every one has labels in the tiny set, so only with replace.
    let db = predict_config(
        &dir.join("db"),
        &[("predict", "replace_dataset", "true"), ("predict", "database_images", "true")],
    );
    let p = stage("rp-predict", &db, &cache, &[]);
    p.assert_ok();
    let s = summary(&p.stderr, "predict");
    assert!(s.items > queries() && s.cached == queries(), "{}", p.stderr);
}

/// The cache's files (blobs and all) and the predict rows of the index.
fn cache_state(cache: &Path) -> (Vec<(String, u64)>, String) {
    let files = common::list_files(&cache.join("blobs"));
    let rows = sql(
        cache,
        "SELECT (SELECT COUNT(*) FROM runs WHERE stage = 'predict'), (SELECT COUNT(*) FROM items WHERE stage = 'predict'), \
         (SELECT COUNT(*) FROM item_events WHERE stage = 'predict')",
    );
    (files, rows)
}

/// What is wrong, the config edits, the file the error must name, what it must say.
type BadCase<'a> = (&'a str, Vec<(&'a str, &'a str, String)>, String, &'a str);

#[test]
fn bad_models_and_photos_fail_with_one_line_naming_the_file_and_write_nothing() {
    let dir = common::process_dir("predict-bad");
    let cache = dir.join("cache");
    let good = predict_config(&dir.join("good"), &[]);
    import(&good, &cache, tiny_dataset());
    let state = cache_state(&cache);
    let not_onnx = dir.join("not_a_model.onnx");
    std::fs::write(&not_onnx, "name,value\nwall,1\n").unwrap();
    let m = models_dir();
    let abs = |p: &Path| format!("\"{}\"", p.display());
    let cases: Vec<BadCase> = vec![
        (
            "150 classes",
            vec![("predict.segmentation", "model", abs(&m.join("seg_wrong_classes.onnx")))],
            m.join("seg_wrong_classes.onnx").display().to_string(),
            "10 channels",
        ),
        (
            "3 channels",
            vec![("predict.normals", "model", abs(&m.join("normals_wrong_channels.onnx")))],
            m.join("normals_wrong_channels.onnx").display().to_string(),
            "4 channels",
        ),
        (
            "missing",
            vec![("predict.segmentation", "model", "\"models/absent.onnx\"".into())],
            // Relative to the config's folder.
            dir.join("missing/models/absent.onnx").display().to_string(),
            "cannot read",
        ),
        (
            "not onnx",
            vec![("predict.normals", "model", abs(&not_onnx))],
            not_onnx.display().to_string(),
            "not an ONNX model",
        ),
        (
            "small photo",
            vec![
                // The tiny queries come with labels: only replacing them makes items to check.
                ("predict", "replace_dataset", "true".into()),
                ("predict.segmentation", "input_width", "256".into()),
                ("predict.segmentation", "input_height", "192".into()),
                ("predict.segmentation", "allow_upscale", "false".into()),
            ],
            "query/".into(),
            "smaller than the model input 256x192",
        ),
    ];
    for (what, edits, file, needle) in cases {
        let sub = dir.join(what.replace(' ', "_"));
        let edits: Vec<(&str, &str, &str)> = edits.iter().map(|(s, k, v)| (*s, *k, v.as_str())).collect();
        let cfg = predict_config(&sub, &edits);
        let o = stage("rp-predict", &cfg, &cache, &[]);
        o.assert_failed();
        let err = o.stderr.trim_end();
        assert!(!err.contains('\n'), "{what}: one line: {err}");
        assert!(err.starts_with("rp-predict: error: "), "{what}: {err}");
        assert!(err.contains(&file), "{what}: names {file}: {err}");
        assert!(err.contains(needle), "{what}: says {needle}: {err}");
        if what == "small photo" {
            assert!(err.contains("seg_tiny.onnx") && err.contains("128x96"), "{what}: {err}");
        }
        assert_eq!(cache_state(&cache), state, "{what}: the cache changed");
    }
    // The same checks with the good config pass, and write.
    stage("rp-predict", &good, &cache, &[]).assert_ok();
}

/// Issue 22: preprocessing settings that cannot work are refused at load, each naming its
/// section and key (one line, nothing written): a zero input height (was reported as
/// input_width), a mean or std of other than 3 values (a 4-element one was accepted), a std so
/// small that the normalised input is not finite (was found only as "-inf" in the output).
#[test]
fn impossible_preprocessing_settings_are_refused_naming_the_key() {
    let dir = common::process_dir("predict-settings");
    let cache = dir.join("cache");
    let cases: [(&str, &str, &str, &[&str]); 6] = [
        ("height", "input_height", "0", &["[predict.segmentation] input_height: the input size must be positive"]),
        ("width", "input_width", "9000", &["[predict.segmentation] input_width: the input size must be at most 8192"]),
        ("mean4", "mean", "[0.5, 0.5, 0.5, 0.5]", &["mean", "4 values, expected 3 (one per input channel"]),
        ("mean1", "mean", "[0.5]", &["mean", "1 value, expected 3"]),
        ("std4", "std", "[0.5, 0.5, 0.5, 0.5]", &["std", "4 values, expected 3"]),
        (
            "tiny std",
            "std",
            "[1e-300, 0.5, 0.5]",
            &["[predict.segmentation] std: 1e-300 (channel 0) makes the normalised input", "not finite"],
        ),
    ];
    for (what, key, value, needles) in cases {
        let cfg = predict_config(&dir.join(what.replace(' ', "_")), &[("predict.segmentation", key, value)]);
        for bin in ["rp-predict", "rp-semantics"] {
            let o = stage(bin, &cfg, &cache, &[]);
            o.assert_failed();
            let err = o.stderr.trim_end();
            assert!(!err.contains('\n'), "{what}: one line: {err}");
            assert!(err.starts_with(&format!("{bin}: error: {}:", cfg.display())), "{what}: names the config: {err}");
            for n in needles {
                assert!(err.contains(n), "{what}: says {n:?}: {err}");
            }
        }
        assert!(!cache.exists(), "{what}: a cache was created");
    }
}
