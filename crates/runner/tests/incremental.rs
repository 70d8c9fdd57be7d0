//! The runner's caching contract on a chain of test stages A → B → C: changing B's config
//! recomputes B and C and not A; changing nothing recomputes nothing; a corrupt cached blob is
//! detected and its item recomputed; a killed run's committed items are reused.

use rp_runner::{Outcome, Output, PlanStatus, RunOptions, StageSpec, WorkItem, check_upstream, plan, run};
use rp_store::records::ScoreRow;
use rp_store::{Array, Store, StoreOptions};
use serde::Serialize;

#[derive(Serialize, Clone)]
struct Cfg {
    gain: f64,
}

const N: usize = 6;

fn opts() -> RunOptions {
    RunOptions { threads: Some(2), progress: false, shard: None }
}

fn stage_a(store: &Store, cfg: &Cfg) -> rp_runner::RunReport {
    let spec = StageSpec::new("a", 1, cfg).unwrap();
    let items: Vec<WorkItem<usize>> = (0..N).map(|i| WorkItem::new(format!("i{i}"), i)).collect();
    run(store, &spec, &items, &opts(), |&i, _| {
        let a = Array::new(vec![4], vec![i as f32 * cfg.gain as f32; 4]).unwrap();
        Ok(Outcome::Done(Output::new().array("v", &a)))
    })
    .unwrap()
}

fn stage_chained(store: &Store, name: &str, upstream: &str, cfg: &Cfg) -> rp_runner::RunReport {
    let spec = StageSpec::new(name, 1, cfg).unwrap();
    let items: Vec<WorkItem<usize>> =
        (0..N).map(|i| WorkItem::new(format!("i{i}"), i).input(upstream, format!("i{i}"))).collect();
    run(store, &spec, &items, &opts(), |&i, ctx| {
        let v: Array<f32> = ctx.load(upstream, &format!("i{i}"), "v")?;
        let out = Array::new(vec![4], v.data.iter().map(|x| x + cfg.gain as f32).collect()).unwrap();
        let row = ScoreRow {
            query: format!("i{i}"),
            rank: 0,
            db_image: "d".into(),
            method: name.into(),
            mode: "single".into(),
            value: Some(out.data[0] as f64),
            valid_fraction: 1.0,
        };
        Ok(Outcome::Done(Output::new().array("v", &out).record(row)))
    })
    .unwrap()
}

fn all(store: &Store, b: &Cfg) -> [rp_runner::RunReport; 3] {
    let a = stage_a(store, &Cfg { gain: 2.0 });
    let rb = stage_chained(store, "b", "a", b);
    let rc = stage_chained(store, "c", "b", &Cfg { gain: 1.0 });
    [a, rb, rc]
}

#[test]
fn changing_b_recomputes_b_and_c_only() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    let first = all(&store, &Cfg { gain: 0.5 });
    assert!(first.iter().all(|r| r.counts.computed == N && r.counts.cached == 0));
    assert!(first[0].reasons.contains_key("new item"));

    let again = all(&store, &Cfg { gain: 0.5 });
    for r in &again {
        assert_eq!((r.counts.computed, r.counts.cached), (0, N), "{}", r.summary());
    }

    let changed = all(&store, &Cfg { gain: 0.75 });
    assert_eq!(changed[0].counts.computed, 0, "{}", changed[0].summary());
    assert_eq!(changed[1].counts.computed, N, "{}", changed[1].summary());
    assert_eq!(changed[2].counts.computed, N, "{}", changed[2].summary());
    assert!(
        changed[1].reasons.keys().any(|k| k.contains("config changed: gain: 0.5 → 0.75")),
        "{:?}",
        changed[1].reasons
    );
    assert!(changed[2].reasons.keys().any(|k| k.contains("input changed: b")), "{:?}", changed[2].reasons);
    let c_rows = store.current_records::<ScoreRow>("c").unwrap();
    assert_eq!(c_rows.len(), N);
    assert_eq!(c_rows[1].value, Some(2.0 + 0.75 + 1.0));

    // Going back to the old config reuses the stored items instead of computing them again.
    let back = all(&store, &Cfg { gain: 0.5 });
    assert_eq!(back[1].counts.computed, 0);
    assert_eq!(back[2].counts.computed, 0);
    assert!(back[1].reasons.contains_key("reused from an earlier run"));
    assert_eq!(store.current_records::<ScoreRow>("c").unwrap()[1].value, Some(2.0 + 0.5 + 1.0));
}

#[test]
fn plan_and_upstream_check_say_why() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    all(&store, &Cfg { gain: 0.5 });
    let spec_b = StageSpec::new("b", 1, &Cfg { gain: 0.9 }).unwrap();
    let items: Vec<WorkItem<()>> =
        (0..N).map(|i| WorkItem::new(format!("i{i}"), ()).input("a", format!("i{i}"))).collect();
    let p = plan(&store, &spec_b, &items).unwrap();
    assert!(p.iter().all(|e| matches!(&e.status, PlanStatus::Compute(w) if w.contains("gain: 0.5 → 0.9"))), "{p:?}");
    let err = check_upstream(&store, &spec_b, "c").unwrap_err();
    assert!(err.to_string().contains("stage b is out of date") && err.to_string().contains("gain"), "{err}");
    let same_b = StageSpec::new("b", 1, &Cfg { gain: 0.5 }).unwrap();
    check_upstream(&store, &same_b, "c").unwrap();
    assert!(plan(&store, &same_b, &items).unwrap().iter().all(|e| e.status == PlanStatus::Fresh));
}

