//! The artifact store, the only crate that touches the cache folder and its SQLite index.
//!
//! Layout of a store folder:
//! - `index.sqlite` — runs, items (one per fingerprint), their artifacts and lineage, the head
//!   item of every `(stage, item)` and the typed record tables (see [`records`]);
//! - `blobs/ab/cdef…` — content-addressed, zstd-compressed arrays (see [`blob`]);
//! - `tmp/` — blobs being written; renamed into `blobs/` only when complete (and synced, if configured).
//!
//! An item becomes visible only when its index rows commit, in one transaction, after every blob
//! it names is in place: a killed process leaves at most unreferenced blobs and temp files, which
//! [`Store::gc`] removes.

pub mod blob;
pub mod fingerprint;
pub mod records;
mod schema;
pub mod shard;

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use rusqlite::{Connection, OpenFlags, OptionalExtension, TransactionBehavior, params};

pub use blob::{Array, DType, Element, RawArray};
pub use fingerprint::{FingerprintBuilder, canonical_json, config_diff, config_hash};
pub use records::{AnyRecord, Record};
pub use schema::SCHEMA_VERSION;
pub use shard::{MergeReport, Shard, ShardInfo, StageIdentity, StageMerge};

/// Name of the index database inside a store folder.
pub const INDEX_FILE: &str = "index.sqlite";

/// Everything that can go wrong in the store. Every variant names the file or artifact concerned.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: cache folder is not writable: {source}")]
    NotWritable { path: PathBuf, source: std::io::Error },
    #[error(
        "{path}: {what} format version {found} is newer than this build supports ({supported}); use a newer rightplace or another cache folder"
    )]
    NewerFormat { path: PathBuf, what: &'static str, found: u32, supported: u32 },
    #[error("{path}: corrupt blob: {reason}")]
    CorruptBlob { path: PathBuf, reason: String },
    #[error(
        "artifact '{name}' of {stage} item '{item}' ({path}) is corrupt: {reason}; rerun stage {stage} to recompute it"
    )]
    CorruptArtifact { stage: String, item: String, name: String, path: PathBuf, reason: String },
    #[error("{path}: no store here (no {INDEX_FILE})")]
    NoStore { path: PathBuf },
    #[error("{0}")]
    Missing(String),
    #[error("{0}")]
    Invalid(String),
    #[error("{path}: database: {source}")]
    Sqlite { path: PathBuf, source: rusqlite::Error },
    /// A blob an item is about to name is not there (never written, or removed after it was).
    #[error("blob {hash} of artifact '{name}' is not in the store (not written, or removed before its commit)")]
    BlobGone { hash: String, name: String },
    #[error(
        "{path}: the index database is damaged ({details}); `rp-inspect check` lists the problems; move the cache folder away and rerun the stages"
    )]
    DamagedIndex { path: PathBuf, details: String },
}

impl StoreError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        StoreError::Io { path: path.to_path_buf(), source }
    }
}

pub type Result<T, E = StoreError> = std::result::Result<T, E>;

/// Knobs of the store, from the `[store]` section of `pipeline.toml`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoreOptions {
    /// zstd level of blob payloads.
    pub zstd_level: i32,
    /// How long a writer waits for another process's lock before failing.
    pub busy_timeout_ms: u64,
    /// Re-verify the checksums of a cached item's blobs before reusing it.
    pub verify_cached: bool,
    /// fsync every blob before it is renamed into place. Only power loss needs it: a killed
    /// process never leaves a half-written blob visible either way, and a blob damaged by a
    /// crash of the machine fails its checksum and is recomputed.
    pub sync_blobs: bool,
}

impl Default for StoreOptions {
    fn default() -> Self {
        StoreOptions { zstd_level: 3, busy_timeout_ms: 60_000, verify_cached: true, sync_blobs: false }
    }
}

/// One row of `artifacts`.
#[derive(Clone, Debug, PartialEq)]
pub struct ArtifactInfo {
    pub fingerprint: String,
    pub name: String,
    pub blob: String,
    pub dtype: String,
    pub shape: Vec<usize>,
    pub bytes: u64,
}

/// One row of `items`.
#[derive(Clone, Debug, PartialEq)]
pub struct ItemInfo {
    pub fingerprint: String,
    pub stage: String,
    pub item: String,
    pub run_id: i64,
    pub status: String,
    pub message: Option<String>,
    pub compute_ms: i64,
    pub created_at: String,
}

/// One row of `heads`: the item currently standing for `(stage, item)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Head {
    pub stage: String,
    pub item: String,
    pub fingerprint: String,
    pub config_hash: String,
    pub code_version: u32,
    pub run_id: i64,
}

/// One row of `runs`.
#[derive(Clone, Debug, PartialEq)]
pub struct RunInfo {
    pub id: i64,
    pub stage: String,
    pub code_version: u32,
    pub config_hash: String,
    pub config_json: String,
    pub started_at: String,
    pub finished_at: Option<String>,
    pub status: String,
    pub items_total: i64,
    pub items_computed: i64,
    pub items_cached: i64,
    pub items_skipped: i64,
    pub items_failed: i64,
    pub wall_ms: Option<i64>,
    pub error: Option<String>,
}

/// Totals of a finished run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunCounts {
    pub total: usize,
    pub computed: usize,
    pub cached: usize,
    pub skipped: usize,
    pub failed: usize,
}

/// Outcome of one item as committed.
#[derive(Clone, Debug, PartialEq)]
pub enum ItemStatus {
    Ok,
    /// A recorded skip (bad input for this item, configured to skip rather than fail).
    Skipped(String),
}

/// Everything one computed item adds to the index, committed in one transaction.
#[derive(Clone, Debug)]
pub struct ItemCommit {
    pub stage: String,
    pub item: String,
    pub fingerprint: String,
    pub run_id: i64,
    pub config_hash: String,
    pub code_version: u32,
    pub status: ItemStatus,
    pub compute_ms: u64,
    /// `(name, blob hash, raw array header)` of every blob already written with [`Store::put_blob`].
    pub artifacts: Vec<(String, String, DType, Vec<usize>)>,
    /// `(stage, item, fingerprint)` of every input.
    pub inputs: Vec<(String, String, String)>,
    pub records: Vec<AnyRecord>,
    pub reason: String,
}

/// Result of [`Store::gc`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GcReport {
    pub blobs_removed: usize,
    pub bytes_removed: u64,
    pub temp_files_removed: usize,
    pub items_removed: usize,
}

