//! Bad input: every case is one clear error line on stderr naming the file, a non-zero exit, and
//! nothing written.

mod common;

use std::path::{Path, PathBuf};

use common::{CONFIG, Out, run, stage};
use rp_store::{Store, StoreOptions};

/// Asserts a failure with exactly one stderr line, of the form `<bin>: error: …`, containing every
/// `needle`.
fn assert_one_line_error(out: &Out, bin: &str, needles: &[&str]) {
    out.assert_failed();
    let lines: Vec<&str> = out.stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{}: expected one error line, got:\n{}", out.what, out.stderr);
    assert!(lines[0].starts_with(&format!("{bin}: error: ")), "{}: {}", out.what, lines[0]);
    for n in needles {
        assert!(lines[0].contains(n), "{}: error does not name '{n}': {}", out.what, lines[0]);
    }
    assert!(out.stdout.trim().is_empty(), "{}: printed on stdout: {}", out.what, out.stdout);
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn missing_config() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("nowhere").join("pipeline.toml");
    let cache = dir.path().join("cache");
    for bin in ["rp-normals", "rp-import", "rp-eval", "rp-inspect"] {
        let mut args = vec!["--config".to_string(), s(&cfg), "--cache".into(), s(&cache)];
        if bin == "rp-inspect" {
            args.push("stages".into());
        }
        let out = run(bin, &args);
        assert_one_line_error(&out, bin, &[&s(&cfg)]);
        assert!(!cache.exists(), "{bin} created the cache");
    }
    let out = run("rp-synth", &["--config", &s(&cfg), "--preset", "tiny", "--out", &s(&dir.path().join("ds"))]);
    assert_one_line_error(&out, "rp-synth", &[&s(&cfg)]);
    assert_eq!(common::list_files(dir.path()), Vec::<(String, u64)>::new(), "something was written");
}

/// Writes a copy of pipeline.toml with `line` inserted after the first line starting with
/// `after` (or replacing it, with `replace`), and returns its path and the 1-based line number.
fn edited(dir: &Path, after: &str, line: &str, replace: bool) -> (PathBuf, usize) {
    let text = std::fs::read_to_string(CONFIG).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let i = lines.iter().position(|l| l.starts_with(after)).unwrap_or_else(|| panic!("pipeline.toml has no '{after}'"));
    let at = if replace {
        lines[i] = line.to_string();
        i
    } else {
        lines.insert(i + 1, line.to_string());
        i + 1
    };
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    (path, at + 1)
}

#[test]
fn malformed_config_names_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    // An unknown key in [normals].
    let (cfg, line) = edited(dir.path(), "window_size = 5", "window_sise = 7", false);
    for bin in ["rp-normals", "rp-scangraph", "rp-import"] {
        let out = stage(bin, &cfg, &cache, &[]);
        assert_one_line_error(&out, bin, &[&format!("{}:{line}", s(&cfg)), "window_sise"]);
        assert!(!cache.exists(), "{bin} created the cache");
    }
    // A key of the wrong type.
    let (cfg, line) = edited(dir.path(), "min_neighbors = 6", "min_neighbors = \"six\"", true);
    let out = stage("rp-normals", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-normals", &[&format!("{}:{line}", s(&cfg)), "min_neighbors"]);
    // A number where a table of the store is expected, and broken TOML syntax.
    let (cfg, line) = edited(dir.path(), "zstd_level = 3", "zstd_level = = 3", true);
    let out = stage("rp-score", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-score", &[&format!("{}:{line}", s(&cfg))]);
    assert!(!cache.exists(), "a malformed config created the cache");
}

#[test]
fn unwritable_cache_folder() {
    let dir = tempfile::tempdir().unwrap();
    // Root ignores permission bits: a path below a regular file can never be created.
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"not a folder").unwrap();
    let cache = file.join("cache");
    for bin in ["rp-normals", "rp-import", "rp-eval"] {
        let out = stage(bin, Path::new(CONFIG), &cache, &[]);
        assert_one_line_error(&out, bin, &[&s(&cache), "not writable"]);
    }
    let out = run("rp-selftest", &["--cache", &s(&cache), "--items", "3", "--floats", "3"]);
    assert_one_line_error(&out, "rp-selftest", &[&s(&cache), "not writable"]);
    assert_eq!(std::fs::read(&file).unwrap(), b"not a folder");
    assert_eq!(common::list_files(dir.path()), vec![("plain-file".to_string(), 12)]);
}

