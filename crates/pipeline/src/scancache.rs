//! Prepared scans shared by the items of one stage run: each loaded and prepared once while it
//! stays in a cache bounded by bytes (`[run] scan_cache_mb`), least recently used first out.
//!
//! A stage that reads scans orders its items by the scan they read most (render: the candidate's
//! own scan; TrainPV's sets: the scan a training query renders from), so a scan's items run one
//! after another and the cache holds the neighbourhood the scan-graph renders merge in. An evicted scan stays alive for the items still holding it; the
//! memory in use is the cache's bytes plus what in-flight items hold beyond it.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use rp_core::Grid;
use rp_geom::{PreparedScan, RenderConfig};
use rp_runner::ItemCtx;

use crate::catalog::Catalog;
use crate::codec::{load_grid, load_normals};
use crate::source::scan_key;
use crate::stage;

type Slot = Arc<Mutex<Option<Arc<PreparedScan>>>>;

#[derive(Default)]
struct State {
    slots: HashMap<String, Slot>,
    /// Bytes and last use of every prepared scan in the cache.
    resident: HashMap<String, (usize, u64)>,
    bytes: usize,
    tick: u64,
    stats: CacheStats,
}

/// What a cache did during a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Scans loaded and prepared (a scan prepared again after eviction counts again).
    pub prepared: usize,
    /// Requests served from the cache.
    pub hits: usize,
    pub evictions: usize,
    /// Largest number of bytes held at once.
    pub peak_bytes: usize,
    /// Of the scans prepared, those kept as ranges ([`PreparedScan::holds_ranges`]), and the
    /// points of all of them.
    pub as_ranges: usize,
    pub points: usize,
    /// Bytes of the scans prepared, when prepared.
    pub prepared_bytes: usize,
}

/// The cache entry of `scan` subsampled by `step` (step 1: the whole scan).
fn entry(scan: &str, step: usize) -> String {
    if step <= 1 { scan.to_string() } else { format!("{scan}@{step}") }
}

/// A byte-bounded cache of prepared scans.
pub struct ScanCache {
    budget: usize,
    /// How prepared scans keep their points (`[run] scan_points`).
    storage: rp_geom::PointStorage,
    /// How the scans' bulk is read ([`crate::bulk`]).
    dataset: rp_config::DatasetConfig,
    state: Mutex<State>,
}

impl ScanCache {
    /// A cache holding at most `budget_bytes` of prepared scans (it always keeps the one scan
    /// last prepared, even if that alone is larger), reading scans as `dataset` says.
    pub fn new(budget_bytes: usize, dataset: rp_config::DatasetConfig) -> Self {
        ScanCache {
            budget: budget_bytes,
            storage: rp_geom::PointStorage::Auto,
            dataset,
            state: Mutex::new(State::default()),
        }
    }

    /// The same cache keeping prepared scans' points as `points` says.
    pub fn with_points(mut self, points: rp_config::ScanPoints) -> Self {
        self.storage = match points {
            rp_config::ScanPoints::Compact => rp_geom::PointStorage::Auto,
            rp_config::ScanPoints::Xyz => rp_geom::PointStorage::Xyz,
        };
        self
    }

    /// The cache of a stage: `[run] scan_cache_mb` megabytes (0 = unbounded).
    pub fn for_stage(ctx: &crate::Ctx<'_>) -> Self {
        let mb = ctx.cfg.run.scan_cache_mb;
        ScanCache::new(if mb == 0 { usize::MAX } else { mb.saturating_mul(1 << 20) }, ctx.cfg.dataset.clone())
            .with_points(ctx.cfg.run.scan_points)
    }

    /// The budget in bytes (`usize::MAX`: unbounded).
    pub fn budget(&self) -> usize {
        self.budget
    }

    /// The order in which to visit `scans` (prepared with subsampling `step`) when any order
    /// gives the same results: those the cache holds first, then the others, each group in the
    /// given order. Consecutive items reading the same scans (a database image's nearest ones)
    /// then reuse what the last one left instead of cycling through a cache smaller than the
    /// set, which least-recently-used eviction turns into a miss on every scan.
    pub fn resident_first(&self, scans: &[String], step: usize) -> Vec<usize> {
        let st = self.state.lock().unwrap();
        let held = |s: &String| st.resident.contains_key(&entry(s, step));
        let (mut first, rest): (Vec<usize>, Vec<usize>) = (0..scans.len()).partition(|&i| held(&scans[i]));
        first.extend(rest);
        first
    }

    /// What the cache did so far.
    pub fn stats(&self) -> CacheStats {
        self.state.lock().unwrap().stats
    }

    /// One line for a stage report.
    pub fn summary(&self) -> String {
        let s = self.stats();
        let budget = if self.budget == usize::MAX {
            "unbounded".to_string()
        } else {
            rp_runner::human_bytes(self.budget as u64)
        };
        let per_point = if s.points > 0 { s.prepared_bytes as f64 / s.points as f64 } else { 0.0 };
        format!(
            "scan cache: {} scans prepared ({} of them as ranges; {per_point:.1} bytes a point), {} hits, {} evictions, peak {} of {budget}",
            s.prepared,
            s.as_ranges,
            s.hits,
            s.evictions,
            rp_runner::human_bytes(s.peak_bytes as u64)
        )
    }