/// An open store folder.
pub struct Store {
    root: PathBuf,
    blob_dir: PathBuf,
    tmp_dir: PathBuf,
    db_path: PathBuf,
    options: StoreOptions,
    conn: Mutex<Connection>,
    read_only: bool,
    /// Set for a shard store ([`shard`]): which shard, of which main store.
    shard: Option<ShardInfo>,
    /// A shard store's main store's blobs, read where the shard has no copy.
    base_blob_dir: Option<PathBuf>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store").field("root", &self.root).finish()
    }
}

pub(crate) fn sql(path: &Path) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
    move |source| StoreError::Sqlite { path: path.to_path_buf(), source }
}

/// How long after a blob file's last change its verification must be for the record of it to be
/// trusted (2 s: coarser than any file system's timestamp tick).
pub const RACY_MARGIN_NS: i64 = 2_000_000_000;

/// What `verified_blobs` compares of a blob file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FileState {
    size: i64,
    mtime_ns: i64,
    ctime_ns: i64,
    ino: i64,
    dev: i64,
}

impl FileState {
    fn of(path: &Path) -> Option<FileState> {
        use std::os::unix::fs::MetadataExt;
        let m = fs::metadata(path).ok()?;
        let ns = |s: i64, n: i64| s.saturating_mul(1_000_000_000).saturating_add(n);
        Some(FileState {
            size: m.len() as i64,
            mtime_ns: ns(m.mtime(), m.mtime_nsec()),
            ctime_ns: ns(m.ctime(), m.ctime_nsec()),
            ino: m.ino() as i64,
            dev: m.dev() as i64,
        })
    }
}