#[test]
fn cache_of_a_newer_format_is_refused_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    drop(Store::open(&cache, &StoreOptions::default()).unwrap());
    {
        let c = rusqlite::Connection::open(cache.join(rp_store::INDEX_FILE)).unwrap();
        let n = c.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'", []).unwrap();
        assert_eq!(n, 1, "no schema_version row in meta");
    }
    let index = cache.join(rp_store::INDEX_FILE);
    let before = std::fs::read(&index).unwrap();
    let files = store_files(&cache);
    assert!(!files.iter().any(|(f, _)| f.ends_with("-wal")), "the WAL was not checkpointed: {files:?}");
    let ds = s(&dir.path().join("no-dataset"));
    let runs: Vec<(&str, Vec<&str>)> = vec![
        ("rp-normals", vec![]),
        ("rp-import", vec!["--dataset", &ds]),
        ("rp-eval", vec!["--out", "/nonexistent-out"]),
        ("rp-inspect", vec!["stages"]),
        ("rp-inspect", vec!["gc", "--items"]),
    ];
    for (bin, extra) in runs {
        let out = stage(bin, Path::new(CONFIG), &cache, &extra);
        assert_one_line_error(&out, bin, &[&s(&index), "newer", "99"]);
        assert_eq!(std::fs::read(&index).unwrap(), before, "{bin} changed the index");
        assert_eq!(store_files(&cache), files, "{bin} changed the cache folder");
    }
    let out = run("rp-selftest", &["--cache", &s(&cache), "--items", "3", "--floats", "3"]);
    assert_one_line_error(&out, "rp-selftest", &[&s(&index), "newer"]);
    assert_eq!(std::fs::read(&index).unwrap(), before, "rp-selftest changed the index");
    assert_eq!(store_files(&cache), files);
}

/// The files of a store folder, leaving out what a read-only SQLite connection to a WAL database
/// leaves behind (its shared-memory file and an empty WAL: no content).
fn store_files(cache: &Path) -> Vec<(String, u64)> {
    common::list_files(cache)
        .into_iter()
        .filter(|(f, len)| !(f.ends_with("-shm") || (f.ends_with("-wal") && *len == 0)))
        .collect()
}

/// A copy of the tiny dataset made of hard links (cheap); [`replace`] swaps a file for a new one
/// without touching the shared original.
fn linked_copy(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        let to = dst.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            linked_copy(&e.path(), &to);
        } else {
            // Another file system: a plain copy.
            if std::fs::hard_link(e.path(), &to).is_err() {
                std::fs::copy(e.path(), &to).unwrap();
            }
        }
    }
}

fn replace(path: &Path, bytes: &[u8]) {
    std::fs::remove_file(path).unwrap();
    std::fs::write(path, bytes).unwrap();
}

/// `rp-import` of a damaged copy fails naming `file` and imports nothing, whether or not the
/// cache existed.
fn import_fails(ds: &Path, file: &Path, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    // The cache does not exist yet: it must not exist afterwards.
    let cache = dir.path().join("cache");
    let out = stage("rp-import", Path::new(CONFIG), &cache, &["--dataset", &s(ds)]);
    let mut all = vec![s(file)];
    all.extend(needles.iter().map(|n| n.to_string()));
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
    assert_one_line_error(&out, "rp-import", &all);
    assert!(!cache.exists(), "a failed import left a cache behind: {:?}", common::list_files(&cache));
    // The cache exists (another stage's items in it): no import item is added.
    let existing = dir.path().join("existing");
    run("rp-selftest", &["--cache", &s(&existing), "--items", "5", "--floats", "10"]).assert_ok();
    let out = stage("rp-import", Path::new(CONFIG), &existing, &["--dataset", &s(ds)]);
    assert_one_line_error(&out, "rp-import", &all);
    let store = Store::open(&existing, &StoreOptions::default()).unwrap();
    assert_eq!(store.stages().unwrap(), vec![("selftest".to_string(), 5)]);
    assert!(store.items_of_stage("import").unwrap().is_empty(), "import items were committed");
    let (_, rows) = store.query_strings("SELECT COUNT(*) FROM scans").unwrap();
    assert_eq!(rows[0][0], "0");
    let st = stage("rp-inspect", Path::new(CONFIG), &existing, &["stages"]);
    st.assert_ok();
    let line = st.stdout.lines().find(|l| l.starts_with("import")).unwrap();
    assert!(line.split_whitespace().nth(1) == Some("0"), "{}", st.stdout);
}

