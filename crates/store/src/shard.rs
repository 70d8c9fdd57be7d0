//! Shard stores, and merging them into the main store.
//!
//! A stage run on a cluster is split into N shards: each task computes its share of the stage's
//! items into a store of its own, and one merge brings the shares back into the main store.
//!
//! - A **shard store** is an ordinary store folder whose index starts as a copy of the main
//!   store's (`VACUUM INTO`, which only reads the main store), with a `shard` row in `meta` naming
//!   the shard (`I/N`), the main store's folder, a digest of the main store's state when the copy
//!   was taken ([`Store::state_digest`]) and the last run id the copy holds. Its `blobs/` holds only
//!   what the shard wrote; the main store's blobs are read in place. A shard never writes to the
//!   main store. Reopened while the main store is in the state it was copied from, the shard store
//!   is reused as is (a failed or killed shard resumes); otherwise it is made afresh.
//! - **Merging** ([`Store::merge_shards`]) takes, from each shard, the heads its own runs set
//!   (run ids after the copy), checks them (finished runs, the current config and code version,
//!   inputs that are the main store's heads, every blob's checksum), copies the blobs the main
//!   store lacks (through `tmp/`, verified, then renamed into place) and inserts every index row in
//!   one transaction. Interrupted, it leaves at most unreferenced blobs; run twice, the second
//!   merge finds nothing new and writes nothing. When all N shards of a stage are merged at once,
//!   the heads of items no longer in the stage are removed, as an unsharded run does.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use rusqlite::types::Value;
use rusqlite::{OptionalExtension, TransactionBehavior, params};
use serde::{Deserialize, Serialize};

use crate::records::all_tables;
use crate::{
    Head, INDEX_FILE, ItemInfo, Result, RunInfo, SCHEMA_VERSION, Store, StoreError, StoreOptions, blob, head_from_row,
    insert_artifact_tx, insert_lineage_tx, item_from_row, log_event_tx, process_alive, record_insert_sql, run_from_row,
    schema, set_head_tx, sql,
};

/// Which share of a stage's items a run computes: shard `index` (0-based, as Slurm's array task
/// ids with `--array=0-(N-1)`) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Shard, String> {
        let bad = || format!("'{s}' is not a shard: write I/N with 0 <= I < N (e.g. 0/3)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The groups of this shard, given every group's name and expected cost: groups in order of
    /// decreasing cost (then name) each go to the least loaded shard so far (then the lowest
    /// index). The assignment depends only on the set of groups and their costs, never on their
    /// order, so every shard of a stage computes the same partition.
    pub fn assign<'a>(self, groups: &[(&'a str, f64)]) -> BTreeSet<&'a str> {
        let mut sorted: Vec<(&str, f64)> = groups.to_vec();
        sorted.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(b.0)));
        sorted.dedup_by(|a, b| a.0 == b.0);
        let mut load = vec![0.0f64; self.count];
        let mut mine = BTreeSet::new();
        for (name, cost) in sorted {
            let (best, _) = load
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1).then_with(|| a.0.cmp(&b.0)))
                .expect("count > 0");
            load[best] += cost.max(0.0);
            if best == self.index {
                mine.insert(name);
            }
        }
        mine
    }
}

/// What a shard store's `meta` row `shard` says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardInfo {
    pub shard: Shard,
    /// What the shard runs (stage names), for messages.
    pub label: String,
    /// The main store's folder (absolute).
    pub base: PathBuf,
    /// [`Store::state_digest`] of the main store when the copy was taken.
    pub base_digest: String,
    /// The highest run id in the copy: the shard's own runs come after it.
    pub base_max_run: i64,
}

/// The identity a merged item must have: its stage's current code version and config.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StageIdentity {
    pub code_version: u32,
    pub config_hash: String,
    pub config_json: String,
}

/// What a merge did for one stage.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StageMerge {
    /// Shards of this stage merged.
    pub shards: usize,
    /// Heads the merge set (new or moved).
    pub heads: usize,
    /// Items the main store did not hold.
    pub new_items: usize,
    /// Blobs copied (and verified), and their size on disk.
    pub blobs: usize,
    pub bytes: u64,
    /// Heads of items no longer in the stage that were removed (all N shards merged at once).
    pub heads_removed: usize,
    /// Whether all N shards were merged at once.
    pub complete: bool,
}

