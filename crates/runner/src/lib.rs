//! The stage runner. Given a stage (name, code version, config section) and its work items, it
//! fingerprints each item from the stage and the heads of the items it reads, reuses items whose
//! fingerprint is stored (after verifying their blobs), computes the rest in parallel with rayon,
//! commits each item atomically as soon as it is done, and records why each item was (re)computed.
//! A killed run resumes where it stopped: committed items are reused, the rest recomputed.

mod output;

use std::collections::{BTreeMap, BTreeSet};
use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use rp_store::{FingerprintBuilder, ItemCommit, ItemStatus, RunCounts, Store, StoreError};
use serde::Serialize;

pub use output::{Outcome, Output, grid_from_array};
pub use rp_store::Shard;

/// Identity of a stage as far as caching is concerned.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StageSpec {
    pub name: String,
    /// Bumped whenever the stage's code changes what it writes.
    pub code_version: u32,
    /// The stage's config section in canonical JSON.
    pub config_json: String,
    pub config_hash: String,
}

impl StageSpec {
    pub fn new<C: Serialize>(name: &str, code_version: u32, config: &C) -> Result<StageSpec, RunError> {
        let config_json =
            rp_store::canonical_json(config).map_err(|e| RunError::Config(format!("stage {name}: {e}")))?;
        let config_hash = rp_store::config_hash(&config_json);
        Ok(StageSpec { name: name.to_string(), code_version, config_json, config_hash })
    }
}

/// An upstream item an item reads.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct InputRef {
    pub stage: String,
    pub item: String,
}

impl InputRef {
    pub fn new(stage: &str, item: impl Into<String>) -> Self {
        InputRef { stage: stage.to_string(), item: item.into() }
    }
}

/// One unit of work of a stage.
#[derive(Clone, Debug)]
pub struct WorkItem<T> {
    /// Unique key within the stage (a scan name, `query/rank`, …).
    pub key: String,
    pub inputs: Vec<InputRef>,
    /// Inputs from outside the store (e.g. source file contents' hashes), `(label, bytes)`.
    pub extra: Vec<(String, Vec<u8>)>,
    /// Items of one group go to the same shard of a sharded run (e.g. a scan's renders, so one
    /// shard prepares each scan once); `None`: the item is a group of its own.
    pub group: Option<String>,
    /// Expected cost, relative to the stage's other items, for balancing shards (default 1).
    pub cost: f64,
    pub payload: T,
}

impl<T> WorkItem<T> {
    pub fn new(key: impl Into<String>, payload: T) -> Self {
        WorkItem { key: key.into(), inputs: Vec::new(), extra: Vec::new(), group: None, cost: 1.0, payload }
    }

    /// Puts the item in a shard group (see [`WorkItem::group`]).
    pub fn group(mut self, group: impl Into<String>) -> Self {
        self.group = Some(group.into());
        self
    }

    /// Sets the item's expected cost (see [`WorkItem::cost`]).
    pub fn cost(mut self, cost: f64) -> Self {
        self.cost = cost;
        self
    }

    pub fn input(mut self, stage: &str, item: impl Into<String>) -> Self {
        self.inputs.push(InputRef::new(stage, item));
        self
    }

    pub fn extra(mut self, label: &str, bytes: impl Into<Vec<u8>>) -> Self {
        self.extra.push((label.to_string(), bytes.into()));
        self
    }
}

/// What the compute function sees of the store: its inputs, resolved to the fingerprints the
/// item's own fingerprint was computed from.
pub struct ItemCtx<'a> {
    pub store: &'a Store,
    pub key: &'a str,
    inputs: &'a [(InputRef, String)],
}

impl ItemCtx<'_> {
    /// Fingerprint of a declared input.
    pub fn input_fingerprint(&self, stage: &str, item: &str) -> anyhow::Result<&str> {
        self.inputs
            .iter()
            .find(|(r, _)| r.stage == stage && r.item == item)
            .map(|(_, f)| f.as_str())
            .ok_or_else(|| anyhow::anyhow!("item '{}' did not declare input {stage}/{item}", self.key))
    }

    /// Loads an artifact of a declared input.
    pub fn load<T: rp_store::Element>(
        &self,
        stage: &str,
        item: &str,
        name: &str,
    ) -> anyhow::Result<rp_store::Array<T>> {
        let fp = self.input_fingerprint(stage, item)?;
        Ok(self.store.load::<T>(fp, name)?)
    }

    /// Loads an artifact of a declared input as stored (any element type).
    pub fn load_raw(&self, stage: &str, item: &str, name: &str) -> anyhow::Result<rp_store::RawArray> {
        let fp = self.input_fingerprint(stage, item)?;
        Ok(self.store.load_raw(fp, name)?)
    }

    /// Typed records of a declared input.
    pub fn records<R: rp_store::Record>(&self, stage: &str, item: &str) -> anyhow::Result<Vec<R>> {
        let fp = self.input_fingerprint(stage, item)?;
        Ok(self.store.records_of::<R>(fp)?)
    }
}