impl Store {
    /// Opens the store at `root`, creating it if needed. Refuses a store of a newer format
    /// without writing anything to it, and a folder it cannot write to.
    pub fn open(root: &Path, options: &StoreOptions) -> Result<Store> {
        if cfg!(target_endian = "big") {
            return Err(StoreError::Invalid(
                "the store format is little-endian; big-endian hosts are not supported".into(),
            ));
        }
        let db_path = root.join(INDEX_FILE);
        if db_path.exists() {
            let ro = Connection::open_with_flags(&db_path, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(sql(&db_path))?;
            ro.busy_timeout(Duration::from_millis(options.busy_timeout_ms)).map_err(sql(&db_path))?;
            let found = schema::current_version(&ro).map_err(sql(&db_path))?;
            if found > SCHEMA_VERSION {
                return Err(StoreError::NewerFormat { path: db_path, what: "index", found, supported: SCHEMA_VERSION });
            }
        }
        let blob_dir = root.join("blobs");
        let tmp_dir = root.join("tmp");
        for d in [root, &blob_dir, &tmp_dir] {
            fs::create_dir_all(d).map_err(|source| StoreError::NotWritable { path: d.to_path_buf(), source })?;
        }
        let probe = tmp_dir.join(format!("probe-{}", std::process::id()));
        fs::write(&probe, b"probe").map_err(|source| StoreError::NotWritable { path: root.to_path_buf(), source })?;
        let _ = fs::remove_file(&probe);

        // Several processes may create the same store at once; SQLite then reports "busy"
        // without waiting while the first one switches the file to WAL and writes the schema, so
        // opening is retried until the busy timeout.
        let deadline = std::time::Instant::now() + Duration::from_millis(options.busy_timeout_ms);
        let conn = loop {
            match open_index(&db_path, options) {
                Ok(c) => break c,
                Err(StoreError::Sqlite { source, .. }) if is_busy(&source) && std::time::Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => return Err(e),
            }
        };
        let shard = shard::read_shard_info(&conn).map_err(sql(&db_path))?;
        Ok(Store {
            root: root.to_path_buf(),
            blob_dir,
            tmp_dir,
            db_path,
            options: options.clone(),
            conn: Mutex::new(conn),
            read_only: false,
            base_blob_dir: shard.as_ref().map(|s| s.base.join("blobs")),
            shard,
        })
    }

    /// Opens an existing store for reading only: nothing is created or written in the cache
    /// folder (no probe file, no folders, no schema migration), so a cache on a full disk or a
    /// read-only medium can still be inspected. Writing through it fails.
    pub fn open_read_only(root: &Path, options: &StoreOptions) -> Result<Store> {
        if cfg!(target_endian = "big") {
            return Err(StoreError::Invalid(
                "the store format is little-endian; big-endian hosts are not supported".into(),
            ));
        }
        let db_path = root.join(INDEX_FILE);
        if !db_path.is_file() {
            return Err(StoreError::NoStore { path: root.to_path_buf() });
        }
        let conn = open_index_read_only(&db_path, options)?;
        let found = schema::current_version(&conn).map_err(sql(&db_path))?;
        if found > SCHEMA_VERSION {
            return Err(StoreError::NewerFormat { path: db_path, what: "index", found, supported: SCHEMA_VERSION });
        }
        let shard = shard::read_shard_info(&conn).map_err(sql(&db_path))?;
        Ok(Store {
            root: root.to_path_buf(),
            blob_dir: root.join("blobs"),
            tmp_dir: root.join("tmp"),
            db_path,
            options: options.clone(),
            conn: Mutex::new(conn),
            read_only: true,
            base_blob_dir: shard.as_ref().map(|s| s.base.join("blobs")),
            shard,
        })
    }

    /// Whether this store was opened with [`Store::open_read_only`].
    pub fn is_read_only(&self) -> bool {
        self.read_only
    }

    /// Opens an existing store; an error if there is none at `root`.
    pub fn open_existing(root: &Path, options: &StoreOptions) -> Result<Store> {
        if !root.join(INDEX_FILE).exists() {
            return Err(StoreError::NoStore { path: root.to_path_buf() });
        }
        Store::open(root, options)
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn options(&self) -> &StoreOptions {
        &self.options
    }

    /// Path of the index database.
    pub fn db_path(&self) -> &Path {
        &self.db_path
    }

    /// Path of a blob file (in a shard store: its own copy, else the main store's).
    pub fn blob_path(&self, hash: &str) -> PathBuf {
        let own = blob::blob_path(&self.blob_dir, hash);
        if let Some(base) = &self.base_blob_dir
            && !own.exists()
        {
            let theirs = blob::blob_path(base, hash);
            if theirs.exists() {
                return theirs;
            }
        }
        own
    }

    fn with_conn<T>(&self, f: impl FnOnce(&mut Connection) -> rusqlite::Result<T>) -> Result<T> {
        let mut conn = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut conn).map_err(sql(&self.db_path))
    }

    /// Writes a blob (no index row yet) and returns its hash.
    pub fn put_blob(&self, raw: &RawArray) -> Result<String> {
        if self.read_only {
            return Err(StoreError::Invalid(format!("{}: store opened read-only", self.root.display())));
        }
        if let Some(base) = &self.base_blob_dir {
            // A shard store does not copy what its main store already holds.
            let hex = raw.checksum().to_hex().to_string();
            if blob::blob_path(base, &hex).exists() {
                return Ok(hex);
            }
        }
        blob::write_blob(&self.blob_dir, &self.tmp_dir, raw, self.options.zstd_level, self.options.sync_blobs)
    }

    /// Reads and verifies a blob by hash.
    pub fn get_blob(&self, hash: &str) -> Result<RawArray> {
        blob::read_blob(&self.blob_path(hash), hash)
    }

    /// Starts a run of `stage`; rows of dead processes' runs still marked running become
    /// `interrupted`.
    pub fn begin_run(
        &self,
        stage: &str,
        code_version: u32,
        config_hash: &str,
        config_json: &str,
        threads: usize,
    ) -> Result<i64> {
        // A damaged index is refused before a stage writes into it (the quick check reads every
        // page once; `check_consistency` runs the full integrity check).
        let damage = self.with_conn(|c| integrity_problems(c, "quick_check"))?;
        if !damage.is_empty() {
            return Err(StoreError::DamagedIndex { path: self.db_path.clone(), details: summarise(&damage) });
        }
        let stale = self.with_conn(|c| {
            let mut st = c.prepare("SELECT id, pid FROM runs WHERE status = 'running'")?;
            let rows = st.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))?;
            rows.collect::<rusqlite::Result<Vec<_>>>()
        })?;
        for (id, pid) in stale {
            if !process_alive(pid) {
                self.with_conn(|c| {
                    c.execute(
                        "UPDATE runs SET status = 'interrupted', finished_at = strftime('%Y-%m-%dT%H:%M:%fZ','now')
                         WHERE id = ?1 AND status = 'running'",
                        [id],
                    )
                })?;
            }
        }
        self.with_conn(|c| {
            c.execute(
                "INSERT INTO runs(stage, code_version, config_hash, config_json, pid, threads, status)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, 'running')",
                params![stage, code_version, config_hash, config_json, std::process::id(), threads as i64],
            )?;
            Ok(c.last_insert_rowid())
        })
    }

    /// Closes a run with its totals; `error` set means it failed.
    pub fn finish_run(&self, run_id: i64, counts: RunCounts, wall_ms: u64, error: Option<&str>) -> Result<()> {
        self.with_conn(|c| {
            c.execute(
                "UPDATE runs SET status = ?2, finished_at = strftime('%Y-%m-%dT%H:%M:%fZ','now'),
                   items_total = ?3, items_computed = ?4, items_cached = ?5, items_skipped = ?6, items_failed = ?7,
                   wall_ms = ?8, error = ?9 WHERE id = ?1",
                params![
                    run_id,
                    if error.is_some() { "failed" } else { "ok" },
                    counts.total as i64,
                    counts.computed as i64,
                    counts.cached as i64,
                    counts.skipped as i64,
                    counts.failed as i64,
                    wall_ms as i64,
                    error
                ],
            )
            .map(|_| ())
        })
    }

    /// The item stored under a fingerprint, if any.
    pub fn item(&self, fingerprint: &str) -> Result<Option<ItemInfo>> {
        self.with_conn(|c| {
            c.query_row(
                "SELECT fingerprint, stage, item, run_id, status, message, compute_ms, created_at FROM items WHERE fingerprint = ?1",
                [fingerprint],
                item_from_row,
            )
            .optional()
        })
    }

    /// Items of a stage (all fingerprints ever committed), newest first.
    pub fn items_of_stage(&self, stage: &str) -> Result<Vec<ItemInfo>> {
        self.with_conn(|c| {
            let mut st = c.prepare(
                "SELECT fingerprint, stage, item, run_id, status, message, compute_ms, created_at FROM items
                 WHERE stage = ?1 ORDER BY created_at DESC, item",
            )?;
            let rows = st.query_map([stage], item_from_row)?;
            rows.collect()
        })
    }

    /// The head of `(stage, item)`.
    pub fn head(&self, stage: &str, item: &str) -> Result<Option<Head>> {
        self.with_conn(|c| {
            c.query_row(
                "SELECT stage, item, fingerprint, config_hash, code_version, run_id FROM heads WHERE stage = ?1 AND item = ?2",
                [stage, item],
                head_from_row,
            )
            .optional()
        })
    }

    /// All heads of a stage, ordered by item key.
    pub fn heads(&self, stage: &str) -> Result<Vec<Head>> {
        self.with_conn(|c| {
            let mut st = c.prepare(
                "SELECT stage, item, fingerprint, config_hash, code_version, run_id FROM heads WHERE stage = ?1 ORDER BY item",
            )?;
            let rows = st.query_map([stage], head_from_row)?;
            rows.collect()
        })
    }

    /// Stages that have heads, with their head count, by name.
    pub fn stages(&self) -> Result<Vec<(String, usize)>> {
        self.with_conn(|c| {
            let mut st = c.prepare("SELECT stage, COUNT(*) FROM heads GROUP BY stage ORDER BY stage")?;
            let rows = st.query_map([], |r| Ok((r.get(0)?, r.get::<_, i64>(1)? as usize)))?;
            rows.collect()
        })
    }

    /// Artifacts of an item, by name.
    pub fn artifacts(&self, fingerprint: &str) -> Result<Vec<ArtifactInfo>> {
        self.with_conn(|c| {
            let mut st = c.prepare(
                "SELECT fingerprint, name, blob, dtype, shape, bytes FROM artifacts WHERE fingerprint = ?1 ORDER BY name",
            )?;
            let rows = st.query_map([fingerprint], |r| {
                let shape: String = r.get(4)?;
                Ok(ArtifactInfo {
                    fingerprint: r.get(0)?,
                    name: r.get(1)?,
                    blob: r.get(2)?,
                    dtype: r.get(3)?,
                    shape: serde_json::from_str(&shape).unwrap_or_default(),
                    bytes: r.get::<_, i64>(5)? as u64,
                })
            })?;
            rows.collect()
        })
    }

    /// Inputs an item was made from: `(stage, item, fingerprint)`.
    pub fn lineage(&self, fingerprint: &str) -> Result<Vec<(String, String, String)>> {
        self.with_conn(|c| {
            let mut st = c.prepare(
                "SELECT input_stage, input_item, input_fingerprint FROM lineage WHERE fingerprint = ?1
                 ORDER BY input_stage, input_item",
            )?;
            let rows = st.query_map([fingerprint], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?;
            rows.collect()
        })
    }

    /// A run by id.
    pub fn run(&self, run_id: i64) -> Result<Option<RunInfo>> {
        self.with_conn(|c| c.query_row(&format!("{RUN_SELECT} WHERE id = ?1"), [run_id], run_from_row).optional())
    }

    /// The most recent runs, newest first, optionally of one stage.
    pub fn runs(&self, stage: Option<&str>, limit: usize) -> Result<Vec<RunInfo>> {
        self.with_conn(|c| {
            let mut st =
                c.prepare(&format!("{RUN_SELECT} WHERE (?1 IS NULL OR stage = ?1) ORDER BY id DESC LIMIT ?2"))?;
            let rows = st.query_map(params![stage, limit as i64], run_from_row)?;
            rows.collect()
        })
    }

    /// The most recent run of `stage` that finished successfully (status `ok`), whatever number
    /// of items it had: a stage that ran with no items has run.
    pub fn last_ok_run(&self, stage: &str) -> Result<Option<RunInfo>> {
        self.with_conn(|c| {
            c.query_row(
                &format!("{RUN_SELECT} WHERE stage = ?1 AND status = 'ok' ORDER BY id DESC LIMIT 1"),
                [stage],
                run_from_row,
            )
            .optional()
        })
    }

    /// Item events of a run: `(item, action, reason)`.
    pub fn run_events(&self, run_id: i64) -> Result<Vec<(String, String, String)>> {
        self.with_conn(|c| {
            let mut st = c.prepare("SELECT item, action, reason FROM item_events WHERE run_id = ?1 ORDER BY item")?;
            let rows = st.query_map([run_id], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?;
            rows.collect()
        })
    }

    /// Loads an artifact of an item, fully verified. A corrupt blob is an error naming the
    /// artifact and its path.
    pub fn load_raw(&self, fingerprint: &str, name: &str) -> Result<RawArray> {
        let (blob, stage, item): (String, String, String) = self
            .with_conn(|c| {
                c.query_row(
                    "SELECT a.blob, i.stage, i.item FROM artifacts a JOIN items i ON i.fingerprint = a.fingerprint
                     WHERE a.fingerprint = ?1 AND a.name = ?2",
                    [fingerprint, name],
                    |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
                )
                .optional()
            })?
            .ok_or_else(|| StoreError::Missing(format!("item {fingerprint} has no artifact '{name}'")))?;
        let path = self.blob_path(&blob);
        blob::read_blob(&path, &blob).inspect_err(|_| self.forget_verified(&blob)).map_err(|e| match e {
            StoreError::CorruptBlob { path, reason } => {
                StoreError::CorruptArtifact { stage, item, name: name.to_string(), path, reason }
            }
            StoreError::Io { path, source } if source.kind() == std::io::ErrorKind::NotFound => {
                StoreError::CorruptArtifact {
                    stage,
                    item,
                    name: name.to_string(),
                    path,
                    reason: "blob file is missing".into(),
                }
            }
            // A blob's version byte is covered by no checksum: an unknown version is as likely
            // a damaged byte as a newer writer, and the item can be recomputed either way.
            StoreError::NewerFormat { path, found, supported, .. } => StoreError::CorruptArtifact {
                stage,
                item,
                name: name.to_string(),
                path,
                reason: format!(
                    "blob format version {found} is unknown to this build (it reads versions up to {supported}): a damaged header, or a blob of a newer rightplace"
                ),
            },
            other => other,
        })
    }

    /// Loads a typed artifact of an item.
    pub fn load<T: Element>(&self, fingerprint: &str, name: &str) -> Result<Array<T>> {
        let raw = self.load_raw(fingerprint, name)?;
        raw.into_array::<T>()
            .map_err(|why| StoreError::Invalid(format!("artifact '{name}' of item {fingerprint}: {why}")))
    }

    /// Loads a typed artifact of the head of `(stage, item)`.
    pub fn load_head<T: Element>(&self, stage: &str, item: &str, name: &str) -> Result<Array<T>> {
        let head = self
            .head(stage, item)?
            .ok_or_else(|| StoreError::Missing(format!("stage {stage} has no item '{item}'; run {stage} first")))?;
        self.load(&head.fingerprint, name)
    }

    /// Loads an untyped artifact of the head of `(stage, item)`.
    pub fn load_head_raw(&self, stage: &str, item: &str, name: &str) -> Result<RawArray> {
        let head = self
            .head(stage, item)?
            .ok_or_else(|| StoreError::Missing(format!("stage {stage} has no item '{item}'; run {stage} first")))?;
        self.load_raw(&head.fingerprint, name)
    }

    /// Checks every blob of an item; the first problem found, naming the artifact and path.
    ///
    /// A blob is decoded and checksummed whole unless `verified_blobs` says it was verified
    /// whole before and its file is exactly as it was then (size, mtime, ctime, inode and
    /// device); so a cached rerun decodes only what changed on disk since. Like git's index, a
    /// file whose last change lies within [`RACY_MARGIN_NS`] of its verification is never taken
    /// on trust (a change in the same timestamp tick would leave its stat unchanged). A blob
    /// that fails to load later drops its record ([`Store::load_raw`]), so the stage that made
    /// it verifies it whole again. `rp-inspect check` never uses the records.
    pub fn verify_item(&self, fingerprint: &str) -> Result<()> {
        for a in self.artifacts(fingerprint)? {
            let path = self.blob_path(&a.blob);
            let before = FileState::of(&path);
            if before.is_some_and(|st| self.verified_as(&a.blob, &st)) {
                continue;
            }
            self.load_raw(fingerprint, &a.name)?;
            // Recorded only when the file did not change while it was read.
            if let Some(st) = before.filter(|st| FileState::of(&path).as_ref() == Some(st)) {
                self.remember_verified(&a.blob, &st);
            }
        }
        Ok(())
    }

    /// Whether `blob` was verified whole while its file was in state `st`, long enough after
    /// its last change.
    fn verified_as(&self, blob: &str, st: &FileState) -> bool {
        let row: Option<(i64, i64)> = self
            .with_conn(|c| {
                c.query_row(
                    "SELECT verified_ns, ctime_ns FROM verified_blobs
                     WHERE blob = ?1 AND size = ?2 AND mtime_ns = ?3 AND ctime_ns = ?4 AND ino = ?5 AND dev = ?6",
                    rusqlite::params![blob, st.size, st.mtime_ns, st.ctime_ns, st.ino, st.dev],
                    |r| Ok((r.get(0)?, r.get(1)?)),
                )
                .optional()
            })
            .ok()
            .flatten();
        row.is_some_and(|(verified, ctime)| verified.saturating_sub(ctime) >= RACY_MARGIN_NS)
    }

    /// Records that `blob` verified whole in state `st` (nothing on a read-only store, nothing
    /// when the file changed less than [`RACY_MARGIN_NS`] ago; a failure to record is ignored:
    /// the blob is then verified whole again next time).
    fn remember_verified(&self, blob: &str, st: &FileState) {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
        if self.read_only || now.saturating_sub(st.ctime_ns) < RACY_MARGIN_NS {
            return;
        }
        let _ = self.with_conn(|c| {
            c.execute(
                "INSERT OR REPLACE INTO verified_blobs(blob, size, mtime_ns, ctime_ns, ino, dev, verified_ns)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                rusqlite::params![blob, st.size, st.mtime_ns, st.ctime_ns, st.ino, st.dev, now],
            )
        });
    }

    /// Forgets that `blob` verified (it just failed to load); ignored on a read-only store.
    fn forget_verified(&self, blob: &str) {
        if !self.read_only {
            let _ = self.with_conn(|c| c.execute("DELETE FROM verified_blobs WHERE blob = ?1", [blob]));
        }
    }

    /// Forgets a stored item whose blobs failed verification: deletes the blob files that do not
    /// verify, the item's rows (artifacts, lineage, records cascade) and heads naming it, so the
    /// item can be computed and committed afresh.
    pub fn discard_item(&self, fingerprint: &str) -> Result<()> {
        for a in self.artifacts(fingerprint)? {
            let path = self.blob_path(&a.blob);
            if path.exists() && blob::read_blob(&path, &a.blob).is_err() {
                fs::remove_file(&path).map_err(|e| StoreError::io(&path, e))?;
            }
        }
        self.with_conn(|c| {
            let tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
            tx.execute("DELETE FROM heads WHERE fingerprint = ?1", [fingerprint])?;
            tx.execute("DELETE FROM items WHERE fingerprint = ?1", [fingerprint])?;
            tx.commit()
        })
    }

    /// Commits a computed item: its row, artifacts, lineage, records and head, in one
    /// transaction. An item whose fingerprint is already stored (another process made it) only
    /// moves the head.
    pub fn commit_item(&self, commit: &ItemCommit) -> Result<()> {
        let mut gone = None;
        let r = self.with_conn(|c| {
            let tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
            // Blobs must be in place before any row names them. Checked inside the transaction:
            // `gc` deletes only while holding the same write lock, so a blob found here stays
            // until the rows naming it are committed.
            for (name, hash, _, _) in &commit.artifacts {
                if !self.blob_path(hash).exists() {
                    gone = Some(StoreError::BlobGone { hash: hash.clone(), name: name.clone() });
                    return Ok(());
                }
            }
            let (status, message) = match &commit.status {
                ItemStatus::Ok => ("ok", None),
                ItemStatus::Skipped(m) => ("skipped", Some(m.as_str())),
            };
            let inserted = tx.execute(
                "INSERT OR IGNORE INTO items(fingerprint, stage, item, run_id, status, message, compute_ms)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![
                    commit.fingerprint,
                    commit.stage,
                    commit.item,
                    commit.run_id,
                    status,
                    message,
                    commit.compute_ms as i64
                ],
            )?;
            if inserted == 1 {
                for (name, hash, dtype, shape) in &commit.artifacts {
                    let bytes = shape.iter().product::<usize>() * dtype.size();
                    insert_artifact_tx(&tx, &commit.fingerprint, name, hash, dtype.name(), shape, bytes as u64)?;
                }
                insert_lineage_tx(&tx, &commit.fingerprint, &commit.inputs)?;
                for r in &commit.records {
                    let (table, columns, mut values) = r.table_columns_values();
                    values.insert(0, rusqlite::types::Value::Text(commit.fingerprint.clone()));
                    tx.prepare_cached(&record_insert_sql(table, columns))?
                        .execute(rusqlite::params_from_iter(values))?;
                }
            }
            set_head_tx(
                &tx,
                &commit.stage,
                &commit.item,
                &commit.fingerprint,
                &commit.config_hash,
                commit.code_version,
                commit.run_id,
            )?;
            let action = if matches!(commit.status, ItemStatus::Skipped(_)) { "skipped" } else { "computed" };
            log_event_tx(
                &tx,
                commit.run_id,
                &commit.stage,
                &commit.item,
                &commit.fingerprint,
                action,
                &commit.reason,
                commit.compute_ms,
            )?;
            tx.commit()
        });
        match gone {
            Some(e) => Err(e),
            None => r,
        }
    }

    /// Points `(stage, item)` at an already stored fingerprint (a cache hit) and logs the event.
    #[allow(clippy::too_many_arguments)]
    pub fn reuse_item(
        &self,
        stage: &str,
        item: &str,
        fingerprint: &str,
        config_hash: &str,
        code_version: u32,
        run_id: i64,
        reason: &str,
    ) -> Result<()> {
        self.with_conn(|c| {
            let tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
            set_head_tx(&tx, stage, item, fingerprint, config_hash, code_version, run_id)?;
            log_event_tx(&tx, run_id, stage, item, fingerprint, "cached", reason, 0)?;
            tx.commit()
        })
    }

    /// Logs an item that failed in a run (nothing else is written for it).
    pub fn log_failure(&self, run_id: i64, stage: &str, item: &str, fingerprint: &str, reason: &str) -> Result<()> {
        self.with_conn(|c| log_event_tx(c, run_id, stage, item, fingerprint, "failed", reason, 0))
    }

    /// Removes the heads of a stage whose item is not in `keep` (items gone from the dataset).
    pub fn retain_heads(&self, stage: &str, keep: &std::collections::BTreeSet<String>) -> Result<usize> {
        let heads = self.heads(stage)?;
        let gone: Vec<&Head> = heads.iter().filter(|h| !keep.contains(&h.item)).collect();
        self.with_conn(|c| {
            let tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
            for h in &gone {
                tx.execute("DELETE FROM heads WHERE stage = ?1 AND item = ?2", [&h.stage, &h.item])?;
            }
            tx.commit()
        })?;
        Ok(gone.len())
    }

    /// Rows of a typed table belonging to the given item fingerprint, in the table's natural
    /// column order (ordered by all columns, so the result is deterministic).
    pub fn records_of<R: Record>(&self, fingerprint: &str) -> Result<Vec<R>> {
        self.select::<R>("WHERE fingerprint = ?1", &[&fingerprint])
    }

    /// Rows of a typed table that belong to current heads of `stage`.
    pub fn current_records<R: Record>(&self, stage: &str) -> Result<Vec<R>> {
        self.select::<R>("WHERE fingerprint IN (SELECT fingerprint FROM heads WHERE stage = ?1)", &[&stage])
    }

    fn select<R: Record>(&self, filter: &str, args: &[&dyn rusqlite::ToSql]) -> Result<Vec<R>> {
        let cols = R::COLUMNS.join(", ");
        let statement = format!("SELECT {cols} FROM {} {filter} ORDER BY {cols}", R::TABLE);
        self.with_conn(|c| {
            let mut st = c.prepare_cached(&statement)?;
            let rows = st.query_map(args, |r| R::from_row(r))?;
            rows.collect()
        })
    }

    /// Deletes items no head refers to (with `prune_items`), then blobs no artifact row refers to
    /// and temp files of dead processes.
    ///
    /// Safe while stages run in other processes: a writer puts an item's blobs in place first and
    /// commits the rows naming them afterwards, so an unreferenced blob may be one that is about
    /// to be committed. gc therefore (1) holds the index's write lock from reading the referenced
    /// set to its last deletion, so no commit interleaves, and (2) while any run of a live process
    /// is in progress, deletes only unreferenced blobs last written (or re-written, see
    /// [`blob::write_blob`]) more than [`GC_MARGIN`] before the oldest such run started. The rare
    /// blob that still goes (an old orphan a writer reuses at that very moment) is caught by
    /// [`Store::commit_item`], which checks its blobs inside its own transaction and fails with
    /// [`StoreError::BlobGone`]; the runner then writes them again and retries.
    pub fn gc(&self, prune_items: bool) -> Result<GcReport> {
        let mut report = GcReport::default();
        let blob_dir = self.blob_dir.clone();
        self.with_conn(|c| {
            let tx = c.transaction_with_behavior(TransactionBehavior::Immediate)?;
            if prune_items {
                report.items_removed = tx.execute(
                    "DELETE FROM items WHERE fingerprint NOT IN (SELECT fingerprint FROM heads)
                       AND fingerprint NOT IN (SELECT input_fingerprint FROM lineage l JOIN heads h ON h.fingerprint = l.fingerprint)",
                    [],
                )?;
            }
            let referenced: std::collections::HashSet<String> = {
                let mut st = tx.prepare("SELECT DISTINCT blob FROM artifacts")?;
                let rows = st.query_map([], |r| r.get::<_, String>(0))?;
                rows.collect::<rusqlite::Result<_>>()?
            };
            // Verification records of blobs no artifact names (their files go below, or already went).
            tx.execute("DELETE FROM verified_blobs WHERE blob NOT IN (SELECT blob FROM artifacts)", [])?;
            // Unix time of the start of the oldest run of a live process, if any.
            let live_since: Option<f64> = {
                let mut st = tx.prepare(
                    "SELECT pid, (julianday(started_at) - 2440587.5) * 86400.0 FROM runs WHERE status = 'running'",
                )?;
                let rows = st.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, f64>(1)?)))?;
                let rows: Vec<(i64, f64)> = rows.collect::<rusqlite::Result<_>>()?;
                rows.into_iter().filter(|(pid, _)| process_alive(*pid)).map(|(_, t)| t).reduce(f64::min)
            };
            let cutoff = live_since.map(|t| {
                std::time::UNIX_EPOCH + Duration::from_secs_f64((t - GC_MARGIN.as_secs_f64()).max(0.0))
            });
            if let Ok(dirs) = fs::read_dir(&blob_dir) {
                for d in dirs.flatten() {
                    let prefix = d.file_name().to_string_lossy().to_string();
                    let Ok(files) = fs::read_dir(d.path()) else { continue };
                    for f in files.flatten() {
                        let hash = format!("{prefix}{}", f.file_name().to_string_lossy());
                        if referenced.contains(&hash) {
                            continue;
                        }
                        let meta = f.metadata().ok();
                        if let Some(cutoff) = cutoff {
                            // Unknown age: keep.
                            let old = meta.as_ref().and_then(|m| m.modified().ok()).is_some_and(|t| t < cutoff);
                            if !old {
                                continue;
                            }
                        }
                        let len = meta.map(|m| m.len()).unwrap_or(0);
                        if fs::remove_file(f.path()).is_ok() {
                            report.blobs_removed += 1;
                            report.bytes_removed += len;
                        }
                    }
                }
            }
            tx.commit()
        })?;
        if let Ok(files) = fs::read_dir(&self.tmp_dir) {
            for f in files.flatten() {
                let name = f.file_name().to_string_lossy().to_string();
                let pid = name.split('-').nth(1).and_then(|p| p.parse::<i64>().ok());
                if pid.is_none_or(|p| !process_alive(p)) && fs::remove_file(f.path()).is_ok() {
                    report.temp_files_removed += 1;
                }
            }
        }
        Ok(report)
    }

    /// Consistency check used by tests and `rp-inspect check`: every artifact row has a blob
    /// file whose header parses; every head names a stored item. Returns the problems found.
    pub fn check_consistency(&self) -> Result<Vec<String>> {
        let mut problems = Vec::new();
        // The database itself first: damaged pages may sit where the queries below never look.
        let damage = self.with_conn(|c| integrity_problems(c, "integrity_check"))?;
        if !damage.is_empty() {
            problems.push(format!("{}: index database is damaged: {}", self.db_path.display(), summarise(&damage)));
            for d in damage.iter().take(20) {
                problems.push(format!("  {d}"));
            }
        }
        let rows: Vec<(String, String, String)> = self.with_conn(|c| {
            let mut st = c.prepare("SELECT fingerprint, name, blob FROM artifacts ORDER BY fingerprint, name")?;
            let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?;
            rows.collect()
        })?;
        for (fp, name, hash) in rows {
            if let Err(e) = blob::read_blob(&self.blob_path(&hash), &hash) {
                problems.push(format!("artifact '{name}' of {fp}: {e}"));
            }
        }
        let dangling: Vec<(String, String)> = self.with_conn(|c| {
            let mut st = c.prepare(
                "SELECT stage, item FROM heads WHERE fingerprint NOT IN (SELECT fingerprint FROM items) ORDER BY stage, item",
            )?;
            let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect()
        })?;
        for (s, i) in dangling {
            problems.push(format!("head {s}/{i} names no stored item"));
        }
        let blob_files = fs::read_dir(&self.blob_dir)
            .map(|ds| {
                ds.flatten().flat_map(|d| fs::read_dir(d.path()).into_iter().flatten().flatten()).collect::<Vec<_>>()
            })
            .unwrap_or_default();
        for f in blob_files {
            let name = f.file_name().to_string_lossy().to_string();
            if name.ends_with(".tmp") {
                problems.push(format!("temporary file visible among blobs: {}", f.path().display()));
            }
        }
        Ok(problems)
    }

    /// What the store holds for its current heads, as canonical text lines (sorted): each head
    /// (stage, item, fingerprint, config hash, code version), each of its artifacts (name, blob
    /// hash, dtype, shape) and each of its typed records (every column). Run ids, times and the
    /// history of runs are left out, so two stores that hold the same results (one made by an
    /// unsharded run, the other by sharded runs and merges) give the same lines.
    pub fn dump(&self) -> Result<Vec<String>> {
        let mut lines = Vec::new();
        let heads: Vec<Head> = self.with_conn(|c| {
            let mut st = c.prepare(
                "SELECT stage, item, fingerprint, config_hash, code_version, run_id FROM heads ORDER BY stage, item",
            )?;
            let rows = st.query_map([], head_from_row)?;
            rows.collect()
        })?;
        let cell = |v: rusqlite::types::ValueRef<'_>| match v {
            rusqlite::types::ValueRef::Null => "NULL".to_string(),
            rusqlite::types::ValueRef::Integer(i) => i.to_string(),
            rusqlite::types::ValueRef::Real(f) => format!("{f:?}"),
            rusqlite::types::ValueRef::Text(t) => String::from_utf8_lossy(t).to_string(),
            rusqlite::types::ValueRef::Blob(b) => format!("<{} bytes>", b.len()),
        };
        for h in &heads {
            let status = self.item(&h.fingerprint)?.map(|i| i.status).unwrap_or_else(|| "missing".into());
            lines.push(format!(
                "head\t{}\t{}\t{}\t{}\t{}\t{status}",
                h.stage, h.item, h.fingerprint, h.config_hash, h.code_version
            ));
            for a in self.artifacts(&h.fingerprint)? {
                lines.push(format!(
                    "artifact\t{}\t{}\t{}\t{}\t{}\t{:?}",
                    h.stage, h.item, a.name, a.blob, a.dtype, a.shape
                ));
            }
        }
        for (table, columns, _) in records::all_tables() {
            let rows: Vec<String> = self.with_conn(|c| {
                let mut st = c.prepare(&format!(
                    "SELECT h.stage, h.item, {} FROM {table} t JOIN heads h ON h.fingerprint = t.fingerprint",
                    columns.iter().map(|c| format!("t.{c}")).collect::<Vec<_>>().join(", ")
                ))?;
                let n = columns.len() + 2;
                let rows = st.query_map([], |r| {
                    let cells: Vec<String> = (0..n).map(|i| r.get_ref(i).map(cell)).collect::<rusqlite::Result<_>>()?;
                    Ok(format!("{table}\t{}", cells.join("\t")))
                })?;
                rows.collect()
            })?;
            lines.extend(rows);
        }
        lines.sort();
        Ok(lines)
    }

    /// Runs a read-only SQL query and returns rows as strings (for the inspection binary).
    pub fn query_strings(&self, statement: &str) -> Result<(Vec<String>, Vec<Vec<String>>)> {
        self.with_conn(|c| {
            let mut st = c.prepare(statement)?;
            if !st.readonly() {
                return Err(rusqlite::Error::InvalidQuery);
            }
            let names: Vec<String> = st.column_names().iter().map(|s| s.to_string()).collect();
            let n = names.len();
            let rows = st.query_map([], |r| {
                (0..n)
                    .map(|i| {
                        Ok(match r.get_ref(i)? {
                            rusqlite::types::ValueRef::Null => "NULL".to_string(),
                            rusqlite::types::ValueRef::Integer(v) => v.to_string(),
                            rusqlite::types::ValueRef::Real(v) => format!("{v}"),
                            rusqlite::types::ValueRef::Text(t) => String::from_utf8_lossy(t).to_string(),
                            rusqlite::types::ValueRef::Blob(b) => format!("<{} bytes>", b.len()),
                        })
                    })
                    .collect::<rusqlite::Result<Vec<String>>>()
            })?;
            Ok((names, rows.collect::<rusqlite::Result<Vec<_>>>()?))
        })
    }
}