/// What [`Store::merge_shards`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MergeReport {
    pub stages: BTreeMap<String, StageMerge>,
}

impl MergeReport {
    /// Whether the merge changed nothing (everything was merged before).
    pub fn nothing_new(&self) -> bool {
        self.stages.values().all(|s| s.heads == 0 && s.heads_removed == 0)
    }
}

const SHARD_META: &str = "shard";
const KEYS_META: &str = "shard_keys:";
const PARTIAL_INDEX: &str = "index.sqlite.partial";

/// The shard row of a store's `meta`, if it is a shard store.
pub(crate) fn read_shard_info(c: &rusqlite::Connection) -> rusqlite::Result<Option<ShardInfo>> {
    let v: Option<String> =
        c.query_row("SELECT value FROM meta WHERE key = ?1", [SHARD_META], |r| r.get(0)).optional()?;
    Ok(v.and_then(|s| serde_json::from_str(&s).ok()))
}

fn shard_err(root: &Path, what: impl fmt::Display) -> StoreError {
    StoreError::Invalid(format!("shard store {}: {what}", root.display()))
}

impl Store {
    /// The shard this store is, if it is a shard store.
    pub fn shard_info(&self) -> Option<&ShardInfo> {
        self.shard.as_ref()
    }

    /// A digest of what the stages downstream of the store read: every head (stage, item,
    /// fingerprint, config hash, code version) and, per stage, the config and code version of
    /// its last successful run. Runs that change no head (a rerun with everything cached) leave
    /// it as it was.
    pub fn state_digest(&self) -> Result<String> {
        self.with_conn(|c| {
            let mut h = blake3::Hasher::new();
            let mut st = c.prepare(
                "SELECT stage, item, fingerprint, config_hash, code_version FROM heads ORDER BY stage, item",
            )?;
            let mut rows = st.query([])?;
            while let Some(r) = rows.next()? {
                for i in 0..4 {
                    h.update(r.get::<_, String>(i)?.as_bytes());
                    h.update(&[0]);
                }
                h.update(&r.get::<_, i64>(4)?.to_le_bytes());
            }
            h.update(b"runs");
            let mut st = c.prepare(
                "SELECT r.stage, r.config_hash, r.code_version FROM runs r
                 WHERE r.id = (SELECT MAX(id) FROM runs WHERE stage = r.stage AND status = 'ok') ORDER BY r.stage",
            )?;
            let mut rows = st.query([])?;
            while let Some(r) = rows.next()? {
                h.update(r.get::<_, String>(0)?.as_bytes());
                h.update(&[0]);
                h.update(r.get::<_, String>(1)?.as_bytes());
                h.update(&r.get::<_, i64>(2)?.to_le_bytes());
            }
            Ok(h.finalize().to_hex().to_string())
        })
    }