/// How a run behaves.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Worker threads; `None` = rayon's default (all cores or `RAYON_NUM_THREADS`).
    pub threads: Option<usize>,
    /// Draw a progress bar (only ever on a terminal).
    pub progress: bool,
    /// Compute only this shard's share of the items (the store must be a shard store).
    pub shard: Option<Shard>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { threads: None, progress: true, shard: None }
    }
}

/// The keys of the items of `shard`: items grouped by [`WorkItem::group`], groups weighted by
/// the sum of their items' costs and assigned by [`Shard::assign`].
pub fn shard_share<T>(items: &[WorkItem<T>], shard: Shard) -> BTreeSet<&str> {
    let mut groups: BTreeMap<&str, f64> = BTreeMap::new();
    for i in items {
        *groups.entry(i.group.as_deref().unwrap_or(&i.key)).or_default() += i.cost;
    }
    let list: Vec<(&str, f64)> = groups.into_iter().collect();
    let mine = shard.assign(&list);
    items.iter().filter(|i| mine.contains(i.group.as_deref().unwrap_or(&i.key))).map(|i| i.key.as_str()).collect()
}

/// Why a stage could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Config(String),
    #[error(
        "stage {stage}: input {input_stage}/{input_item} of item '{item}' is not in the store; run stage {input_stage} first"
    )]
    MissingInput { stage: String, item: String, input_stage: String, input_item: String },
    #[error("stage {stage} is out of date ({why}); run it before {downstream}")]
    StaleUpstream { stage: String, downstream: String, why: String },
    #[error("stage {stage}: duplicate item key '{key}'")]
    DuplicateKey { stage: String, key: String },
    #[error("stage {stage}: item '{item}' failed: {error:#}")]
    Item { stage: String, item: String, error: anyhow::Error },
    #[error("stage {stage}: could not start worker threads: {0}", stage = .1)]
    Threads(rayon::ThreadPoolBuildError, String),
}

/// Whether an item is up to date, as planned before running.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PlanStatus {
    /// The head already has this fingerprint.
    Fresh,
    /// The fingerprint is stored (an earlier run made it) but is not the head.
    Cached(String),
    /// Must be computed, and why.
    Compute(String),
}

/// One planned item.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlanEntry {
    pub key: String,
    pub fingerprint: String,
    pub status: PlanStatus,
    /// The upstream items this one reads (so a planner can propagate changes downstream).
    pub inputs: Vec<InputRef>,
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct RunReport {
    pub stage: String,
    pub run_id: i64,
    pub counts: RunCounts,
    /// How many items were (re)computed or reused for each reason.
    pub reasons: BTreeMap<String, usize>,
    pub wall_ms: u64,
    /// Items skipped as bad input, with the reason.
    pub skipped: Vec<(String, String)>,
    /// Peak resident memory of the process during the run (Linux `VmHWM`, reset when the run
    /// starts), if the platform reports it.
    pub peak_rss_bytes: Option<u64>,
    /// Lines a stage adds to its summary (e.g. how its scan cache did).
    pub notes: Vec<String>,
}

impl RunReport {
    /// One line for the terminal.
    pub fn summary(&self) -> String {
        let c = &self.counts;
        let mut s = format!(
            "{}: {} items, {} computed, {} cached, {} skipped in {:.2} s",
            self.stage,
            c.total,
            c.computed,
            c.cached,
            c.skipped,
            self.wall_ms as f64 / 1000.0
        );
        if let Some(b) = self.peak_rss_bytes {
            s.push_str(&format!(", peak RSS {}", human_bytes(b)));
        }
        if !self.reasons.is_empty() {
            let parts: Vec<String> = self.reasons.iter().map(|(r, n)| format!("{n}× {r}")).collect();
            s.push_str(&format!(" [{}]", parts.join("; ")));
        }
        for n in &self.notes {
            s.push_str(&format!("\n  {n}"));
        }
        s
    }
}