/// How long before the oldest live run started a blob must have been written for `gc` to treat
/// it as garbage (covers clock granularity between the index's clock and file times).
pub const GC_MARGIN: Duration = Duration::from_secs(60);

/// The problems `PRAGMA integrity_check` / `quick_check` reports (empty: none). A database too
/// damaged to run the check at all is one problem.
fn integrity_problems(c: &Connection, pragma: &str) -> rusqlite::Result<Vec<String>> {
    let run = || -> rusqlite::Result<Vec<String>> {
        let mut st = c.prepare(&format!("PRAGMA {pragma}"))?;
        let rows = st.query_map([], |r| r.get::<_, String>(0))?;
        rows.collect()
    };
    match run() {
        Ok(rows) if rows.len() == 1 && rows[0] == "ok" => Ok(Vec::new()),
        Ok(rows) => Ok(rows),
        Err(e)
            if matches!(
                e.sqlite_error_code(),
                Some(rusqlite::ErrorCode::DatabaseCorrupt | rusqlite::ErrorCode::NotADatabase)
            ) =>
        {
            Ok(vec![e.to_string()])
        }
        Err(e) => Err(e),
    }
}

fn summarise(problems: &[String]) -> String {
    let first = problems.first().map(String::as_str).unwrap_or("");
    if problems.len() > 1 { format!("{first}; {} problems in all", problems.len()) } else { first.to_string() }
}