#[test]
fn damaged_dataset_imports_nothing() {
    let original = common::tiny_dataset();
    // The intact dataset imports (so each failure below is the damage's doing).
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let ok = stage("rp-import", Path::new(CONFIG), &dir.path().join("cache"), &["--dataset", &s(original)]);
    ok.assert_ok();
    assert!(common::summary(&ok.stderr, "import").computed > 0);

    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(original.join("dataset.json")).unwrap()).unwrap();
    let scan = |i: usize, k: &str| manifest["scans"][i][k].as_str().unwrap().to_string();
    let db = |i: usize, k: &str| manifest["db_images"][i][k].as_str().unwrap().to_string();

    // A file the manifest names is gone.
    let d = dir.path().join("deleted");
    linked_copy(original, &d);
    let gone = d.join(scan(3, "rgb"));
    std::fs::remove_file(&gone).unwrap();
    import_fails(&d, &gone, &["missing"]);

    // A truncated PNG.
    let d = dir.path().join("truncated");
    linked_copy(original, &d);
    let png = d.join(db(0, "rgb"));
    let bytes = std::fs::read(&png).unwrap();
    replace(&png, &bytes[..bytes.len() / 2]);
    import_fails(&d, &png, &[]);

    // A pose that is not a rotation.
    let d = dir.path().join("pose");
    linked_copy(original, &d);
    let mut m = manifest.clone();
    m["db_images"][3]["camera_from_world"]["q_wxyz"] = serde_json::json!([1.0, 1.0, 0.0, 0.0]);
    replace(&d.join("dataset.json"), serde_json::to_string_pretty(&m).unwrap().as_bytes());
    import_fails(&d, &d.join("dataset.json"), &[&db(3, "name"), "rotation"]);

    // An image whose size does not match its xyz grid.
    let d = dir.path().join("size");
    linked_copy(original, &d);
    let rgb = d.join(scan(2, "rgb"));
    replace(&rgb, &std::fs::read(original.join(db(0, "rgb"))).unwrap());
    import_fails(&d, &rgb, &["size"]);

    // A candidate naming a database image that does not exist.
    let d = dir.path().join("candidate");
    linked_copy(original, &d);
    let cands = d.join("candidates.txt");
    let text = std::fs::read_to_string(&cands).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let at = lines.iter().position(|l| !l.starts_with('#') && !l.trim().is_empty()).unwrap() + 2;
    let mut f: Vec<String> = lines[at].split_whitespace().map(str::to_string).collect();
    f[1] = "F9_999_no_such_image".into();
    lines[at] = f.join(" ");
    replace(&cands, (lines.join("\n") + "\n").as_bytes());
    import_fails(&d, &cands, &[&format!("line {}", at + 1), "F9_999_no_such_image"]);

    // Files far larger than they can be (issue 22): a symlink to /dev/zero instead of a scan's
    // points, an image or a text file, and a points file with a valid header but far too much
    // data, are refused naming the file, without being read whole (no memory blow-up, no hang).
    let zero = |name: &str, file: &str, needles: &[&str]| {
        let d = dir.path().join(name);
        linked_copy(original, &d);
        let f = d.join(file);
        std::fs::remove_file(&f).unwrap();
        std::os::unix::fs::symlink("/dev/zero", &f).unwrap();
        import_fails(&d, &f, needles);
    };
    let points = manifest["scans"][1]["xyz"].as_str().or(manifest["scans"][1]["range"].as_str()).unwrap().to_string();
    let big = points.ends_with(".npy");
    zero("zero-points", &points, &["more than the", "(not a regular file)"]);
    zero("zero-rgb", &db(1, "rgb"), &["cannot decode image"]);
    zero("zero-manifest", "dataset.json", &["line 1 is longer than 65536 bytes"]);
    zero("zero-candidates", "candidates.txt", &["line 1 is longer than 65536 bytes"]);
    if big {
        let d = dir.path().join("big-points");
        linked_copy(original, &d);
        let f = d.join(&points);
        let mut bytes = std::fs::read(&f).unwrap();
        let n = bytes.len();
        bytes.resize(n * 3, 0);
        replace(&f, &bytes);
        import_fails(&d, &f, &["bytes, more than the", "float32 values"]);
    }

    // The original was not damaged through the links.
    let again = stage("rp-import", Path::new(CONFIG), &dir.path().join("cache"), &["--dataset", &s(original)]);
    again.assert_ok();
    assert_eq!(common::summary(&again.stderr, "import").computed, 0, "{}", again.stderr);
}

