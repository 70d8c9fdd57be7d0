//! Faults found by injection (issue 14): gc racing a writer, a damaged index, a full disk, a
//! damaged blob header.

use std::path::Path;

use rp_store::{Array, DType, ItemCommit, ItemStatus, RawArray, Store, StoreError, StoreOptions};

fn open(dir: &Path) -> Store {
    Store::open(dir, &StoreOptions::default()).unwrap()
}

fn commit(
    store: &Store,
    run: i64,
    fp: &str,
    artifacts: Vec<(String, String, DType, Vec<usize>)>,
) -> rp_store::Result<()> {
    store.commit_item(&ItemCommit {
        stage: "test".into(),
        item: fp.into(),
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
}

fn raw(seed: u8, n: usize) -> RawArray {
    RawArray::from_array(&Array::new(vec![n], (0..n).map(|i| (i as u8).wrapping_mul(seed)).collect()).unwrap())
}

/// Defect 1: a blob written by a running stage but not yet committed is not garbage.
#[test]
fn gc_keeps_blobs_of_a_live_run_that_are_not_committed_yet() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    let a = raw(3, 100);
    let hash = store.put_blob(&a).unwrap();
    // Another process's gc (a second connection) runs between the write and the commit.
    let other = open(dir.path());
    let report = other.gc(true).unwrap();
    assert_eq!(report.blobs_removed, 0, "gc removed an in-flight blob");
    commit(&store, run, "f1", vec![("a".into(), hash.clone(), a.dtype, a.shape.clone())]).unwrap();
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
    assert_eq!(store.load::<u8>("f1", "a").unwrap().data, a.bytes);
    // Once no run is alive, an unreferenced blob is garbage at once.
    let orphan = store.put_blob(&raw(5, 50)).unwrap();
    store.finish_run(run, Default::default(), 1, None).unwrap();
    let report = other.gc(false).unwrap();
    assert_eq!(report.blobs_removed, 1);
    assert!(!store.blob_path(&orphan).exists());
    assert!(store.blob_path(&hash).exists());
}

/// Defect 1, the commit side: a blob deleted between its write and the commit is found missing
/// inside the commit's transaction, and nothing of the item is committed.
#[test]
fn commit_refuses_a_blob_deleted_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    let a = raw(7, 64);
    let hash = store.put_blob(&a).unwrap();
    std::fs::remove_file(store.blob_path(&hash)).unwrap();
    let e = commit(&store, run, "f1", vec![("a".into(), hash.clone(), a.dtype, a.shape.clone())]).unwrap_err();
    assert!(matches!(e, StoreError::BlobGone { .. }), "{e}");
    assert!(store.item("f1").unwrap().is_none());
    // Writing an existing blob again refreshes it, so gc's age test sees it as new.
    let hash2 = store.put_blob(&a).unwrap();
    assert_eq!(hash2, hash);
    assert!(store.blob_path(&hash).exists());
}

/// Defect 7: damaged index pages are a problem `check` reports, and writers refuse the index.
#[test]
fn damaged_index_pages_are_found_and_writers_refuse_them() {
    let dir = tempfile::tempdir().unwrap();
    {
        let store = open(dir.path());
        let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
        for i in 0..300 {
            let a = raw(i as u8 | 1, 8 + i);
            let h = store.put_blob(&a).unwrap();
            commit(&store, run, &format!("fp{i:04}"), vec![("a".into(), h, a.dtype, a.shape.clone())]).unwrap();
        }
        store.finish_run(run, Default::default(), 1, None).unwrap();
    }
    let db = dir.path().join(rp_store::INDEX_FILE);
    // Damage the pages of the index over `artifacts.blob`, which none of check's own queries read.
    let (root, page_size): (i64, i64) = {
        let c = rusqlite::Connection::open(&db).unwrap();
        let root = c
            .query_row("SELECT rootpage FROM sqlite_master WHERE name = 'artifacts_by_blob'", [], |r| r.get(0))
            .unwrap();
        let ps = c.query_row("PRAGMA page_size", [], |r| r.get(0)).unwrap();
        c.pragma_update(None, "wal_checkpoint", "TRUNCATE").unwrap();
        (root, ps)
    };
    let mut bytes = std::fs::read(&db).unwrap();
    let start = ((root - 1) * page_size) as usize;
    for b in &mut bytes[start + 8..start + page_size as usize] {
        *b = 0x5A;
    }
    std::fs::write(&db, &bytes).unwrap();
    let store = Store::open_read_only(dir.path(), &StoreOptions::default()).unwrap();
    let problems = store.check_consistency().unwrap();
    assert!(problems.iter().any(|p| p.contains("index database is damaged")), "{problems:#?}");
    drop(store);
    let store = open(dir.path());
    let e = store.begin_run("test", 1, "c", "{}", 1).unwrap_err();
    assert!(matches!(e, StoreError::DamagedIndex { .. }), "{e}");
    assert!(e.to_string().contains("damaged"), "{e}");
}

