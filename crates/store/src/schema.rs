//! The SQLite schema and its migrations. The schema version lives in `meta`; each migration
//! moves the database one version up inside one transaction.

use rusqlite::Connection;

use crate::records::all_tables;

/// Schema version this build writes. A database with a higher version is refused.
pub const SCHEMA_VERSION: u32 = 4;

/// Version 2: a scan says whether it is a panorama or a perspective depth frame (with the depth
/// camera's intrinsics); scans imported before are panoramas.
const SCANS_V2: &str = "
ALTER TABLE scans ADD COLUMN projection TEXT NOT NULL DEFAULT 'panoramic';
ALTER TABLE scans ADD COLUMN fx REAL;
ALTER TABLE scans ADD COLUMN fy REAL;
ALTER TABLE scans ADD COLUMN cx REAL;
ALTER TABLE scans ADD COLUMN cy REAL;
";

/// Version 3 added the `render_sources` table (each scan's share of a candidate render).
const V3_TABLES: [&str; 1] = ["render_sources"];

/// Version 4: which blob files were last verified whole, and the file's state then (so a cached
/// item's blobs are decoded again only when a file changed; see `Store::verify_item`).
const VERIFIED_V4: &str = "
CREATE TABLE IF NOT EXISTS verified_blobs(
    blob TEXT PRIMARY KEY,
    size INTEGER NOT NULL,
    mtime_ns INTEGER NOT NULL,
    ctime_ns INTEGER NOT NULL,
    ino INTEGER NOT NULL,
    dev INTEGER NOT NULL,
    verified_ns INTEGER NOT NULL
);
";

const CORE_V1: &str = "
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs(
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    stage TEXT NOT NULL,
    code_version INTEGER NOT NULL,
    config_hash TEXT NOT NULL,
    config_json TEXT NOT NULL,
    pid INTEGER NOT NULL,
    threads INTEGER NOT NULL,
    started_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now')),
    finished_at TEXT,
    status TEXT NOT NULL CHECK (status IN ('running','ok','failed','interrupted')),
    items_total INTEGER NOT NULL DEFAULT 0,
    items_computed INTEGER NOT NULL DEFAULT 0,
    items_cached INTEGER NOT NULL DEFAULT 0,
    items_skipped INTEGER NOT NULL DEFAULT 0,
    items_failed INTEGER NOT NULL DEFAULT 0,
    wall_ms INTEGER,
    error TEXT
);
CREATE TABLE items(
    fingerprint TEXT PRIMARY KEY,
    stage TEXT NOT NULL,
    item TEXT NOT NULL,
    run_id INTEGER NOT NULL REFERENCES runs(id),
    status TEXT NOT NULL CHECK (status IN ('ok','skipped')),
    message TEXT,
    compute_ms INTEGER NOT NULL,
    created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now'))
);
CREATE INDEX items_by_stage ON items(stage, item);
CREATE TABLE artifacts(
    fingerprint TEXT NOT NULL REFERENCES items(fingerprint) ON DELETE CASCADE,
    name TEXT NOT NULL,
    blob TEXT NOT NULL,
    dtype TEXT NOT NULL,
    shape TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    PRIMARY KEY (fingerprint, name)
);
CREATE INDEX artifacts_by_blob ON artifacts(blob);
CREATE TABLE lineage(
    fingerprint TEXT NOT NULL REFERENCES items(fingerprint) ON DELETE CASCADE,
    input_stage TEXT NOT NULL,
    input_item TEXT NOT NULL,
    input_fingerprint TEXT NOT NULL,
    PRIMARY KEY (fingerprint, input_stage, input_item)
);
CREATE TABLE heads(
    stage TEXT NOT NULL,
    item TEXT NOT NULL,
    fingerprint TEXT NOT NULL REFERENCES items(fingerprint),
    config_hash TEXT NOT NULL,
    code_version INTEGER NOT NULL,
    run_id INTEGER NOT NULL,
    PRIMARY KEY (stage, item)
);
CREATE INDEX heads_by_fingerprint ON heads(fingerprint);
CREATE TABLE item_events(
    run_id INTEGER NOT NULL REFERENCES runs(id),
    stage TEXT NOT NULL,
    item TEXT NOT NULL,
    fingerprint TEXT NOT NULL,
    action TEXT NOT NULL CHECK (action IN ('computed','cached','skipped','failed')),
    reason TEXT NOT NULL,
    compute_ms INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX item_events_by_run ON item_events(run_id);
";

/// Creates or migrates the schema to [`SCHEMA_VERSION`]. `found` is the version read from `meta`
/// (0 for an empty database).
pub(crate) fn migrate(conn: &mut Connection, found: u32) -> rusqlite::Result<()> {
    if found >= SCHEMA_VERSION {
        return Ok(());
    }
    let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
    // Re-read inside the write lock: another process may have migrated meanwhile.
    let now: u32 = current_version(&tx)?;
    let create = |tx: &rusqlite::Transaction<'_>, only: Option<&[&str]>| -> rusqlite::Result<()> {
        for (table, columns, decls) in all_tables() {
            if only.is_some_and(|o| !o.contains(&table)) {
                continue;
            }
            let cols: Vec<String> = columns.iter().zip(decls).map(|(c, d)| format!("{c} {d}")).collect();
            tx.execute_batch(&format!(
                "CREATE TABLE IF NOT EXISTS {table}(fingerprint TEXT NOT NULL REFERENCES items(fingerprint) ON DELETE CASCADE, {});
                 CREATE INDEX IF NOT EXISTS {table}_by_fingerprint ON {table}(fingerprint);
                 CREATE VIEW IF NOT EXISTS current_{table} AS SELECT t.* FROM {table} t JOIN heads h ON h.fingerprint = t.fingerprint;",
                cols.join(", ")
            ))?;
        }
        Ok(())
    };
    if now < 1 {
        tx.execute_batch(CORE_V1)?;
        create(&tx, None)?;
    } else {
        if now < 2 {
            // Version 1 made the tables from the record types of its day.
            tx.execute_batch(SCANS_V2)?;
        }
        if now < 3 {
            create(&tx, Some(&V3_TABLES))?;
        }
    }
    if now < 4 {
        tx.execute_batch(VERIFIED_V4)?;
    }
    tx.execute("INSERT OR REPLACE INTO meta(key, value) VALUES ('schema_version', ?1)", [SCHEMA_VERSION.to_string()])?;
    tx.commit()
}

/// The schema version recorded in the database, 0 if there is none yet.
pub(crate) fn current_version(conn: &Connection) -> rusqlite::Result<u32> {
    let has_meta: bool =
        conn.query_row("SELECT EXISTS(SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta')", [], |r| {
            r.get(0)
        })?;
    if !has_meta {
        return Ok(0);
    }
    let v: Option<String> = conn
        .query_row("SELECT value FROM meta WHERE key = 'schema_version'", [], |r| r.get(0))
        .map(Some)
        .or_else(|e| if e == rusqlite::Error::QueryReturnedNoRows { Ok(None) } else { Err(e) })?;
    Ok(v.and_then(|s| s.parse().ok()).unwrap_or(0))
}