/// `1.23 GB`-style size (decimal units).
pub fn human_bytes(b: u64) -> String {
    match b {
        b if b >= 1_000_000_000 => format!("{:.2} GB", b as f64 / 1e9),
        b if b >= 1_000_000 => format!("{:.1} MB", b as f64 / 1e6),
        b if b >= 1_000 => format!("{:.1} kB", b as f64 / 1e3),
        b => format!("{b} B"),
    }
}

/// Resets the process's peak resident memory counter (Linux; elsewhere nothing), so the peak
/// read at the end of a run is that run's.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The process's peak resident memory since the last reset (Linux `VmHWM`), if known.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Off a terminal, one progress line at most this often (and none for runs shorter than it).
const LOG_PROGRESS_EVERY: Duration = Duration::from_secs(60);

/// Progress of a run: a bar on a terminal, else a line on stderr every [`LOG_PROGRESS_EVERY`]
/// with the items done, elapsed time and an estimate of the time left.
struct Progress {
    bar: indicatif::ProgressBar,
    log: Option<Mutex<LogProgress>>,
}

struct LogProgress {
    stage: String,
    total: usize,
    done: usize,
    started: Instant,
    last: Instant,
    /// Items done at the last line.
    done_at_last: usize,
}

/// The time left at the rate of the last window (`window_done` items in `window_secs`), so the
/// estimate follows a run that slows down (a scan cache that starts to thrash) instead of
/// averaging over its fast start; `None` when no item finished in the window.
fn time_left(window_secs: f64, window_done: usize, remaining: usize) -> Option<f64> {
    (window_done > 0).then(|| window_secs / window_done as f64 * remaining as f64)
}

impl Progress {
    fn new(stage: &str, total: usize, enabled: bool) -> Progress {
        if !enabled || total == 0 {
            return Progress { bar: indicatif::ProgressBar::hidden(), log: None };
        }
        if std::io::stderr().is_terminal() {
            let b = indicatif::ProgressBar::new(total as u64);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{prefix:>12} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            b.set_prefix(stage.to_string());
            return Progress { bar: b, log: None };
        }
        let now = Instant::now();
        let log = LogProgress { stage: stage.to_string(), total, done: 0, started: now, last: now, done_at_last: 0 };
        Progress { bar: indicatif::ProgressBar::hidden(), log: Some(Mutex::new(log)) }
    }

