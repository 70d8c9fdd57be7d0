//! Store behaviour as the stages meet it: round trips, corruption, format versions, concurrency.

use std::path::Path;

use rp_store::records::{CandidateRow, ScoreRow};
use rp_store::{Array, DType, ItemCommit, ItemStatus, RawArray, Store, StoreError, StoreOptions};

fn open(dir: &Path) -> Store {
    Store::open(dir, &StoreOptions::default()).unwrap()
}

fn commit_one(store: &Store, run: i64, item: &str, fp: &str, arrays: &[(&str, RawArray)]) {
    let mut artifacts = Vec::new();
    for (name, raw) in arrays {
        let hash = store.put_blob(raw).unwrap();
        artifacts.push((name.to_string(), hash, raw.dtype, raw.shape.clone()));
    }
    store
        .commit_item(&ItemCommit {
            stage: "test".into(),
            item: item.into(),
            fingerprint: fp.into(),
            run_id: run,
            config_hash: "c".into(),
            code_version: 1,
            status: ItemStatus::Ok,
            compute_ms: 1,
            artifacts,
            inputs: vec![],
            records: vec![],
            reason: "new item".into(),
        })
        .unwrap();
}

fn check_round_trip<T: rp_store::Element + PartialEq + std::fmt::Debug>(
    store: &Store,
    run: i64,
    shape: Vec<usize>,
    data: Vec<T>,
) {
    let a = Array::new(shape.clone(), data).unwrap();
    let fp = format!("fp-{}-{:?}", T::DTYPE.name(), shape);
    commit_one(store, run, &fp, &fp, &[("a", RawArray::from_array(&a))]);
    let back: Array<T> = store.load(&fp, "a").unwrap();
    assert_eq!(back, a, "{} {:?}", T::DTYPE.name(), shape);
    let info = &store.artifacts(&fp).unwrap()[0];
    assert_eq!(info.shape, shape);
    assert_eq!(info.dtype, T::DTYPE.name());
}

#[test]
fn every_dtype_and_shape_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    // Scans (rows × cols × 3 f32 with NaN), images (h × w × 3 u8), labels (h × w u16), masks,
    // descriptor grids (n × 128 f32), poses and scores (f64), indices (u32/i32/i64), empty arrays.
    let xyz: Vec<f32> = (0..4 * 5 * 3).map(|i| if i % 7 == 0 { f32::NAN } else { i as f32 * 0.25 }).collect();
    let a = Array::new(vec![4, 5, 3], xyz.clone()).unwrap();
    commit_one(&store, run, "xyz", "fp-xyz", &[("xyz", RawArray::from_array(&a))]);
    let back: Array<f32> = store.load("fp-xyz", "xyz").unwrap();
    assert_eq!(back.shape, vec![4, 5, 3]);
    assert!(back.data.iter().zip(&xyz).all(|(x, y)| x.to_bits() == y.to_bits()), "NaN payloads survive bit for bit");

    check_round_trip(&store, run, vec![3, 4, 3], (0..36).map(|i| i as u8).collect::<Vec<u8>>());
    check_round_trip(&store, run, vec![3, 4], (0..12).map(|i| i as u16 * 1000).collect::<Vec<u16>>());
    check_round_trip(&store, run, vec![7], (0..7).map(|i| i as u32 * 123_456).collect::<Vec<u32>>());
    check_round_trip(&store, run, vec![2, 3], vec![-1i32, 0, 1, i32::MIN, i32::MAX, 7]);
    check_round_trip(&store, run, vec![4], vec![i64::MIN, -1, 0, i64::MAX]);
    check_round_trip(&store, run, vec![10, 128], (0..1280).map(|i| (i as f32).sqrt()).collect::<Vec<f32>>());
    check_round_trip(&store, run, vec![3, 4], (0..12).map(|i| i as f64 / 3.0).collect::<Vec<f64>>());
    check_round_trip(&store, run, vec![0, 3], Vec::<f32>::new());
    check_round_trip(&store, run, vec![2, 2, 2, 2, 2], (0..32).map(|i| i as f32).collect::<Vec<f32>>());
    check_round_trip(&store, run, vec![], vec![42.0f64]);

    // Wrong dtype is an error, not a reinterpretation.
    assert!(store.load::<u8>("fp-xyz", "xyz").is_err());
    assert!(store.check_consistency().unwrap().is_empty());
}