    /// Opens (making it if needed) the shard store at `root` for `shard` of the main store at
    /// `main_root`. The main store is only read. A shard store made from the main store in its
    /// current state is reused (a failed or killed shard resumes); one made from another state,
    /// or for another shard, is made afresh; a folder holding anything else is refused.
    pub fn open_shard(
        main_root: &Path,
        root: &Path,
        shard: Shard,
        label: &str,
        options: &StoreOptions,
    ) -> Result<Store> {
        let main = Store::open_read_only(main_root, options)?;
        if main.shard.is_some() {
            return Err(StoreError::Invalid(format!(
                "{} is itself a shard store: give the main store as --cache",
                main_root.display()
            )));
        }
        let found = main.with_conn(|c| schema::current_version(c))?;
        if found != SCHEMA_VERSION {
            return Err(StoreError::Invalid(format!(
                "{}: index format version {found}; open it once without --shard to update it to {SCHEMA_VERSION}",
                main.db_path.display()
            )));
        }
        let base = std::path::absolute(main_root).map_err(|e| StoreError::io(main_root, e))?;
        let digest = main.state_digest()?;
        let index = root.join(INDEX_FILE);
        if index.exists() {
            let existing = Store::open(root, options)?;
            match &existing.shard {
                None => {
                    return Err(shard_err(root, "this folder holds a store that is not a shard store; choose another"));
                }
                Some(info) if info.base == base && info.base_digest == digest && info.shard == shard => {
                    return Ok(existing);
                }
                Some(_) => {
                    drop(existing);
                    eprintln!(
                        "shard {shard}: {} was made from another state of the main store or for another shard: starting it afresh",
                        root.display()
                    );
                    for name in [INDEX_FILE, "index.sqlite-wal", "index.sqlite-shm", PARTIAL_INDEX] {
                        let p = root.join(name);
                        if p.exists() {
                            fs::remove_file(&p).map_err(|e| StoreError::io(&p, e))?;
                        }
                    }
                    for d in ["blobs", "tmp"] {
                        let p = root.join(d);
                        if p.exists() {
                            fs::remove_dir_all(&p).map_err(|e| StoreError::io(&p, e))?;
                        }
                    }
                }
            }
        } else if root.exists() {
            // Only what an interrupted making of this shard store leaves is allowed here.
            let entries = fs::read_dir(root).map_err(|e| StoreError::io(root, e))?;
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().to_string();
                if ![PARTIAL_INDEX, "blobs", "tmp"].contains(&name.as_str()) {
                    return Err(shard_err(
                        root,
                        format!("the folder is not empty ({name}) and holds no shard store; choose another"),
                    ));
                }
            }
        }
        fs::create_dir_all(root).map_err(|source| StoreError::NotWritable { path: root.to_path_buf(), source })?;
        let partial = root.join(PARTIAL_INDEX);
        if partial.exists() {
            fs::remove_file(&partial).map_err(|e| StoreError::io(&partial, e))?;
        }
        let partial_str = partial.to_str().ok_or_else(|| shard_err(root, "path is not UTF-8"))?.to_string();
        main.with_conn(|c| c.execute("VACUUM INTO ?1", [&partial_str]).map(|_| ()))?;
        drop(main);
        {
            let c = rusqlite::Connection::open(&partial).map_err(sql(&partial))?;
            let base_max_run: i64 =
                c.query_row("SELECT COALESCE(MAX(id), 0) FROM runs", [], |r| r.get(0)).map_err(sql(&partial))?;
            let info = ShardInfo { shard, label: label.to_string(), base, base_digest: digest, base_max_run };
            c.execute(
                "INSERT OR REPLACE INTO meta(key, value) VALUES (?1, ?2)",
                params![SHARD_META, serde_json::to_string(&info).expect("shard info serialises")],
            )
            .map_err(sql(&partial))?;
            c.execute("DELETE FROM meta WHERE key LIKE 'shard_keys:%'", []).map_err(sql(&partial))?;
        }
        fs::rename(&partial, &index).map_err(|e| StoreError::io(&index, e))?;
        blob::sync_dir(root);
        Store::open(root, options)
    }

    /// Records, in a shard store, every item key of `stage` (all shards', not only this one's):
    /// the merge of all N shards removes the main store's heads of items not among them.
    pub fn record_shard_keys(&self, stage: &str, keys: &[String]) -> Result<()> {
        if self.shard.is_none() {
            return Err(StoreError::Invalid(format!("{}: not a shard store", self.root.display())));
        }
        let json = serde_json::to_string(keys).expect("keys serialise");
        self.with_conn(|c| {
            c.execute(
                "INSERT OR REPLACE INTO meta(key, value) VALUES (?1, ?2)",
                params![format!("{KEYS_META}{stage}"), json],
            )
            .map(|_| ())
        })
    }

    /// Merges shard stores into this (the main) store; see the module docs. `expected` gives
    /// every stage's current identity: a shard item made with another config or code version is
    /// refused. Everything is checked before anything is written; refusals name the shard store.
    pub fn merge_shards(&self, roots: &[PathBuf], expected: &BTreeMap<String, StageIdentity>) -> Result<MergeReport> {
        if self.read_only {
            return Err(StoreError::Invalid(format!("{}: store opened read-only", self.root.display())));
        }
        if self.shard.is_some() {
            return Err(StoreError::Invalid(format!(
                "{}: is a shard store; merge into the main store",
                self.root.display()
            )));
        }
        let main_heads: BTreeMap<(String, String), String> = self.with_conn(|c| {
            let mut st = c.prepare("SELECT stage, item, fingerprint, config_hash, code_version, run_id FROM heads")?;
            let rows = st.query_map([], head_from_row)?;
            rows.map(|h| h.map(|h| ((h.stage, h.item), h.fingerprint))).collect()
        })?;
        let shards = roots.iter().map(|r| read_shard(r, &self.options)).collect::<Result<Vec<_>>>()?;

        // Everything the shards bring, checked. Keyed by (stage, item).
        let mut incoming: BTreeMap<(String, String), Incoming> = BTreeMap::new();
        for s in &shards {
            for h in &s.heads {
                let id = expected.get(&h.stage).ok_or_else(|| {
                    shard_err(&s.root, format!("holds items of stage '{}', which no merge knows", h.stage))
                })?;
                if h.code_version != id.code_version || h.config_hash != id.config_hash {
                    let why = if h.code_version != id.code_version {
                        format!("code version {} (this build: {})", h.code_version, id.code_version)
                    } else {
                        let old = s.store.run(h.run_id)?.map(|r| r.config_json).unwrap_or_default();
                        format!("another config ({})", crate::config_diff(&old, &id.config_json).join(", "))
                    };
                    return Err(shard_err(
                        &s.root,
                        format!(
                            "{} item '{}' was computed with {why}; rerun the shard with the current config, or merge with the config it was run with",
                            h.stage, h.item
                        ),
                    ));
                }
                let key = (h.stage.clone(), h.item.clone());
                if let Some(prev) = incoming.get(&key) {
                    if prev.head.fingerprint != h.fingerprint {
                        return Err(shard_err(
                            &s.root,
                            format!(
                                "{} item '{}' differs from the one in {} (fingerprints {} and {}): shards of different runs",
                                h.stage,
                                h.item,
                                prev.root.display(),
                                &h.fingerprint[..12],
                                &prev.head.fingerprint[..12]
                            ),
                        ));
                    }
                    continue;
                }
                if main_heads.get(&key) == Some(&h.fingerprint) {
                    continue; // merged before, or reused an item the main store already pointed at
                }
                let in_main = self.item(&h.fingerprint)?.is_some();
                let content = if in_main { None } else { Some(ItemContent::read(&s.store, &h.fingerprint)?) };
                let lineage = s.store.lineage(&h.fingerprint)?;
                incoming.insert(key, Incoming { head: h.clone(), root: s.root.clone(), lineage, content });
            }
        }
        // Inputs must be what the main store (after this merge) holds.
        for inc in incoming.values() {
            for (st, it, fp) in &inc.lineage {
                let key = (st.clone(), it.clone());
                let now = incoming.get(&key).map(|i| &i.head.fingerprint).or_else(|| main_heads.get(&key));
                if now != Some(fp) {
                    return Err(shard_err(
                        &inc.root,
                        format!(
                            "{} item '{}' was computed from {st}/{it} {} but the main store holds {}: the main store changed after the shard was made; rerun the shard",
                            inc.head.stage,
                            inc.head.item,
                            &fp[..12.min(fp.len())],
                            now.map(|f| &f[..12.min(f.len())]).unwrap_or("none")
                        ),
                    ));
                }
            }
        }

        // Which stages each shard ran, and whether all N shards of a stage are here.
        let mut report = MergeReport::default();
        let mut ran: BTreeMap<String, Vec<&ShardRead>> = BTreeMap::new();
        for s in &shards {
            for stage in s.runs.keys() {
                if !expected.contains_key(stage) {
                    return Err(shard_err(&s.root, format!("ran stage '{stage}', which no merge knows")));
                }
                ran.entry(stage.clone()).or_default().push(s);
            }
        }
        let mut retain: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (stage, list) in &ran {
            let count = list[0].info.shard.count;
            let indices: BTreeSet<usize> =
                list.iter().filter(|s| s.info.shard.count == count).map(|s| s.info.shard.index).collect();
            let keys: Vec<Option<&Vec<String>>> = list.iter().map(|s| s.keys.get(stage)).collect();
            let same_keys = keys.iter().all(|k| k.is_some() && *k == keys[0]);
            let complete = indices.len() == count && list.len() == count && same_keys;
            let entry = report.stages.entry(stage.clone()).or_default();
            entry.shards = list.len();
            entry.complete = complete;
            if complete {
                retain.insert(stage.clone(), keys[0].expect("checked").iter().cloned().collect());
            }
        }

        // Blobs first (verified copies), then the rows in one transaction.
        let mut copied = BTreeSet::new();
        for inc in incoming.values() {
            let Some(content) = &inc.content else { continue };
            let shard_blobs = inc.root.join("blobs");
            for a in &content.artifacts {
                let dest = blob::blob_path(&self.blob_dir, &a.blob);
                if copied.contains(&a.blob) || dest.exists() {
                    continue;
                }
                let src = blob::blob_path(&shard_blobs, &a.blob);
                let bytes = copy_verified(&src, &dest, &self.tmp_dir, &a.blob).map_err(|e| {
                    shard_err(
                        &inc.root,
                        format!(
                            "artifact '{}' of {} item '{}': {e}; rerun the shard (remove its folder first)",
                            a.name, inc.head.stage, inc.head.item
                        ),
                    )
                })?;
                copied.insert(a.blob.clone());
                let e = report.stages.entry(inc.head.stage.clone()).or_default();
                e.blobs += 1;
                e.bytes += bytes;
            }
        }

        let tables = all_tables();
        let pid = std::process::id();
        let mut gone = None;
        self.with_conn(|c| {
            let tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
            let mut run_of: BTreeMap<String, i64> = BTreeMap::new();
            let mut stages: BTreeSet<String> = incoming.keys().map(|(s, _)| s.clone()).collect();
            for stage in ran.keys() {
                let last: Option<RunInfo> = tx
                    .query_row(
                        &format!("{} WHERE stage = ?1 AND status = 'ok' ORDER BY id DESC LIMIT 1", crate::RUN_SELECT),
                        [stage],
                        run_from_row,
                    )
                    .optional()?;
                let id = &expected[stage];
                let removes = retain.get(stage).is_some_and(|keep| {
                    main_heads.keys().any(|(s, i)| s == stage && !keep.contains(i))
                });
                if removes || last.is_none_or(|r| r.config_hash != id.config_hash || r.code_version != id.code_version) {
                    stages.insert(stage.clone());
                }
            }
            for stage in &stages {
                let id = &expected[stage];
                let heads = incoming.keys().filter(|(s, _)| s == stage).count() as i64;
                let new =
                    incoming.iter().filter(|((s, _), inc)| s == stage && inc.content.is_some()).count() as i64;
                tx.execute(
                    "INSERT INTO runs(stage, code_version, config_hash, config_json, pid, threads, status, finished_at,
                       items_total, items_computed, items_cached, wall_ms)
                     VALUES (?1, ?2, ?3, ?4, ?5, 0, 'ok', strftime('%Y-%m-%dT%H:%M:%fZ','now'), ?6, ?7, ?8, 0)",
                    params![stage, id.code_version, id.config_hash, id.config_json, pid, heads, new, heads - new],
                )?;
                run_of.insert(stage.clone(), tx.last_insert_rowid());
            }
            for ((stage, item), inc) in &incoming {
                let run_id = run_of[stage];
                let label = shards
                    .iter()
                    .find(|s| s.root == inc.root)
                    .map(|s| format!("merged from shard {} ({})", s.info.shard, s.root.display()))
                    .unwrap_or_default();
                let mut action = "cached";
                if let Some(content) = &inc.content {
                    for a in &content.artifacts {
                        if !blob::blob_path(&self.blob_dir, &a.blob).exists() {
                            gone = Some(StoreError::BlobGone { hash: a.blob.clone(), name: a.name.clone() });
                            return Ok(());
                        }
                    }
                    let i = &content.item;
                    let inserted = tx.execute(
                        "INSERT OR IGNORE INTO items(fingerprint, stage, item, run_id, status, message, compute_ms, created_at)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                        params![i.fingerprint, i.stage, i.item, run_id, i.status, i.message, i.compute_ms, i.created_at],
                    )?;
                    action = if i.status == "skipped" { "skipped" } else { "computed" };
                    if inserted == 1 {
                        report.stages.entry(stage.clone()).or_default().new_items += 1;
                        for a in &content.artifacts {
                            insert_artifact_tx(&tx, &a.fingerprint, &a.name, &a.blob, &a.dtype, &a.shape, a.bytes)?;
                        }
                        insert_lineage_tx(&tx, &i.fingerprint, &inc.lineage)?;
                        for ((table, columns, _), rows) in tables.iter().zip(&content.records) {
                            if rows.is_empty() {
                                continue;
                            }
                            let mut st = tx.prepare_cached(&record_insert_sql(table, columns))?;
                            for row in rows {
                                st.execute(rusqlite::params_from_iter(row.iter()))?;
                            }
                        }
                    }
                }
                let h = &inc.head;
                set_head_tx(&tx, stage, item, &h.fingerprint, &h.config_hash, h.code_version, run_id)?;
                log_event_tx(&tx, run_id, stage, item, &h.fingerprint, action, &label, 0)?;
                report.stages.entry(stage.clone()).or_default().heads += 1;
            }
            for (stage, keep) in &retain {
                let mut n = 0;
                for (s, i) in main_heads.keys() {
                    if s == stage && !keep.contains(i) {
                        n += tx.execute("DELETE FROM heads WHERE stage = ?1 AND item = ?2", [s, i])?;
                    }
                }
                report.stages.entry(stage.clone()).or_default().heads_removed = n;
            }
            tx.commit()
        })?;
        match gone {
            Some(e) => Err(e),
            None => Ok(report),
        }
    }
}