/// Opens the index read-only. Where a normal read-only open fails because SQLite cannot set up
/// the WAL's shared-memory file (a full disk), and there is no WAL content to lose, the file is
/// opened as immutable (no locking, no shared memory).
fn open_index_read_only(db_path: &Path, options: &StoreOptions) -> Result<Connection> {
    let plain = || -> rusqlite::Result<Connection> {
        let c = Connection::open_with_flags(db_path, OpenFlags::SQLITE_OPEN_READ_ONLY)?;
        c.busy_timeout(Duration::from_millis(options.busy_timeout_ms))?;
        schema::current_version(&c)?;
        Ok(c)
    };
    match plain() {
        Ok(c) => Ok(c),
        Err(e) if !is_busy(&e) => {
            let mut wal = db_path.as_os_str().to_owned();
            wal.push("-wal");
            let wal_empty = fs::metadata(PathBuf::from(wal)).map(|m| m.len() == 0).unwrap_or(true);
            if !wal_empty {
                return Err(sql(db_path)(e));
            }
            let uri = format!("file:{}?immutable=1", uri_path(db_path));
            let c = Connection::open_with_flags(
                &uri,
                OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_URI | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            )
            .map_err(|_| sql(db_path)(e))?;
            Ok(c)
        }
        Err(e) => Err(sql(db_path)(e)),
    }
}

