//! Crash safety: `rp-selftest` killed with SIGKILL at random moments never leaves the store
//! inconsistent, the next run marks the dead runs interrupted, and a rerun to completion gives
//! exactly what an uninterrupted run gives, reusing everything already committed.

mod common;

use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rp_store::records::ScoreRow;
use rp_store::{Store, StoreOptions};

const ITEMS: usize = 400;
const FLOATS: &str = "20000";
const STAGE: &str = "selftest";

fn selftest_args(cache: &Path) -> Vec<String> {
    vec![
        "--cache".into(),
        cache.display().to_string(),
        "--items".into(),
        ITEMS.to_string(),
        "--floats".into(),
        FLOATS.into(),
    ]
}

/// What a finished cache holds for every item: fingerprint, blob hash of `values`, score rows.
type Results = BTreeMap<String, (String, String, Vec<ScoreRow>)>;

fn results(store: &Store) -> Results {
    let mut out = BTreeMap::new();
    for h in store.heads(STAGE).unwrap() {
        let arts = store.artifacts(&h.fingerprint).unwrap();
        let values = arts.iter().find(|a| a.name == "values").expect("values artifact");
        let rows = store.records_of::<ScoreRow>(&h.fingerprint).unwrap();
        out.insert(h.item.clone(), (h.fingerprint.clone(), values.blob.clone(), rows));
    }
    out
}

/// Everything a killed process may leave: checks the index, every blob file and every item row.
/// Returns the number of committed items (heads).
fn check_store(cache: &Path, context: &str) -> usize {
    if !cache.join(rp_store::INDEX_FILE).exists() {
        // Killed before the store was created: nothing may be half there.
        assert!(!cache.join("blobs").exists() || common::list_files(&cache.join("blobs")).is_empty(), "{context}");
        return 0;
    }
    let store = Store::open(cache, &StoreOptions::default()).unwrap_or_else(|e| panic!("{context}: cannot open: {e}"));
    let problems = store.check_consistency().unwrap();
    assert!(problems.is_empty(), "{context}: store inconsistent: {problems:#?}");
    // No half-written blob visible: every file among the blobs reads and verifies.
    let blobs = cache.join("blobs");
    if let Ok(dirs) = std::fs::read_dir(&blobs) {
        for d in dirs.flatten() {
            let prefix = d.file_name().to_string_lossy().to_string();
            for f in std::fs::read_dir(d.path()).unwrap().flatten() {
                let hash = format!("{prefix}{}", f.file_name().to_string_lossy());
                if let Err(e) = rp_store::blob::read_blob(&f.path(), &hash) {
                    panic!("{context}: visible blob {} does not verify: {e}", f.path().display());
                }
            }
        }
    }
    // Every item row is complete: its artifact and its record.
    let items = store.items_of_stage(STAGE).unwrap();
    for it in &items {
        assert_eq!(it.status, "ok", "{context}: item {}", it.item);
        let arts = store.artifacts(&it.fingerprint).unwrap();
        assert_eq!(
            arts.iter().map(|a| a.name.as_str()).collect::<Vec<_>>(),
            ["values"],
            "{context}: artifacts of {}",
            it.item
        );
        assert_eq!(arts[0].shape, vec![20000], "{context}: shape of {}", it.item);
        store.get_blob(&arts[0].blob).unwrap_or_else(|e| panic!("{context}: blob of {}: {e}", it.item));
        let rows = store.records_of::<ScoreRow>(&it.fingerprint).unwrap();
        assert_eq!(rows.len(), 1, "{context}: score rows of {}", it.item);
        assert_eq!(rows[0].query, it.item, "{context}");
    }
    let heads = store.heads(STAGE).unwrap();
    assert!(
        heads.len() <= ITEMS && heads.len() == items.len(),
        "{context}: {} heads, {} items",
        heads.len(),
        items.len()
    );
    heads.len()
}

/// Ids of runs still marked running.
fn running_runs(cache: &Path) -> Vec<i64> {
    if !cache.join(rp_store::INDEX_FILE).exists() {
        return Vec::new();
    }
    let store = Store::open(cache, &StoreOptions::default()).unwrap();
    store.runs(None, 10_000).unwrap().into_iter().filter(|r| r.status == "running").map(|r| r.id).collect()
}

fn assert_interrupted(cache: &Path, ids: &[i64], context: &str) {
    let store = Store::open(cache, &StoreOptions::default()).unwrap();
    for id in ids {
        let r = store.run(*id).unwrap().expect("run row");
        assert_eq!(r.status, "interrupted", "{context}: run #{id} of a killed process");
        assert!(r.finished_at.is_some(), "{context}: run #{id} has no finish time");
    }
}