    fn inc(&self) {
        self.bar.inc(1);
        let Some(log) = &self.log else { return };
        let mut l = log.lock().unwrap();
        l.done += 1;
        let now = Instant::now();
        if now.duration_since(l.last) >= LOG_PROGRESS_EVERY && l.done < l.total {
            let window = now.duration_since(l.last).as_secs_f64();
            let left = time_left(window, l.done - l.done_at_last, l.total - l.done);
            l.last = now;
            l.done_at_last = l.done;
            let elapsed = now.duration_since(l.started).as_secs_f64();
            eprintln!(
                "{}: {}/{} items computed, {} elapsed, about {} left (at the last {}'s rate)",
                l.stage,
                l.done,
                l.total,
                clock(elapsed),
                left.map_or("?".to_string(), clock),
                clock(window)
            );
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// `1h02m03s` / `2m03s` / `3s`.
fn clock(secs: f64) -> String {
    let s = secs.round() as u64;
    match (s / 3600, s / 60 % 60, s % 60) {
        (0, 0, s) => format!("{s}s"),
        (0, m, s) => format!("{m}m{s:02}s"),
        (h, m, s) => format!("{h}h{m:02}m{s:02}s"),
    }
}

/// Fails unless every head of `upstream` was made with its current config and code version —
/// an upstream stage whose config changed must rerun before anything reads it. A stage without
/// heads counts as run when its last successful run (the `runs` table) had the current config
/// and code version: it ran and had no items (no training queries, TrainPV disabled, …).
pub fn check_upstream(store: &Store, upstream: &StageSpec, downstream: &str) -> Result<(), RunError> {
    let heads = store.heads(&upstream.name)?;
    if heads.is_empty() {
        let stale = |why: String| RunError::StaleUpstream {
            stage: upstream.name.clone(),
            downstream: downstream.to_string(),
            why,
        };
        return match store.last_ok_run(&upstream.name)? {
            None => Err(stale("it has never run".into())),
            Some(r) if r.code_version != upstream.code_version => {
                Err(stale(format!("its code version changed {} → {}", r.code_version, upstream.code_version)))
            }
            Some(r) if r.config_hash != upstream.config_hash => {
                let diff = rp_store::config_diff(&r.config_json, &upstream.config_json);
                Err(stale(format!("its config changed: {}", diff.join(", "))))
            }
            Some(_) => Ok(()),
        };
    }
    if let Some(h) =
        heads.iter().find(|h| h.config_hash != upstream.config_hash || h.code_version != upstream.code_version)
    {
        let why = if h.code_version != upstream.code_version {
            format!("its code version changed {} → {}", h.code_version, upstream.code_version)
        } else {
            let old = store.run(h.run_id)?.map(|r| r.config_json).unwrap_or_default();
            let diff = rp_store::config_diff(&old, &upstream.config_json);
            format!("its config changed: {}", diff.join(", "))
        };
        return Err(RunError::StaleUpstream { stage: upstream.name.clone(), downstream: downstream.to_string(), why });
    }
    Ok(())
}

struct Resolved<'a, T> {
    item: &'a WorkItem<T>,
    inputs: Vec<(InputRef, String)>,
    fingerprint: String,
}

fn resolve<'a, T>(store: &Store, spec: &StageSpec, items: &'a [WorkItem<T>]) -> Result<Vec<Resolved<'a, T>>, RunError> {
    let mut seen = BTreeSet::new();
    let mut heads_cache: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut out = Vec::with_capacity(items.len());
    for item in items {
        if !seen.insert(item.key.as_str()) {
            return Err(RunError::DuplicateKey { stage: spec.name.clone(), key: item.key.clone() });
        }
        let mut inputs = Vec::with_capacity(item.inputs.len());
        let mut refs = item.inputs.clone();
        refs.sort();
        refs.dedup();
        for r in refs {
            if !heads_cache.contains_key(&r.stage) {
                let heads = store.heads(&r.stage)?.into_iter().map(|h| (h.item, h.fingerprint)).collect();
                heads_cache.insert(r.stage.clone(), heads);
            }
            let fp = heads_cache[&r.stage].get(&r.item).cloned().ok_or_else(|| RunError::MissingInput {
                stage: spec.name.clone(),
                item: item.key.clone(),
                input_stage: r.stage.clone(),
                input_item: r.item.clone(),
            })?;
            inputs.push((r, fp));
        }
        let mut fb = FingerprintBuilder::new(&spec.name, spec.code_version, &spec.config_hash, &item.key);
        for (r, fp) in &inputs {
            fb.input(&r.stage, &r.item, fp);
        }
        let mut extra = item.extra.clone();
        extra.sort();
        for (label, bytes) in &extra {
            fb.extra(label, bytes);
        }
        out.push(Resolved { item, inputs, fingerprint: fb.finish() });
    }
    Ok(out)
}

/// Why `(stage, key)` with this fingerprint differs from its head.
fn stale_reason(
    store: &Store,
    spec: &StageSpec,
    key: &str,
    inputs: &[(InputRef, String)],
) -> Result<String, StoreError> {
    let Some(head) = store.head(&spec.name, key)? else { return Ok("new item".into()) };
    if store.item(&head.fingerprint)?.is_none() {
        return Ok("head names a missing item".into());
    }
    if head.code_version != spec.code_version {
        return Ok(format!("code version {} → {}", head.code_version, spec.code_version));
    }
    if head.config_hash != spec.config_hash {
        let old = store.run(head.run_id)?.map(|r| r.config_json).unwrap_or_default();
        let diff = rp_store::config_diff(&old, &spec.config_json);
        return Ok(format!("config changed: {}", diff.join(", ")));
    }
    let old: BTreeMap<(String, String), String> =
        store.lineage(&head.fingerprint)?.into_iter().map(|(s, i, f)| ((s, i), f)).collect();
    let mut changed = BTreeSet::new();
    for (r, fp) in inputs {
        if old.get(&(r.stage.clone(), r.item.clone())) != Some(fp) {
            changed.insert(r.stage.clone());
        }
    }
    if !changed.is_empty() {
        return Ok(format!("input changed: {}", changed.into_iter().collect::<Vec<_>>().join(", ")));
    }
    if old.len() != inputs.len() {
        return Ok("set of inputs changed".into());
    }
    Ok("external input changed".into())
}