/// A path as the path part of an SQLite `file:` URI (percent-encoding what the URI syntax uses).
fn uri_path(p: &Path) -> String {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut out = String::new();
    for b in abs.to_string_lossy().bytes() {
        match b {
            b'%' | b'?' | b'#' | b' ' => out.push_str(&format!("%{b:02X}")),
            _ => out.push(b as char),
        }
    }
    out
}

fn is_busy(e: &rusqlite::Error) -> bool {
    matches!(e.sqlite_error_code(), Some(rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked))
}

/// Opens the index: WAL, busy timeout, foreign keys, schema migrated to this build's version.
fn open_index(db_path: &Path, options: &StoreOptions) -> Result<Connection> {
    let mut conn = Connection::open(db_path).map_err(sql(db_path))?;
    conn.busy_timeout(Duration::from_millis(options.busy_timeout_ms)).map_err(sql(db_path))?;
    conn.pragma_update(None, "journal_mode", "WAL").map_err(sql(db_path))?;
    conn.pragma_update(None, "synchronous", "NORMAL").map_err(sql(db_path))?;
    conn.pragma_update(None, "foreign_keys", "ON").map_err(sql(db_path))?;
    let found = schema::current_version(&conn).map_err(sql(db_path))?;
    if found > SCHEMA_VERSION {
        return Err(StoreError::NewerFormat {
            path: db_path.to_path_buf(),
            what: "index",
            found,
            supported: SCHEMA_VERSION,
        });
    }
    schema::migrate(&mut conn, found).map_err(sql(db_path))?;
    Ok(conn)
}