/// Defect 2 of issue 14: two imports race into a folder that does not exist yet, one of a
/// damaged dataset. The failing one must leave the other's cache alone.
#[test]
fn a_failing_import_racing_a_good_one_into_a_new_folder_removes_nothing() {
    let original = common::tiny_dataset();
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let bad = dir.path().join("bad");
    linked_copy(original, &bad);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(original.join("dataset.json")).unwrap()).unwrap();
    // The last query's photo is damaged: found late, after the good import has started writing.
    let last = manifest["queries"].as_array().unwrap().last().unwrap()["rgb"].as_str().unwrap().to_string();
    let png = bad.join(&last);
    let bytes = std::fs::read(&png).unwrap();
    replace(&png, &bytes[..bytes.len() / 3]);
    for trial in 0..4 {
        let cache = dir.path().join(format!("cache{trial}"));
        let spawn = |ds: &Path| {
            common::command("rp-import")
                .args(["--config", CONFIG, "--cache", &s(&cache), "--dataset", &s(ds)])
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        };
        // Alternate which one starts first.
        let (good, badp) = if trial % 2 == 0 {
            let g = spawn(original);
            (g, spawn(&bad))
        } else {
            let b = spawn(&bad);
            (spawn(original), b)
        };
        let g = good.wait_with_output().unwrap();
        let b = badp.wait_with_output().unwrap();
        assert!(g.status.success(), "trial {trial}: good import failed: {}", String::from_utf8_lossy(&g.stderr));
        assert!(!b.status.success(), "trial {trial}: the damaged import succeeded");
        assert!(String::from_utf8_lossy(&b.stderr).contains(&last), "{}", String::from_utf8_lossy(&b.stderr));
        assert!(cache.join(rp_store::INDEX_FILE).exists(), "trial {trial}: the failing import removed the cache");
        let store = Store::open(&cache, &StoreOptions::default()).unwrap();
        assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new(), "trial {trial}");
        let n = store.heads("import").unwrap().len();
        assert!(n > 0, "trial {trial}: no import items");
        let again = stage("rp-import", Path::new(CONFIG), &cache, &["--dataset", &s(original)]);
        again.assert_ok();
        assert_eq!(common::summary(&again.stderr, "import").computed, 0, "trial {trial}: {}", again.stderr);
    }
}

/// Defect 3: non-finite floats are refused with `file:line:col`, naming section and key.
#[test]
fn non_finite_config_values_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    for (key, value) in [
        ("pnv_weight_without_normals = ", "nan"),
        ("min_descriptor_distance = ", "inf"),
        ("random_max_translation_m = ", "-inf"),
        ("random_max_rotation_deg = ", "+nan"),
        ("curve_max_rotation_deg = ", "inf"),
        ("curve_max_distance_m = ", "nan"),
        ("max_planarity_ratio = ", "inf"),
        ("occlusion_tolerance_m = ", "nan"),
    ] {
        let name = key.trim_end_matches(" = ");
        let (cfg, line) = edited(dir.path(), key, &format!("{key}{value}"), true);
        let col = key.len() + 1;
        let out = stage("rp-eval", &cfg, &cache, &[]);
        assert_one_line_error(&out, "rp-eval", &[&format!("{}:{line}:{col}:", s(&cfg)), name, "finite"]);
        assert!(!cache.exists());
    }
}