    /// The prepared scan `name`, loading its points, normals and (optionally) labels through the
    /// item's declared inputs when it is not in the cache. Two items asking for the same scan at
    /// once wait for one preparation.
    pub fn get(
        &self,
        ctx: &ItemCtx<'_>,
        cat: &Catalog,
        name: &str,
        with_labels: bool,
        cfg: &RenderConfig,
    ) -> anyhow::Result<Arc<PreparedScan>> {
        self.get_subsampled(ctx, cat, name, 1, with_labels, cfg)
    }

    /// [`Self::get`] of the scan subsampled on its grid: every `step`-th cell of every `step`-th
    /// row (`step` 1: the whole scan). Each step is a cache entry of its own.
    pub fn get_subsampled(
        &self,
        ctx: &ItemCtx<'_>,
        cat: &Catalog,
        scan: &str,
        step: usize,
        with_labels: bool,
        cfg: &RenderConfig,
    ) -> anyhow::Result<Arc<PreparedScan>> {
        let entry = entry(scan, step);
        let name = entry.as_str();
        let slot = {
            let mut st = self.state.lock().unwrap();
            st.tick += 1;
            let tick = st.tick;
            if let Some(r) = st.resident.get_mut(name) {
                r.1 = tick;
            }
            st.slots.entry(name.to_string()).or_default().clone()
        };
        let mut guard = slot.lock().unwrap();
        if let Some(s) = guard.as_ref() {
            self.state.lock().unwrap().stats.hits += 1;
            return Ok(s.clone());
        }
        let prepared = Arc::new(self.prepare(ctx, cat, scan, step.max(1), with_labels, cfg)?);
        *guard = Some(prepared.clone());
        drop(guard);
        self.admit(name, &prepared);
        Ok(prepared)
    }

    /// Records a newly prepared scan and evicts the least recently used others while over budget.
    fn admit(&self, name: &str, scan: &PreparedScan) {
        let bytes = scan.heap_bytes();
        let mut st = self.state.lock().unwrap();
        st.stats.as_ranges += scan.holds_ranges() as usize;
        st.stats.points += scan.len();
        st.stats.prepared_bytes += bytes;
        st.tick += 1;
        let tick = st.tick;
        st.resident.insert(name.to_string(), (bytes, tick));
        st.bytes += bytes;
        st.stats.prepared += 1;
        while st.bytes > self.budget && st.resident.len() > 1 {
            let Some(victim) = st
                .resident
                .iter()
                .filter(|(n, _)| n.as_str() != name)
                .min_by_key(|(n, (_, t))| (*t, (*n).clone()))
                .map(|(n, _)| n.clone())
            else {
                break;
            };
            let (b, _) = st.resident.remove(&victim).unwrap_or_default();
            st.bytes -= b;
            st.slots.remove(&victim);
            st.stats.evictions += 1;
        }
        st.stats.peak_bytes = st.stats.peak_bytes.max(st.bytes);
    }

    /// Loads scan `name` (subsampled by `step`) through the item's declared inputs and prepares it.
    fn prepare(
        &self,
        ctx: &ItemCtx<'_>,
        cat: &Catalog,
        name: &str,
        step: usize,
        with_labels: bool,
        cfg: &RenderConfig,
    ) -> anyhow::Result<PreparedScan> {
        let info = cat.scans.get(name).with_context(|| format!("unknown scan {name}"))?;
        let key = scan_key(name);
        let (mut xyz, mut rgb) = crate::bulk::scan_arrays(&self.dataset, ctx, name)?;
        let mut normals = load_normals(ctx, stage::NORMALS, &key)?;
        let mut labels: Option<Grid<u16>> =
            if with_labels { Some(load_grid(ctx, stage::SEMANTICS, &key, "labels")?) } else { None };
        if step > 1 {
            xyz = xyz.subsampled(step);
            rgb = rgb.subsampled(step);
            normals = normals.subsampled(step);
            labels = labels.map(|l| l.subsampled(step));
        }
        let labels = labels.as_ref().map(|l| l.data.as_slice());
        PreparedScan::with_storage(&xyz, &rgb, &normals, labels, &info.world_from_scan, cfg, self.storage)
            .with_context(|| format!("scan {name}"))
    }
}

/// Estimated prepared bytes of `scan` (step 1) with `cfg`, from its import row.
pub fn estimated_bytes(cat: &Catalog, scan: &str, cfg: &RenderConfig) -> usize {
    cat.scans.get(scan).map_or(0, |s| {
        PreparedScan::estimated_heap_bytes(s.row.rows as usize, s.row.cols as usize, s.row.valid_points as usize, cfg)
    })
}

/// Refuses, before any work, a cache that cannot hold the scans one item needs at once (`need`:
/// the most demanding item's key, its number of scans and their estimated bytes together): every
/// such item would prepare its scans again and again. The message names the item, the bytes and the setting to raise.
pub fn check_budget(stage: &str, budget: usize, need: Option<(&str, usize, usize)>) -> anyhow::Result<()> {
    let Some((item, scans, bytes)) = need else { return Ok(()) };
    if bytes <= budget {
        return Ok(());
    }
    let mb = bytes.div_ceil(1 << 20);
    anyhow::bail!(
        "{stage}: [run] scan_cache_mb = {} cannot hold the {scans} scans item {item} renders at once ({} prepared): \
         set scan_cache_mb to at least {mb} (0 = unbounded), or the cache would prepare them again for every item",
        budget >> 20,
        rp_runner::human_bytes(bytes as u64)
    )
}
