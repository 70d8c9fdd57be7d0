//! A version-1 index (scans without a projection) is migrated in place: its scans read back as
//! panoramas and new rows carry the perspective camera.

use rp_store::records::ScanRow;
use rp_store::{ItemCommit, ItemStatus, Store, StoreOptions};

fn scan_row(name: &str, projection: &str, f: Option<f64>) -> ScanRow {
    ScanRow {
        name: name.into(),
        floor: "F1".into(),
        rows: 48,
        cols: 64,
        valid_points: 100,
        qw: 1.0,
        qx: 0.0,
        qy: 0.0,
        qz: 0.0,
        tx: 0.0,
        ty: 0.0,
        tz: 0.0,
        projection: projection.into(),
        fx: f,
        fy: f,
        cx: f.map(|_| 31.5),
        cy: f.map(|_| 23.5),
    }
}

fn commit(store: &Store, fp: &str, row: ScanRow) {
    let item = format!("scan/{}", row.name);
    commit_record(store, "import", &item, fp, row.into());
}

/// Commits one item of `stage` holding one record.
fn commit_record(store: &Store, stage: &str, item: &str, fp: &str, record: rp_store::records::AnyRecord) {
    let run = store.begin_run(stage, 1, "c", "{}", 1).unwrap();
    store
        .commit_item(&ItemCommit {
            stage: stage.into(),
            item: item.into(),
            fingerprint: fp.into(),
            run_id: run,
            config_hash: "c".into(),
            code_version: 1,
            status: ItemStatus::Ok,
            compute_ms: 0,
            artifacts: vec![],
            inputs: vec![],
            records: vec![record],
            reason: "new item".into(),
        })
        .unwrap();
}

#[test]
fn a_version_1_index_gains_the_scan_projection_columns() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join(rp_store::INDEX_FILE);
    {
        let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
        commit(&store, "a", scan_row("old", "panoramic", None));
    }
    // Make it the version-1 index an older build wrote: no projection columns.
    {
        let c = rusqlite::Connection::open(&db).unwrap();
        for col in ["projection", "fx", "fy", "cx", "cy"] {
            c.execute_batch(&format!("ALTER TABLE scans DROP COLUMN {col}")).unwrap();
        }
        c.execute_batch("DROP VIEW current_render_sources; DROP TABLE render_sources").unwrap();
        c.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'", []).unwrap();
    }
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    commit(&store, "b", scan_row("new", "perspective", Some(50.0)));
    let rows = store.current_records::<ScanRow>("import").unwrap();
    assert_eq!(rows, vec![scan_row("new", "perspective", Some(50.0)), scan_row("old", "panoramic", None)]);
    let (_, v) = store.query_strings("SELECT value FROM meta WHERE key = 'schema_version'").unwrap();
    assert_eq!(v, vec![vec![rp_store::SCHEMA_VERSION.to_string()]]);
}

#[test]
fn a_version_2_index_gains_the_render_sources_table() {
    use rp_store::records::RenderSourceRow;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join(rp_store::INDEX_FILE);
    {
        let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
        commit(&store, "a", scan_row("old", "panoramic", None));
    }
    {
        let c = rusqlite::Connection::open(&db).unwrap();
        c.execute_batch("DROP VIEW current_render_sources; DROP TABLE render_sources").unwrap();
        c.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'", []).unwrap();
    }
    let store = Store::open(dir.path(), &StoreOptions::default()).unwrap();
    let row = RenderSourceRow {
        query: "q".into(),
        rank: 0,
        mode: "graph".into(),
        scan: "old".into(),
        pixels: 7,
        fraction: 0.5,
    };
    commit_record(&store, "render", "q/00", "r", row.clone().into());
    assert_eq!(store.current_records::<RenderSourceRow>("render").unwrap(), vec![row]);
    assert_eq!(store.current_records::<ScanRow>("import").unwrap(), vec![scan_row("old", "panoramic", None)]);
}