pub(crate) const RUN_SELECT: &str =
    "SELECT id, stage, code_version, config_hash, config_json, started_at, finished_at, status,
    items_total, items_computed, items_cached, items_skipped, items_failed, wall_ms, error FROM runs";

pub(crate) fn run_from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<RunInfo> {
    Ok(RunInfo {
        id: r.get(0)?,
        stage: r.get(1)?,
        code_version: r.get(2)?,
        config_hash: r.get(3)?,
        config_json: r.get(4)?,
        started_at: r.get(5)?,
        finished_at: r.get(6)?,
        status: r.get(7)?,
        items_total: r.get(8)?,
        items_computed: r.get(9)?,
        items_cached: r.get(10)?,
        items_skipped: r.get(11)?,
        items_failed: r.get(12)?,
        wall_ms: r.get(13)?,
        error: r.get(14)?,
    })
}

pub(crate) fn item_from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<ItemInfo> {
    Ok(ItemInfo {
        fingerprint: r.get(0)?,
        stage: r.get(1)?,
        item: r.get(2)?,
        run_id: r.get(3)?,
        status: r.get(4)?,
        message: r.get(5)?,
        compute_ms: r.get(6)?,
        created_at: r.get(7)?,
    })
}

pub(crate) fn head_from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Head> {
    Ok(Head {
        stage: r.get(0)?,
        item: r.get(1)?,
        fingerprint: r.get(2)?,
        config_hash: r.get(3)?,
        code_version: r.get(4)?,
        run_id: r.get(5)?,
    })
}