/// Minor items of issue 14 about config errors.
#[test]
fn config_range_errors_name_line_column_and_key_once() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    // A range error: file:line:col, the section once, the key.
    let (cfg, line) = edited(dir.path(), "window_size = 5", "window_size = 4", true);
    let out = stage("rp-normals", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-normals", &[&format!("{}:{line}:", s(&cfg)), "[normals]", "window_size"]);
    assert_eq!(out.stderr.matches("normals").count(), 2, "{}", out.stderr); // binary name + section
    // window_size has an upper bound.
    let (cfg, line) = edited(dir.path(), "window_size = 5", "window_size = 1001", true);
    let out = stage("rp-normals", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-normals", &[&format!("{}:{line}:", s(&cfg)), "window_size"]);
    // epochs = 0 and an unknown oracle method are refused at load, naming the key.
    let (cfg, line) = edited(dir.path(), "epochs = 10", "epochs = 0", true);
    let out = stage("rp-normals", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-normals", &[&format!("{}:{line}:", s(&cfg)), "epochs"]);
    let (cfg, line) = edited(dir.path(), "oracle = ", "oracle = [\"DensePV@single\", \"NoSuchMethod@graph\"]", true);
    let out = stage("rp-normals", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-normals", &[&format!("{}:{line}:", s(&cfg)), "oracle", "NoSuchMethod"]);
    // An unknown top-level table is blamed on itself, not on the table before it.
    let (cfg, line) = edited(dir.path(), "[eval]", "[evaluation]\nx = 1\n[eval]", true);
    let out = stage("rp-normals", &cfg, &cache, &[]);
    assert_one_line_error(&out, "rp-normals", &[&format!("{}:{line}:", s(&cfg)), "evaluation"]);
    assert!(!out.stderr.contains("[trainpv"), "{}", out.stderr);
    assert!(!cache.exists());
}

/// Defect 7: `rp-inspect check` finds damaged index pages, and stages refuse the index.
#[test]
fn check_finds_damaged_index_pages() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    run("rp-selftest", &["--cache", &s(&cache), "--items", "300", "--floats", "10"]).assert_ok();
    let db = cache.join(rp_store::INDEX_FILE);
    let (root, page_size): (i64, i64) = {
        let c = rusqlite::Connection::open(&db).unwrap();
        let root = c
            .query_row("SELECT rootpage FROM sqlite_master WHERE name = 'artifacts_by_blob'", [], |r| r.get(0))
            .unwrap();
        let ps = c.query_row("PRAGMA page_size", [], |r| r.get(0)).unwrap();
        (root, ps)
    };
    let mut bytes = std::fs::read(&db).unwrap();
    let start = ((root - 1) * page_size) as usize;
    for b in &mut bytes[start + 8..start + page_size as usize] {
        *b = 0x5A;
    }
    std::fs::write(&db, &bytes).unwrap();
    let out = stage("rp-inspect", Path::new(CONFIG), &cache, &["check"]);
    out.assert_failed();
    assert!(!out.stdout.contains("cache is consistent"), "{}", out.stdout);
    assert!(out.stdout.contains("damaged"), "{}", out.stdout);
    let out = run("rp-selftest", &["--cache", &s(&cache), "--items", "301", "--floats", "10"]);
    assert_one_line_error(&out, "rp-selftest", &["damaged", "index"]);
}

/// Defect 8: read-only `rp-inspect` commands work on a cache on a full disk.
#[test]
fn inspect_reads_a_cache_on_a_full_disk() {
    let mnt = tempfile::tempdir().unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=4m", "tmpfs"])
        .arg(mnt.path())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here");
        return;
    }
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }
    let _guard = Unmount(mnt.path().to_path_buf());
    let cache = mnt.path().join("cache");
    run("rp-selftest", &["--cache", &s(&cache), "--items", "20", "--floats", "100"]).assert_ok();
    // Fill the disk.
    let mut i = 0;
    while std::fs::write(mnt.path().join(format!("fill{i}")), vec![7u8; 16 * 1024]).is_ok() {
        i += 1;
    }
    let mut j = 0;
    while std::fs::write(mnt.path().join(format!("byte{j}")), [7u8; 256]).is_ok() {
        j += 1;
    }
    for args in [vec!["stages"], vec!["check"], vec!["items", "selftest"], vec!["sql", "SELECT COUNT(*) FROM items"]] {
        let out = stage("rp-inspect", Path::new(CONFIG), &cache, &args);
        out.assert_ok();
    }
    // A writer fails with one clear line and leaves no temporary file.
    let out = run("rp-selftest", &["--cache", &s(&cache), "--items", "40", "--floats", "100000", "--seed", "9"]);
    out.assert_failed();
    let tmp = common::list_files(&cache.join("tmp"));
    assert!(tmp.is_empty(), "temporary files left after running out of space: {tmp:?}");
}