#[test]
fn flipped_byte_is_detected_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    let a = Array::new(vec![64, 64], (0..4096).map(|i| (i % 251) as u8).collect::<Vec<u8>>()).unwrap();
    commit_one(&store, run, "scan-1", "fp1", &[("rgb", RawArray::from_array(&a))]);
    let info = &store.artifacts("fp1").unwrap()[0];
    let path = store.blob_path(&info.blob);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 3;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let err = store.load::<u8>("fp1", "rgb").unwrap_err();
    assert!(matches!(err, StoreError::CorruptArtifact { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("'rgb'") && msg.contains("scan-1") && msg.contains(&path.display().to_string()), "{msg}");
    assert!(store.verify_item("fp1").is_err());
    assert_eq!(store.check_consistency().unwrap().len(), 1);
}

/// The rows of `verified_blobs` (blob names).
fn verified(store: &Store) -> Vec<String> {
    let (_, rows) = store.query_strings("SELECT blob FROM verified_blobs ORDER BY blob").unwrap();
    rows.into_iter().map(|r| r[0].clone()).collect()
}

#[test]
fn verified_blobs_are_trusted_only_while_their_file_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    let a = Array::new(vec![32, 32], (0..1024).map(|i| (i % 251) as u8).collect::<Vec<u8>>()).unwrap();
    commit_one(&store, run, "scan-1", "fp1", &[("rgb", RawArray::from_array(&a))]);
    let blob = store.artifacts("fp1").unwrap()[0].blob.clone();
    let path = store.blob_path(&blob);
    // A file changed less than RACY_MARGIN_NS ago is verified whole and not recorded: a change
    // within the same timestamp tick could leave its stat as it was.
    store.verify_item("fp1").unwrap();
    assert!(verified(&store).is_empty(), "a fresh file was recorded");
    std::thread::sleep(std::time::Duration::from_nanos(rp_store::RACY_MARGIN_NS as u64 + 100_000_000));
    store.verify_item("fp1").unwrap();
    assert_eq!(verified(&store), vec![blob.clone()]);
    store.verify_item("fp1").unwrap();
    // A change on disk (same size, same inode) changes the stat: verified whole, the damage found.
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 3;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let err = store.verify_item("fp1").unwrap_err();
    assert!(matches!(err, StoreError::CorruptArtifact { .. }), "{err}");
    // The failed load dropped the record, so nothing vouches for the damaged file any more.
    assert!(verified(&store).is_empty());
    // A read-only store records nothing; gc drops records of blobs no artifact names.
    std::fs::write(&path, {
        bytes[last] ^= 0x40;
        &bytes
    })
    .unwrap();
    let ro = Store::open_read_only(dir.path(), &StoreOptions::default()).unwrap();
    std::thread::sleep(std::time::Duration::from_nanos(rp_store::RACY_MARGIN_NS as u64 + 100_000_000));
    ro.verify_item("fp1").unwrap();
    assert!(verified(&store).is_empty(), "the read-only store wrote a record");
    store.verify_item("fp1").unwrap();
    assert_eq!(verified(&store), vec![blob]);
    let c = rusqlite::Connection::open(dir.path().join("index.sqlite")).unwrap();
    c.execute_batch("PRAGMA foreign_keys = ON; DELETE FROM heads; DELETE FROM items").unwrap();
    drop(c);
    store.gc(false).unwrap();
    assert!(verified(&store).is_empty(), "gc kept the record of a removed blob");
}