/// Defect 8: a cache on a full disk can still be read: opening read-only creates nothing but
/// SQLite's shared-memory file (where it can), and writes no content.
#[test]
fn read_only_open_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let a = raw(3, 1000);
    let hash = {
        let store = open(dir.path());
        let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
        let h = store.put_blob(&a).unwrap();
        commit(&store, run, "f1", vec![("a".into(), h.clone(), a.dtype, a.shape.clone())]).unwrap();
        store.finish_run(run, Default::default(), 1, None).unwrap();
        h
    };
    std::fs::remove_dir_all(dir.path().join("tmp")).unwrap();
    let before = listing(dir.path());
    let store = Store::open_read_only(dir.path(), &StoreOptions::default()).unwrap();
    assert_eq!(store.load::<u8>("f1", "a").unwrap().data, a.bytes);
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
    assert!(store.begin_run("test", 1, "c", "{}", 1).is_err(), "a read-only store accepted a run");
    drop(store);
    assert_eq!(listing(dir.path()), before, "opening read-only wrote into the cache");
    assert!(Store::open_read_only(&dir.path().join("none"), &StoreOptions::default()).is_err());
    let _ = hash;
}

fn listing(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let len = e.metadata().unwrap().len();
            if e.file_type().unwrap().is_dir() {
                todo.push(e.path());
            } else if name.ends_with("-shm") || (name.ends_with("-wal") && len == 0) {
                // What any SQLite reader of a WAL database may leave: shared memory, no content.
            } else {
                out.push((e.path().display().to_string(), std::fs::read(e.path()).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// A small tmpfs, when this process may mount one (root on Linux); `None` elsewhere.
struct SmallDisk(std::path::PathBuf, tempfile::TempDir);

impl SmallDisk {
    fn mount(kib: usize) -> Option<SmallDisk> {
        let dir = tempfile::tempdir().ok()?;
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
            .arg(dir.path())
            .stderr(std::process::Stdio::null())
            .status()
            .ok()?
            .success();
        ok.then(|| SmallDisk(dir.path().to_path_buf(), dir))
    }

    fn fill(&self) {
        let mut n = 0;
        loop {
            let p = self.0.join(format!("filler{n}"));
            if std::fs::write(&p, vec![1u8; 64 * 1024]).is_err() {
                // Shrink the last filler until even one more byte does not fit.
                let _ = std::fs::write(&p, b"");
                break;
            }
            n += 1;
        }
        let mut k = 0;
        while std::fs::write(self.0.join(format!("byte{k}")), vec![1u8; 512]).is_ok() {
            k += 1;
        }
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
        let _ = &self.1;
    }
}

/// Defect 8 and the out-of-space minor: on a full disk, reading works and a failed write
/// leaves no temporary file.
#[test]
fn full_disk_reads_and_leaves_no_temp_files() {
    let Some(disk) = SmallDisk::mount(2048) else {
        eprintln!("skipped: cannot mount a tmpfs here");
        return;
    };
    let cache = disk.0.join("cache");
    let a = raw(3, 1000);
    {
        let store = open(&cache);
        let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
        let h = store.put_blob(&a).unwrap();
        commit(&store, run, "f1", vec![("a".into(), h, a.dtype, a.shape.clone())]).unwrap();
        store.finish_run(run, Default::default(), 1, None).unwrap();
    }
    disk.fill();
    let store = Store::open_read_only(&cache, &StoreOptions::default()).unwrap();
    assert_eq!(store.load::<u8>("f1", "a").unwrap().data, a.bytes);
    assert_eq!(store.check_consistency().unwrap(), Vec::<String>::new());
    drop(store);
    // A writer on the full disk fails with an error, leaving no temporary file behind.
    if let Ok(store) = Store::open(&cache, &StoreOptions::default()) {
        let big: Vec<u8> = (0..400_000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
        let r = RawArray { dtype: DType::U8, shape: vec![big.len()], bytes: big };
        assert!(store.put_blob(&r).is_err(), "a 400 kB blob fit on a full disk");
    }
    let tmp: Vec<_> =
        std::fs::read_dir(cache.join("tmp")).map(|d| d.flatten().map(|e| e.path()).collect()).unwrap_or_default();
    assert!(tmp.is_empty(), "temporary files left: {tmp:?}");
}

/// Minor: a damaged version byte is reported as damage or a newer format, naming the artifact.
#[test]
fn damaged_version_byte_names_the_artifact() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(dir.path());
    let run = store.begin_run("test", 1, "c", "{}", 1).unwrap();
    let a = raw(3, 100);
    let h = store.put_blob(&a).unwrap();
    commit(&store, run, "f1", vec![("depth".into(), h.clone(), a.dtype, a.shape.clone())]).unwrap();
    let path = store.blob_path(&h);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[9] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let msg = store.load::<u8>("f1", "depth").unwrap_err().to_string();
    assert!(msg.contains("'depth'") && msg.contains("test"), "{msg}");
    assert!(msg.contains("corrupt"), "{msg}");
    assert!(!msg.contains("use a newer rightplace or another cache folder"), "{msg}");
}