#[test]
fn sigkill_at_random_moments_never_corrupts_and_resume_matches_uninterrupted_run() {
    // The reference: an uninterrupted run in a fresh cache, timed.
    let reference = tempfile::tempdir().unwrap();
    let ref_cache = reference.path().join("cache");
    let t0 = Instant::now();
    let out = common::run("rp-selftest", &selftest_args(&ref_cache));
    let full = t0.elapsed();
    out.assert_ok();
    let s = common::summary(&out.stderr, STAGE);
    assert_eq!((s.items, s.computed, s.cached), (ITEMS, ITEMS, 0), "{}", out.stderr);
    assert_eq!(check_store(&ref_cache, "reference"), ITEMS);
    let expected = results(&Store::open(&ref_cache, &StoreOptions::default()).unwrap());
    assert_eq!(expected.len(), ITEMS);

    let mut rng = rand::rngs::StdRng::seed_from_u64(0x5EED_2019);
    let work = tempfile::tempdir().unwrap();
    let mut effective_kills = 0;
    let mut interrupted_seen = 0;
    let mut round = 0;
    let mut attempts = 0;
    while effective_kills < 24 {
        attempts += 1;
        assert!(attempts < 200, "could not kill a running rp-selftest 24 times in 200 attempts");
        // A few caches, each killed repeatedly (each kill resumes the previous one).
        let cache = work.path().join(format!("cache{round}"));
        let committed = check_store(&cache, "before start");
        if committed > ITEMS - 40 || effective_kills >= 6 * (round + 1) {
            round += 1;
            continue;
        }
        let stale = running_runs(&cache);
        // The delay spans from a few ms to the whole (remaining) run: uniform in log time, so
        // the start-up (store opening, first commits) is hit as often as the middle.
        let remaining = full.mul_f64((ITEMS - committed) as f64 / ITEMS as f64).max(Duration::from_millis(20));
        let lo = 2f64.ln();
        let hi = (remaining.as_secs_f64() * 1000.0).ln();
        let delay = Duration::from_secs_f64(rng.random_range(lo..hi).exp() / 1000.0);
        let mut child = common::command("rp-selftest")
            .args(selftest_args(&cache))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(delay);
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL on Unix
        }
        // Reaped before the checks: a zombie's pid still looks alive to the store.
        let status = child.wait().unwrap();
        let context = format!("round {round}, kill after {delay:?} (committed before: {committed})");
        if status.signal() == Some(9) {
            effective_kills += 1;
        } else {
            assert!(status.success(), "{context}: rp-selftest failed on its own: {status:?}");
        }
        let now = check_store(&cache, &context);
        assert!(now >= committed, "{context}: committed items went from {committed} to {now}");
        if !stale.is_empty() {
            // The killed run's begin_run marked older dead runs interrupted — if it got that far;
            // if it did not, the next run will, which the final check covers.
            let still = running_runs(&cache);
            let marked: Vec<i64> = stale.iter().copied().filter(|id| !still.contains(id)).collect();
            assert_interrupted(&cache, &marked, &context);
            interrupted_seen += marked.len();
        }
    }
    assert!(round >= 2, "every kill landed in {} cache(s)", round + 1);

    // Rerun every cache to completion: identical to the reference, committed items reused.
    for r in 0..=round {
        let cache = work.path().join(format!("cache{r}"));
        let committed = check_store(&cache, "before the final rerun");
        let stale = running_runs(&cache);
        let out = common::run("rp-selftest", &selftest_args(&cache));
        out.assert_ok();
        let s = common::summary(&out.stderr, STAGE);
        assert_eq!(s.items, ITEMS, "{}", out.stderr);
        assert_eq!(s.cached, committed, "cache{r}: the rerun must reuse the committed items: {}", out.stderr);
        assert_eq!(s.computed, ITEMS - committed, "cache{r}: {}", out.stderr);
        assert_eq!(check_store(&cache, "after the final rerun"), ITEMS);
        assert_interrupted(&cache, &stale, &format!("cache{r}, final rerun"));
        interrupted_seen += stale.len();
        assert!(running_runs(&cache).is_empty(), "cache{r}: runs still marked running");
        let got = results(&Store::open(&cache, &StoreOptions::default()).unwrap());
        assert_eq!(got.len(), expected.len());
        for (key, want) in &expected {
            assert_eq!(got.get(key), Some(want), "cache{r}: item {key} differs from the uninterrupted run");
        }
        // And a run after that computes nothing.
        let again = common::run("rp-selftest", &selftest_args(&cache));
        again.assert_ok();
        let s = common::summary(&again.stderr, STAGE);
        assert_eq!((s.computed, s.cached), (0, ITEMS), "{}", again.stderr);
    }
    assert!(interrupted_seen > 0, "no killed run was ever left running to be marked interrupted");
}