#[test]
fn records_round_trip_with_nulls_and_current_views() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("score", 1, "c", "{}", 1).unwrap();
    let rows = vec![
        ScoreRow {
            query: "q1".into(),
            rank: 0,
            db_image: "d".into(),
            method: "DensePV".into(),
            mode: "single".into(),
            value: Some(1.5),
            valid_fraction: 0.5,
        },
        ScoreRow {
            query: "q1".into(),
            rank: 1,
            db_image: "e".into(),
            method: "DensePV".into(),
            mode: "single".into(),
            value: None,
            valid_fraction: 0.0,
        },
    ];
    let cand = CandidateRow {
        query: "q1".into(),
        rank: 1,
        db_image: "e".into(),
        qw: None,
        qx: None,
        qy: None,
        qz: None,
        tx: None,
        ty: None,
        tz: None,
        score: 12.0,
    };
    let mut records: Vec<rp_store::AnyRecord> = rows.iter().cloned().map(Into::into).collect();
    records.push(cand.clone().into());
    store
        .commit_item(&ItemCommit {
            stage: "score".into(),
            item: "q1".into(),
            fingerprint: "f".into(),
            run_id: run,
            config_hash: "c".into(),
            code_version: 1,
            status: ItemStatus::Ok,
            compute_ms: 0,
            artifacts: vec![],
            inputs: vec![("render".into(), "q1/0".into(), "g".into())],
            records,
            reason: "new item".into(),
        })
        .unwrap();
    assert_eq!(store.records_of::<ScoreRow>("f").unwrap(), rows);
    assert_eq!(store.current_records::<ScoreRow>("score").unwrap(), rows);
    assert_eq!(store.current_records::<CandidateRow>("score").unwrap(), vec![cand]);
    assert_eq!(store.lineage("f").unwrap(), vec![("render".into(), "q1/0".into(), "g".into())]);
    let (cols, vals) = store.query_strings("SELECT method, value FROM current_scores ORDER BY rank").unwrap();
    assert_eq!(cols, vec!["method", "value"]);
    assert_eq!(vals[1], vec!["DensePV".to_string(), "NULL".to_string()]);
    assert!(store.query_strings("DELETE FROM scores").is_err(), "inspection queries are read-only");
}

#[test]
fn newer_format_is_refused_without_writing() {
    let dir = tempfile::tempdir().unwrap();
    {
        let store = open(dir.path());
        store.query_strings("SELECT 1").unwrap();
    }
    let db = dir.path().join(rp_store::INDEX_FILE);
    {
        let c = rusqlite::Connection::open(&db).unwrap();
        c.execute("UPDATE meta SET value = '999' WHERE key = 'schema_version'", []).unwrap();
    }
    let before = std::fs::read(&db).unwrap();
    let err = Store::open(dir.path(), &StoreOptions::default()).unwrap_err();
    assert!(matches!(err, StoreError::NewerFormat { found: 999, .. }), "{err}");
    assert!(err.to_string().contains("newer"), "{err}");
    assert_eq!(std::fs::read(&db).unwrap(), before);
}

#[test]
fn unwritable_folder_is_a_clear_error() {
    if unsafe_is_root() {
        // root ignores permission bits; use a path below a regular file instead.
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain-file");
        std::fs::write(&file, b"x").unwrap();
        let err = Store::open(&file.join("cache"), &StoreOptions::default()).unwrap_err();
        assert!(matches!(err, StoreError::NotWritable { .. }), "{err}");
        assert!(err.to_string().contains("not writable"), "{err}");
        return;
    }
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o500)).unwrap();
    let err = Store::open(&ro.join("cache"), &StoreOptions::default()).unwrap_err();
    assert!(matches!(err, StoreError::NotWritable { .. }), "{err}");
}

fn unsafe_is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .map(|s| s.lines().any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0")))
        .unwrap_or(false)
}

#[test]
fn gc_removes_only_unreferenced_blobs() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    let kept = RawArray::from_array(&Array::new(vec![3], vec![1u8, 2, 3]).unwrap());
    commit_one(&store, run, "kept", "fk", &[("a", kept)]);
    let orphan = RawArray { dtype: DType::U8, shape: vec![2], bytes: vec![9, 9] };
    let orphan_hash = store.put_blob(&orphan).unwrap();
    std::fs::write(dir.path().join("tmp").join("blob-999999999-0.tmp"), b"half").unwrap();
    // While a run of a live process is in progress its uncommitted blobs are spared (see
    // tests/hardening.rs); once it has finished, an unreferenced blob is garbage.
    store.finish_run(run, Default::default(), 1, None).unwrap();
    let report = store.gc(false).unwrap();
    assert_eq!(report.blobs_removed, 1);
    assert_eq!(report.temp_files_removed, 1);
    assert!(!store.blob_path(&orphan_hash).exists());
    assert!(store.load::<u8>("fk", "a").is_ok());
}