/// Minor: an empty candidates.txt imports with a warning naming the file.
#[test]
fn empty_candidates_file_is_warned_about() {
    let original = common::tiny_dataset();
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let d = dir.path().join("nocands");
    linked_copy(original, &d);
    replace(&d.join("candidates.txt"), b"# no candidates\n");
    let out = stage("rp-import", Path::new(CONFIG), &dir.path().join("cache"), &["--dataset", &s(&d)]);
    out.assert_ok();
    let warn =
        out.stderr.lines().find(|l| l.contains("warning")).unwrap_or_else(|| panic!("no warning: {}", out.stderr));
    assert!(warn.contains("candidates.txt") && warn.contains("no candidates"), "{warn}");
}

/// Mutation harness of the dataset readers (issue 14), run on demand:
/// `cargo test --release --test bad_input -- --ignored dataset_readers_survive_mutations`
/// (`RP_MUTATIONS` = executions per reader, default 20 000). Mutates real files — the tiny
/// dataset's `.npy`, `dataset.json` and `candidates.txt`, and the InLoc `.mat` fixtures read by
/// rp-inloc — with bit flips, byte overwrites, truncations, insertions and deletions, and checks
/// that no reader panics or hangs and that a mutated v7 `.mat` (the one format here with a
/// checksum) either fails or reads the original values.
#[test]
#[ignore]
fn dataset_readers_survive_mutations() {
    use rand::{Rng, SeedableRng};
    let per: usize = std::env::var("RP_MUTATIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000);
    let ds = common::tiny_dataset();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("dataset.json")).unwrap()).unwrap();
    let npy = std::fs::read(ds.join(manifest["db_images"][0]["xyz"].as_str().unwrap())).unwrap();
    let json = std::fs::read(ds.join("dataset.json")).unwrap();
    let cands = std::fs::read(ds.join("candidates.txt")).unwrap();
    let names = |k: &str| -> Vec<String> {
        manifest[k].as_array().unwrap().iter().map(|x| x["name"].as_str().unwrap().to_string()).collect()
    };
    let (qn, dn) = (names("queries"), names("db_images"));
    let queries: std::collections::BTreeSet<&str> = qn.iter().map(String::as_str).collect();
    let dbs: std::collections::BTreeSet<&str> = dn.iter().map(String::as_str).collect();
    let fixtures = Path::new(common::ROOT).join("crates/mat/tests/fixtures");
    let cutout = std::fs::read(fixtures.join("cutout_v7.mat")).unwrap();
    let ptx = std::fs::read(fixtures.join("ptx_v7.mat")).unwrap();
    let dir = tempfile::tempdir_in("/dev/shm").or_else(|_| tempfile::tempdir()).unwrap();

    fn mutate(b: &[u8], rng: &mut rand::rngs::StdRng) -> Vec<u8> {
        let mut m = b.to_vec();
        let n = m.len();
        let p = if rng.random_bool(0.5) { n - 1 - rng.random_range(0..n.min(64)) } else { rng.random_range(0..n) };
        match rng.random_range(0..5) {
            0 => m[p] ^= 1 << rng.random_range(0..8),
            1 => m[p] = rng.random(),
            2 => m.truncate(rng.random_range(0..n)),
            3 => m.insert(p, rng.random()),
            _ => {
                m.remove(p);
            }
        }
        m
    }
    let cutout_digest = |path: &Path| -> Option<String> {
        let c = rp_inloc::cutout::read_cutout_mat(path, true).ok()?;
        let bits: Vec<u32> = c.xyz.data.iter().map(|v| v.to_bits()).collect();
        Some(format!("{bits:?} {:?} {}", c.rgb.map(|g| g.data), c.k.is_some()))
    };
    let ptx_digest = |path: &Path| -> Option<String> {
        let Ok(s) = std::panic::catch_unwind(|| rp_inloc::read_ptx(path, "A", None)) else {
            return Some("PANIC".into());
        };
        let s = s.ok()?;
        let bits: Vec<u32> = s.xyz.data.iter().map(|v| v.to_bits()).collect();
        Some(format!("{bits:?} {:?}", s.rgb.data))
    };
    let cpath = dir.path().join("c.jpg.mat");
    let ppath = dir.path().join("p.ptx.mat");
    std::fs::write(&cpath, &cutout).unwrap();
    std::fs::write(&ppath, &ptx).unwrap();
    let (c0, p0) = (cutout_digest(&cpath), ptx_digest(&ppath));
    // A cut-out truncated exactly at the end of a top-level element is a valid file without
    // the later variables (the format has no count of them): an optional variable genuinely
    // absent, not damage a reader could see.
    let boundaries: Vec<usize> = {
        let (mut at, mut out) = (128usize, Vec::new());
        while at + 8 <= cutout.len() {
            out.push(at); // a compressed (v7) element is not padded
            at += 8 + u32::from_le_bytes(cutout[at + 4..at + 8].try_into().unwrap()) as usize;
        }
        out
    };
    let mut valid_prefixes = 0usize;
    let mut rng = rand::rngs::StdRng::seed_from_u64(14);
    let t0 = std::time::Instant::now();
    let (mut execs, mut findings, mut slowest) = (0usize, Vec::new(), std::time::Duration::ZERO);
    for i in 0..per {
        let t = std::time::Instant::now();
        let m = mutate(&npy, &mut rng);
        let _ = rp_dataset::npy::decode_f32(&m);
        let m = mutate(&cands, &mut rng);
        let _ = rp_dataset::reader::parse_candidates(
            Path::new("candidates.txt"),
            &String::from_utf8_lossy(&m),
            &queries,
            &dbs,
        );
        if i % 20 == 0 {
            let m = mutate(&json, &mut rng);
            let _ = serde_json::from_slice::<rp_dataset::Manifest>(&m);
            execs += 1;
        }
        let m = mutate(&cutout, &mut rng);
        std::fs::write(&cpath, &m).unwrap();
        let c = cutout_digest(&cpath);
        if boundaries.contains(&m.len()) && cutout.starts_with(&m) {
            valid_prefixes += 1;
        } else if c.is_some() && c0.is_some() && c != c0 {
            findings.push(format!("cutout mutant {i} read other values"));
        }
        std::fs::write(&ppath, mutate(&ptx, &mut rng)).unwrap();
        let p = ptx_digest(&ppath);
        if p.as_deref() == Some("PANIC") {
            findings.push(format!("ptx mutant {i} panicked"));
        } else if p.is_some() && p0.is_some() && p != p0 {
            findings.push(format!("ptx mutant {i} read other values"));
        }
        execs += 4;
        slowest = slowest.max(t.elapsed());
    }
    let count = |what: &str| findings.iter().filter(|f| f.starts_with(what)).count();
    eprintln!(
        "dataset readers: {execs} executions in {:.1} s, slowest iteration {:.1} ms, findings {} (ptx {}, of them panics {}, cutout {}), cut-outs cut at an element boundary (valid, not counted) {valid_prefixes}, first: {:?}",
        t0.elapsed().as_secs_f64(),
        slowest.as_secs_f64() * 1000.0,
        findings.len(),
        count("ptx"),
        findings.iter().filter(|f| f.ends_with("panicked")).count(),
        count("cutout"),
        &findings[..findings.len().min(10)]
    );
    assert!(findings.is_empty(), "{} mutants read other values without an error", findings.len());
}