/// Issue 13, item 4: a stage that ran with no items has run (the runs table says so); one that
/// never ran, or ran with no items under another config, is out of date.
#[test]
fn a_stage_that_ran_with_no_items_counts_as_run() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    let spec = StageSpec::new("empty", 1, &Cfg { gain: 1.0 }).unwrap();
    let err = check_upstream(&store, &spec, "down").unwrap_err();
    assert!(err.to_string().contains("it has never run"), "{err}");
    let none: Vec<WorkItem<()>> = Vec::new();
    let r = run(&store, &spec, &none, &opts(), |_, _| unreachable!("no items")).unwrap();
    assert_eq!(r.counts.total, 0);
    assert!(store.heads("empty").unwrap().is_empty());
    check_upstream(&store, &spec, "down").unwrap();
    let other = StageSpec::new("empty", 1, &Cfg { gain: 2.0 }).unwrap();
    let err = check_upstream(&store, &other, "down").unwrap_err();
    assert!(err.to_string().contains("config changed: gain: 1.0 → 2.0"), "{err}");
    let newer = StageSpec::new("empty", 2, &Cfg { gain: 1.0 }).unwrap();
    let err = check_upstream(&store, &newer, "down").unwrap_err();
    assert!(err.to_string().contains("code version changed 1 → 2"), "{err}");
    // A failed run does not count: the last successful one decides.
    let failing = vec![WorkItem::new("x", ())];
    assert!(run(&store, &other, &failing, &opts(), |_, _| anyhow::bail!("boom")).is_err());
    check_upstream(&store, &spec, "down").unwrap();
}

#[test]
fn missing_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    let spec = StageSpec::new("b", 1, &Cfg { gain: 1.0 }).unwrap();
    let items = vec![WorkItem::new("i0", ()).input("a", "i0")];
    let err = run(&store, &spec, &items, &opts(), |_, _| Ok(Outcome::Done(Output::new()))).unwrap_err();
    assert!(err.to_string().contains("run stage a first"), "{err}");
}

#[test]
fn corrupt_cached_blob_is_recomputed() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    stage_a(&store, &Cfg { gain: 2.0 });
    let head = store.head("a", "i3").unwrap().unwrap();
    let art = &store.artifacts(&head.fingerprint).unwrap()[0];
    let path = store.blob_path(&art.blob);
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n - 2] ^= 0xff;
    std::fs::write(&path, bytes).unwrap();
    let report = stage_a(&store, &Cfg { gain: 2.0 });
    assert_eq!(report.counts.computed, 1, "{}", report.summary());
    let why = report.reasons.keys().find(|k| k.contains("corrupt")).expect("reason names the corruption");
    assert!(why.contains("'v'") && why.contains(&path.display().to_string()), "{why}");
    let v: Array<f32> = store.load_head("a", "i3", "v").unwrap();
    assert_eq!(v.data, vec![6.0; 4]);
}

#[test]
fn failing_item_fails_the_run_and_keeps_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    let spec = StageSpec::new("a", 1, &Cfg { gain: 1.0 }).unwrap();
    let items: Vec<WorkItem<usize>> = (0..N).map(|i| WorkItem::new(format!("i{i}"), i)).collect();
    let err = run(&store, &spec, &items, &RunOptions { threads: Some(1), progress: false, shard: None }, |&i, _| {
        anyhow::ensure!(i != 4, "bad input in item {i}");
        Ok(Outcome::Done(Output::new().array("v", &Array::new(vec![1], vec![i as u8]).unwrap())))
    })
    .unwrap_err();
    assert!(err.to_string().contains("item 'i4' failed: bad input in item 4"), "{err}");
    let runs = store.runs(Some("a"), 1).unwrap();
    assert_eq!(runs[0].status, "failed");
    // Items before the failure were committed and are reused next time.
    let report = stage_a(&store, &Cfg { gain: 1.0 });
    assert!(report.counts.cached >= 1, "{}", report.summary());
}

#[test]
fn skips_are_recorded_and_cached() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    let spec = StageSpec::new("a", 1, &Cfg { gain: 1.0 }).unwrap();
    let items: Vec<WorkItem<usize>> = (0..3).map(|i| WorkItem::new(format!("i{i}"), i)).collect();
    let f = |&i: &usize, _: &rp_runner::ItemCtx<'_>| {
        Ok(if i == 1 { Outcome::Skip("pose is NaN".into()) } else { Outcome::Done(Output::new()) })
    };
    let r1 = run(&store, &spec, &items, &opts(), f).unwrap();
    assert_eq!((r1.counts.computed, r1.counts.skipped), (2, 1));
    assert_eq!(r1.skipped, vec![("i1".to_string(), "pose is NaN".to_string())]);
    let r2 = run(&store, &spec, &items, &opts(), f).unwrap();
    assert_eq!((r2.counts.computed, r2.counts.cached, r2.counts.skipped), (0, 2, 1));
}