/// A shard store as the merge reads it.
struct ShardRead {
    root: PathBuf,
    store: Store,
    info: ShardInfo,
    /// Heads the shard's own runs set.
    heads: Vec<Head>,
    /// The shard's last run of each stage it ran (all finished).
    runs: BTreeMap<String, RunInfo>,
    /// Every item key of each stage, as the shard's run recorded them.
    keys: BTreeMap<String, Vec<String>>,
}

fn read_shard(root: &Path, options: &StoreOptions) -> Result<ShardRead> {
    if !root.join(INDEX_FILE).is_file() {
        return Err(shard_err(
            root,
            format!("no {INDEX_FILE} here: not a store (shard stores are made by a stage run with --shard)"),
        ));
    }
    let store = Store::open_read_only(root, options).map_err(|e| shard_err(root, e))?;
    let info = store.shard.clone().ok_or_else(|| {
        shard_err(root, "not a shard store (its index names no shard; stage runs with --shard make them)")
    })?;
    let version = store.with_conn(|c| schema::current_version(c))?;
    if version != SCHEMA_VERSION {
        return Err(shard_err(root, format!("index format version {version}, this build merges {SCHEMA_VERSION}")));
    }
    let runs_after: Vec<RunInfo> = store.with_conn(|c| {
        let mut st = c.prepare(&format!("{} WHERE id > ?1 ORDER BY id", crate::RUN_SELECT))?;
        let rows = st.query_map([info.base_max_run], run_from_row)?;
        rows.collect()
    })?;
    if runs_after.is_empty() {
        return Err(shard_err(
            root,
            "has no run of its own: its job did not run, or was killed before starting; rerun it",
        ));
    }
    let mut runs: BTreeMap<String, RunInfo> = BTreeMap::new();
    for r in runs_after {
        runs.insert(r.stage.clone(), r);
    }
    for r in runs.values() {
        if r.status != "ok" {
            let state = match r.status.as_str() {
                "running" if store_pid_alive(&store, r.id)? => "is still running".to_string(),
                "running" | "interrupted" => "was interrupted".to_string(),
                _ => format!("failed ({})", r.error.clone().unwrap_or_default()),
            };
            return Err(shard_err(
                root,
                format!("its last run of stage {} (run {}) {state}; rerun the shard, then merge", r.stage, r.id),
            ));
        }
    }
    let heads: Vec<Head> = store.with_conn(|c| {
        let mut st = c.prepare(
            "SELECT stage, item, fingerprint, config_hash, code_version, run_id FROM heads WHERE run_id > ?1 ORDER BY stage, item",
        )?;
        let rows = st.query_map([info.base_max_run], head_from_row)?;
        rows.collect()
    })?;
    let keys: BTreeMap<String, Vec<String>> = store.with_conn(|c| {
        let mut st = c.prepare("SELECT key, value FROM meta WHERE key LIKE 'shard_keys:%'")?;
        let rows = st.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))?;
        let mut out = BTreeMap::new();
        for row in rows {
            let (k, v) = row?;
            if let Ok(list) = serde_json::from_str::<Vec<String>>(&v) {
                out.insert(k[KEYS_META.len()..].to_string(), list);
            }
        }
        Ok(out)
    })?;
    Ok(ShardRead { root: root.to_path_buf(), store, info, heads, runs, keys })
}

