//! Two processes writing to one store at once: both finish, neither sees "database is locked",
//! and every item and record of both is there.

mod common;

use std::path::Path;
use std::process::{Child, Stdio};

use rp_store::records::ScoreRow;
use rp_store::{Store, StoreOptions};

const ITEMS: usize = 600;

fn spawn(cache: &Path, stage: &str, items: usize, floats: usize) -> Child {
    common::command("rp-selftest")
        .args(["--cache", &cache.display().to_string(), "--stage", stage])
        .args(["--items", &items.to_string(), "--floats", &floats.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(child: Child, what: &str) -> common::Out {
    let o = child.wait_with_output().unwrap();
    common::Out {
        what: what.to_string(),
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).to_string(),
        stderr: String::from_utf8_lossy(&o.stderr).to_string(),
    }
}

/// Heads and score rows (through the heads, and in the current_scores view) of a stage.
fn counts(store: &Store, stage: &str) -> (usize, usize, usize) {
    let heads = store.heads(stage).unwrap().len();
    let rows = store.current_records::<ScoreRow>(stage).unwrap().len();
    let (_, view) = store
        .query_strings(&format!(
            "SELECT COUNT(*) FROM current_scores WHERE fingerprint IN (SELECT fingerprint FROM heads WHERE stage = '{stage}')"
        ))
        .unwrap();
    (heads, rows, view[0][0].parse().unwrap())
}

fn assert_clean(out: &common::Out) {
    out.assert_ok();
    assert!(!out.stderr.to_lowercase().contains("locked"), "{}: {}", out.what, out.stderr);
}

#[test]
fn two_stages_written_at_once_by_two_processes() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    // The store exists before both start (creating it concurrently is tested separately).
    drop(Store::open(&cache, &StoreOptions::default()).unwrap());
    // Small items: commits are as frequent as they get, so the writers contend all the time.
    let a = spawn(&cache, "alpha", ITEMS, 2000);
    let b = spawn(&cache, "beta", ITEMS, 2000);
    let (a, b) = (finish(a, "alpha"), finish(b, "beta"));
    for (out, stage) in [(&a, "alpha"), (&b, "beta")] {
        assert_clean(out);
        let s = common::summary(&out.stderr, stage);
        assert_eq!((s.items, s.computed, s.cached), (ITEMS, ITEMS, 0), "{}", out.stderr);
    }
    let store = Store::open(&cache, &StoreOptions::default()).unwrap();
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
    for stage in ["alpha", "beta"] {
        assert_eq!(counts(&store, stage), (ITEMS, ITEMS, ITEMS), "stage {stage}");
        assert_eq!(store.items_of_stage(stage).unwrap().len(), ITEMS);
        let runs = store.runs(Some(stage), 10).unwrap();
        assert_eq!(runs.len(), 1);
        assert_eq!((runs[0].status.as_str(), runs[0].items_computed), ("ok", ITEMS as i64));
    }
    // Both processes overlapped (otherwise this tested nothing): each started before the other
    // finished.
    let runs = store.runs(None, 10).unwrap();
    let (r1, r2) = (&runs[0], &runs[1]);
    assert!(
        r1.started_at < r2.finished_at.clone().unwrap() && r2.started_at < r1.finished_at.clone().unwrap(),
        "the two runs did not overlap: {r1:?} {r2:?}"
    );
}

#[test]
fn the_same_stage_written_at_once_by_two_processes() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    drop(Store::open(&cache, &StoreOptions::default()).unwrap());
    let a = spawn(&cache, "same", 400, 2000);
    let b = spawn(&cache, "same", 400, 2000);
    let (a, b) = (finish(a, "first"), finish(b, "second"));
    for out in [&a, &b] {
        assert_clean(out);
        let s = common::summary(&out.stderr, "same");
        assert_eq!(s.items, 400, "{}", out.stderr);
        assert_eq!(s.computed + s.cached, 400, "{}", out.stderr);
    }
    let store = Store::open(&cache, &StoreOptions::default()).unwrap();
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
    // One item per key however many processes computed it, and one record per item.
    assert_eq!(counts(&store, "same"), (400, 400, 400));
    assert_eq!(store.items_of_stage("same").unwrap().len(), 400);
}

/// Bug: `Store::open` on a folder with no index yet races another process creating it: one of
/// them fails at once with "database is locked" (about 1 trial in 15 with three writers).
#[test]
fn processes_creating_the_store_at_once() {
    for trial in 0..30 {
        let dir = tempfile::tempdir().unwrap();
        let cache = dir.path().join("cache");
        let children: Vec<(String, Child)> =
            ["a", "b", "c"].iter().map(|s| (s.to_string(), spawn(&cache, s, 200, 2000))).collect();
        let outs: Vec<(String, common::Out)> =
            children.into_iter().map(|(s, c)| (s.clone(), finish(c, &format!("trial {trial} stage {s}")))).collect();
        for (_, out) in &outs {
            assert_clean(out);
        }
        let store = Store::open(&cache, &StoreOptions::default()).unwrap();
        for (s, _) in &outs {
            assert_eq!(counts(&store, s), (200, 200, 200), "trial {trial} stage {s}");
        }
    }
}

/// Defect 1 of issue 14: `rp-inspect gc` while a stage runs deleted blobs the stage had just
/// written and not yet committed (`blob … was not written`, then missing blobs). gc now runs under
/// the write lock and keeps unreferenced blobs younger than the oldest live run; a commit re-checks
/// its blobs inside its transaction and the runner rewrites any that vanished.
#[test]
fn gc_while_a_stage_runs_deletes_nothing_it_needs() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    drop(Store::open(&cache, &StoreOptions::default()).unwrap());
    let writer = spawn(&cache, "busy", 400, 2000);
    let mut gcs = 0;
    let mut removed_any = false;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let mut writer = Some(writer);
    loop {
        let done = writer.as_mut().unwrap().try_wait().unwrap().is_some();
        let out = common::run("rp-inspect", &["--cache", &cache.display().to_string(), "gc", "--items"]);
        out.assert_ok();
        removed_any |= !out.stdout.contains(" 0 blobs");
        gcs += 1;
        if done || std::time::Instant::now() > deadline {
            break;
        }
    }
    let out = finish(writer.take().unwrap(), "busy");
    assert_clean(&out);
    assert!(gcs >= 3, "gc ran only {gcs} times while the stage ran");
    let _ = removed_any;
    let store = Store::open(&cache, &StoreOptions::default()).unwrap();
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
    assert_eq!(counts(&store, "busy"), (400, 400, 400));
    for h in store.heads("busy").unwrap() {
        store.verify_item(&h.fingerprint).unwrap();
    }
    // After the stage, gc still finds nothing to remove that an item needs.
    let out = common::run("rp-inspect", &["--cache", &cache.display().to_string(), "gc", "--items"]);
    out.assert_ok();
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
}