/// Says for every item whether it is fresh, reusable from the cache, or must be computed and
/// why — without computing or writing anything.
pub fn plan<T>(store: &Store, spec: &StageSpec, items: &[WorkItem<T>]) -> Result<Vec<PlanEntry>, RunError> {
    let resolved = resolve(store, spec, items)?;
    let mut out = Vec::with_capacity(resolved.len());
    for r in resolved {
        let head = store.head(&spec.name, &r.item.key)?;
        let status =
            if head.as_ref().is_some_and(|h| h.fingerprint == r.fingerprint) && store.item(&r.fingerprint)?.is_some() {
                PlanStatus::Fresh
            } else if store.item(&r.fingerprint)?.is_some() {
                PlanStatus::Cached("stored by an earlier run".into())
            } else {
                PlanStatus::Compute(stale_reason(store, spec, &r.item.key, &r.inputs)?)
            };
        let inputs = r.inputs.into_iter().map(|(i, _)| i).collect();
        out.push(PlanEntry { key: r.item.key.clone(), fingerprint: r.fingerprint, status, inputs });
    }
    Ok(out)
}

/// Runs a stage: reuses what is stored, computes the rest, commits item by item.
/// `(name, blob hash, dtype, shape)` of an artifact written for a commit.
type ArtifactRef = (String, String, rp_store::DType, Vec<usize>);

/// How often an item's commit is retried after a concurrent `gc` removed one of its blobs.
const COMMIT_RETRIES: usize = 5;