fn store_pid_alive(store: &Store, run_id: i64) -> Result<bool> {
    let pid: i64 = store.with_conn(|c| c.query_row("SELECT pid FROM runs WHERE id = ?1", [run_id], |r| r.get(0)))?;
    Ok(process_alive(pid) && pid != std::process::id() as i64)
}

struct Incoming {
    head: Head,
    root: PathBuf,
    lineage: Vec<(String, String, String)>,
    /// The item's rows, when the main store does not hold it yet.
    content: Option<ItemContent>,
}

struct ItemContent {
    item: ItemInfo,
    artifacts: Vec<crate::ArtifactInfo>,
    /// Rows of every typed table (in [`all_tables`] order), fingerprint first.
    records: Vec<Vec<Vec<Value>>>,
}

impl ItemContent {
    fn read(store: &Store, fingerprint: &str) -> Result<ItemContent> {
        let item = store
            .with_conn(|c| {
                c.query_row(
                    "SELECT fingerprint, stage, item, run_id, status, message, compute_ms, created_at FROM items WHERE fingerprint = ?1",
                    [fingerprint],
                    item_from_row,
                )
                .optional()
            })?
            .ok_or_else(|| shard_err(store.root(), format!("a head names item {fingerprint}, which is not stored")))?;
        let artifacts = store.artifacts(fingerprint)?;
        let mut records = Vec::new();
        for (table, columns, _) in all_tables() {
            let rows: Vec<Vec<Value>> = store.with_conn(|c| {
                let mut st = c.prepare_cached(&format!(
                    "SELECT fingerprint, {} FROM {table} WHERE fingerprint = ?1 ORDER BY rowid",
                    columns.join(", ")
                ))?;
                let n = columns.len() + 1;
                let rows = st.query_map([fingerprint], |r| (0..n).map(|i| r.get::<_, Value>(i)).collect())?;
                rows.collect()
            })?;
            records.push(rows);
        }
        Ok(ItemContent { item, artifacts, records })
    }
}