/// The statement inserting a row of a typed table: the fingerprint, then `columns`.
pub(crate) fn record_insert_sql(table: &str, columns: &[&str]) -> String {
    let placeholders: Vec<String> = (1..=columns.len() + 1).map(|i| format!("?{i}")).collect();
    format!("INSERT INTO {table}(fingerprint, {}) VALUES ({})", columns.join(", "), placeholders.join(", "))
}

/// Inserts one `artifacts` row.
pub(crate) fn insert_artifact_tx(
    c: &Connection,
    fingerprint: &str,
    name: &str,
    blob: &str,
    dtype: &str,
    shape: &[usize],
    bytes: u64,
) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO artifacts(fingerprint, name, blob, dtype, shape, bytes) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        params![fingerprint, name, blob, dtype, serde_json::to_string(shape).expect("shape serialises"), bytes as i64],
    )
    .map(|_| ())
}

/// Inserts an item's `lineage` rows, `(input stage, input item, input fingerprint)` each.
pub(crate) fn insert_lineage_tx(
    c: &Connection,
    fingerprint: &str,
    inputs: &[(String, String, String)],
) -> rusqlite::Result<()> {
    for (s, i, f) in inputs {
        c.execute(
            "INSERT OR IGNORE INTO lineage(fingerprint, input_stage, input_item, input_fingerprint) VALUES (?1, ?2, ?3, ?4)",
            params![fingerprint, s, i, f],
        )?;
    }
    Ok(())
}

pub(crate) fn set_head_tx(
    c: &Connection,
    stage: &str,
    item: &str,
    fingerprint: &str,
    config_hash: &str,
    code_version: u32,
    run_id: i64,
) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO heads(stage, item, fingerprint, config_hash, code_version, run_id) VALUES (?1, ?2, ?3, ?4, ?5, ?6)
         ON CONFLICT(stage, item) DO UPDATE SET fingerprint = excluded.fingerprint, config_hash = excluded.config_hash,
           code_version = excluded.code_version, run_id = excluded.run_id",
        params![stage, item, fingerprint, config_hash, code_version, run_id],
    )
    .map(|_| ())
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn log_event_tx(
    c: &Connection,
    run_id: i64,
    stage: &str,
    item: &str,
    fingerprint: &str,
    action: &str,
    reason: &str,
    compute_ms: u64,
) -> rusqlite::Result<()> {
    c.execute(
        "INSERT INTO item_events(run_id, stage, item, fingerprint, action, reason, compute_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        params![run_id, stage, item, fingerprint, action, reason, compute_ms as i64],
    )
    .map(|_| ())
}

/// Whether a process with this pid exists (Linux: `/proc/<pid>`). Elsewhere every process is
/// assumed alive, which only delays marking runs interrupted.
pub(crate) fn process_alive(pid: i64) -> bool {
    if pid == std::process::id() as i64 {
        return true;
    }
    if cfg!(target_os = "linux") { Path::new(&format!("/proc/{pid}")).exists() } else { true }
}