pub fn run<T, F>(
    store: &Store,
    spec: &StageSpec,
    items: &[WorkItem<T>],
    opts: &RunOptions,
    compute: F,
) -> Result<RunReport, RunError>
where
    T: Sync,
    F: Fn(&T, &ItemCtx<'_>) -> anyhow::Result<Outcome> + Sync,
{
    let started = Instant::now();
    reset_peak_rss();
    let mut resolved = resolve(store, spec, items)?;
    if let Some(shard) = opts.shard {
        if store.shard_info().is_none_or(|i| i.shard != shard) {
            return Err(RunError::Config(format!(
                "stage {}: a run of shard {shard} needs the shard store of shard {shard} (Store::open_shard)",
                spec.name
            )));
        }
        let mine = shard_share(items, shard);
        resolved.retain(|r| mine.contains(r.item.key.as_str()));
    }
    let threads = opts.threads.unwrap_or_else(rayon::current_num_threads);
    let run_id = store.begin_run(&spec.name, spec.code_version, &spec.config_hash, &spec.config_json, threads)?;
    let mut report = RunReport { stage: spec.name.clone(), run_id, ..Default::default() };
    report.counts.total = resolved.len();

    let result = (|| -> Result<(), RunError> {
        // Cache hits first, sequentially: cheap, and their reasons are known.
        let mut to_compute = Vec::new();
        for r in &resolved {
            let head = store.head(&spec.name, &r.item.key)?;
            let stored = store.item(&r.fingerprint)?;
            let Some(stored) = stored else {
                let why = stale_reason(store, spec, &r.item.key, &r.inputs)?;
                to_compute.push((r, why));
                continue;
            };
            if store.options().verify_cached
                && let Err(e) = store.verify_item(&r.fingerprint)
            {
                store.discard_item(&r.fingerprint)?;
                to_compute.push((r, format!("cached output corrupt, recomputing: {e}")));
                continue;
            }
            let is_head = head.as_ref().is_some_and(|h| h.fingerprint == r.fingerprint);
            if !is_head {
                let why = "reused from an earlier run".to_string();
                store.reuse_item(
                    &spec.name,
                    &r.item.key,
                    &r.fingerprint,
                    &spec.config_hash,
                    spec.code_version,
                    run_id,
                    &why,
                )?;
                *report.reasons.entry(why).or_default() += 1;
            }
            if stored.status == "skipped" {
                report.counts.skipped += 1;
                report.skipped.push((r.item.key.clone(), stored.message.unwrap_or_default()));
            } else {
                report.counts.cached += 1;
            }
        }

        let bar = Progress::new(&spec.name, to_compute.len(), opts.progress);

        let failed = AtomicBool::new(false);
        let first_error: Mutex<Option<RunError>> = Mutex::new(None);
        let done: Mutex<Vec<(String, Option<String>, String)>> = Mutex::new(Vec::new());
        let work = || {
            to_compute.par_iter().for_each(|(r, why)| {
                if failed.load(Ordering::Relaxed) {
                    return;
                }
                let t0 = Instant::now();
                let ctx = ItemCtx { store, key: &r.item.key, inputs: &r.inputs };
                let outcome = compute(&r.item.payload, &ctx);
                let committed = outcome
                    .map_err(|error| RunError::Item { stage: spec.name.clone(), item: r.item.key.clone(), error })
                    .and_then(|outcome| {
                        let (status, output) = match outcome {
                            Outcome::Done(o) => (ItemStatus::Ok, o),
                            Outcome::Skip(msg) => (ItemStatus::Skipped(msg), Output::default()),
                        };
                        let skipped = match &status {
                            ItemStatus::Skipped(m) => Some(m.clone()),
                            ItemStatus::Ok => None,
                        };
                        let put_all = || -> Result<Vec<ArtifactRef>, StoreError> {
                            let mut artifacts = Vec::with_capacity(output.arrays.len());
                            for (name, raw) in &output.arrays {
                                let hash = store.put_blob(raw)?;
                                artifacts.push((name.clone(), hash, raw.dtype, raw.shape.clone()));
                            }
                            Ok(artifacts)
                        };
                        let mut commit = ItemCommit {
                            stage: spec.name.clone(),
                            item: r.item.key.clone(),
                            fingerprint: r.fingerprint.clone(),
                            run_id,
                            config_hash: spec.config_hash.clone(),
                            code_version: spec.code_version,
                            status,
                            compute_ms: t0.elapsed().as_millis() as u64,
                            artifacts: put_all()?,
                            inputs: r
                                .inputs
                                .iter()
                                .map(|(i, f)| (i.stage.clone(), i.item.clone(), f.clone()))
                                .collect(),
                            records: output.records,
                            reason: why.clone(),
                        };
                        // A concurrent `gc` may have removed a blob this item reuses between its
                        // write and the commit (the commit checks inside its transaction): write
                        // the blobs again and retry.
                        let mut attempts = 0;
                        loop {
                            match store.commit_item(&commit) {
                                Err(StoreError::BlobGone { .. }) if attempts < COMMIT_RETRIES => {
                                    attempts += 1;
                                    commit.artifacts = put_all()?;
                                }
                                other => break other?,
                            }
                        }
                        Ok(skipped)
                    });
                match committed {
                    Ok(skipped) => done.lock().unwrap().push((r.item.key.clone(), skipped, why.clone())),
                    Err(e) => {
                        let _ = store.log_failure(run_id, &spec.name, &r.item.key, &r.fingerprint, &e.to_string());
                        failed.store(true, Ordering::Relaxed);
                        let mut slot = first_error.lock().unwrap();
                        if slot.is_none() {
                            *slot = Some(e);
                        }
                    }
                }
                bar.inc();
            })
        };
        match opts.threads {
            Some(n) => rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| RunError::Threads(e, spec.name.clone()))?
                .install(work),
            None => work(),
        }
        bar.finish();
        let mut done = done.into_inner().unwrap();
        done.sort();
        for (key, skipped, why) in done {
            match skipped {
                Some(msg) => {
                    report.counts.skipped += 1;
                    report.skipped.push((key, msg));
                }
                None => report.counts.computed += 1,
            }
            *report.reasons.entry(why).or_default() += 1;
        }
        report.skipped.sort();
        if let Some(e) = first_error.into_inner().unwrap() {
            report.counts.failed = 1;
            return Err(e);
        }
        if opts.shard.is_some() {
            // Items of other shards stay as they are; the merge of all shards drops the heads
            // of items gone from the stage.
            let mut keys: Vec<String> = items.iter().map(|i| i.key.clone()).collect();
            keys.sort();
            store.record_shard_keys(&spec.name, &keys)?;
        } else {
            let keep: BTreeSet<String> = items.iter().map(|i| i.key.clone()).collect();
            store.retain_heads(&spec.name, &keep)?;
        }
        Ok(())
    })();

    report.wall_ms = started.elapsed().as_millis() as u64;
    report.peak_rss_bytes = peak_rss_bytes();
    let err_text = result.as_ref().err().map(|e| e.to_string());
    store.finish_run(run_id, report.counts, report.wall_ms, err_text.as_deref())?;
    result.map(|_| report)
}

#[cfg(test)]
mod progress_tests {
    #[test]
    fn time_left_follows_the_last_window_not_the_average() {
        // 960 items in the first 10 minutes, then 5 in the last minute: 187 left at 5 a minute.
        let left = super::time_left(60.0, 5, 187).unwrap();
        assert!((left - 187.0 * 12.0).abs() < 1e-9, "{left}");
        assert_eq!(super::time_left(60.0, 0, 10), None);
        assert_eq!(super::clock(2244.0), "37m24s");
    }
}