/// Copies a blob file into `tmp_dir`, verifies it against `hash` and renames it to `dest`.
/// Returns its size. The destination appears only verified and complete.
fn copy_verified(src: &Path, dest: &Path, tmp_dir: &Path, hash: &str) -> std::result::Result<u64, String> {
    if !src.is_file() {
        return Err(format!("blob {hash} is missing ({})", src.display()));
    }
    fs::create_dir_all(tmp_dir).map_err(|e| format!("{}: {e}", tmp_dir.display()))?;
    let (tmp, mut f) = blob::tempfile_in(tmp_dir).map_err(|e| e.to_string())?;
    let result = (|| {
        let mut input = fs::File::open(src).map_err(|e| format!("{}: {e}", src.display()))?;
        let n = std::io::copy(&mut input, &mut f).map_err(|e| format!("{}: {e}", tmp.display()))?;
        drop(f);
        blob::read_blob(&tmp, hash).map_err(|e| match e {
            StoreError::CorruptBlob { reason, .. } => format!("blob {} is damaged: {reason}", src.display()),
            other => format!("blob {}: {other}", src.display()),
        })?;
        let parent = dest.parent().expect("blob path has a parent");
        fs::create_dir_all(parent).map_err(|e| format!("{}: {e}", parent.display()))?;
        fs::rename(&tmp, dest).map_err(|e| format!("{}: {e}", dest.display()))?;
        Ok(n)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}
