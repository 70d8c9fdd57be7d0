//! The bulk of scans and database images (points, colours, labels) as the stages read it.
//!
//! With `[dataset] copy_into_cache = true` the import item holds the arrays. By default it holds
//! none: one copy of the bulk stays in the dataset folder, and the import item keeps a small
//! `source` artifact ([`SourceRef`]: dataset folder, format, entity, the blake3 of the entity's
//! content bytes — the same bytes that went into the import item's fingerprint). A stage reading
//! the entity opens the dataset (once per process), recomputes those content bytes and refuses
//! the files if they changed since the import (the error names the entity and says to rerun
//! rp-import), then loads the entity through the same reader the import used. So a cached result
//! never silently mixes old and new data; moving the dataset folder changes the import
//! fingerprints, so everything is imported again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use anyhow::Context;
use rp_core::Grid;
use rp_core::dataset::{DbImage, DbParts, Scan};
use rp_runner::ItemCtx;
use serde::{Deserialize, Serialize};

use crate::codec::load_grid;
use crate::source::{Source, db_key, scan_key};
use crate::stage;

/// Name of the reference artifact of a scan or database image imported without its bulk.
pub const SOURCE_ARTIFACT: &str = "source";

/// Where an imported entity's bulk is: what the import recorded instead of copying it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceRef {
    /// `[dataset] format` at import.
    pub format: String,
    /// The dataset folder, absolute.
    pub dataset: String,
    /// Scan or database image name.
    pub entity: String,
    /// blake3 (hex) of the entity's content bytes (its files' hashes and its metadata).
    pub content: String,
    /// blake3 (hex) of the `[dataset]` options the reader was opened with.
    pub options: String,
    /// Of a database image: its scan and the blake3 (hex) of the scan's content bytes, so a
    /// change found through the database image (whose content includes its scan's files) is
    /// blamed on the scan when the scan is what changed. Absent in caches imported before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scan: Option<(String, String)>,
}

impl SourceRef {
    /// The artifact bytes (JSON) as a `1 × n` grid.
    pub fn to_grid(&self) -> Grid<u8> {
        let bytes = serde_json::to_vec(self).unwrap_or_default();
        Grid { width: bytes.len(), height: 1, channels: 1, data: bytes }
    }
}

/// blake3 (hex) of content bytes.
pub fn content_hash(bytes: &[u8]) -> String {
    blake3::hash(bytes).to_hex().to_string()
}

/// blake3 (hex) of the reader options of `[dataset]` (everything but `path` and `preset`): the
/// format's own options (for the native format and InLoc, the InLoc options, as before kapture
/// kept one copy, so their existing references stay valid).
pub fn options_hash(cfg: &rp_config::DatasetConfig) -> String {
    let v = match cfg.format {
        rp_config::DatasetFormat::Kapture => serde_json::json!({ "format": cfg.format, "kapture": cfg.kapture }),
        _ => serde_json::json!({ "format": cfg.format, "inloc": cfg.inloc }),
    };
    content_hash(v.to_string().as_bytes())
}

type Sources = Mutex<BTreeMap<String, Arc<dyn Source>>>;

/// Datasets opened by this process, by folder.
fn sources() -> &'static Sources {
    static OPEN: OnceLock<Sources> = OnceLock::new();
    OPEN.get_or_init(Default::default)
}

fn open(cfg: &rp_config::DatasetConfig, r: &SourceRef) -> anyhow::Result<Arc<dyn Source>> {
    if r.options != options_hash(cfg) {
        anyhow::bail!("{} was imported with other [dataset] options than the config's; rerun rp-import", r.entity);
    }
    let mut open = sources().lock().unwrap();
    if let Some(s) = open.get(&r.dataset) {
        return Ok(s.clone());
    }
    // A moved or deleted dataset folder: the same hint as a changed file.
    let s: Arc<dyn Source> = Arc::from(crate::source::open_source_at(cfg, Path::new(&r.dataset)).map_err(|e| {
        anyhow::anyhow!(
            "the dataset {} that {} was imported from changed since it was imported (moved or deleted? {e:#}); rerun rp-import",
            r.dataset,
            r.entity
        )
    })?);
    open.insert(r.dataset.clone(), s.clone());
    Ok(s)
}

/// The reference an import item holds instead of its bulk, if it does.
fn source_ref(ictx: &ItemCtx<'_>, key: &str) -> anyhow::Result<Option<SourceRef>> {
    let fp = ictx.input_fingerprint(stage::IMPORT, key)?;
    if !ictx.store.artifacts(fp)?.iter().any(|a| a.name == SOURCE_ARTIFACT) {
        return Ok(None);
    }
    let raw = ictx.load_raw(stage::IMPORT, key, SOURCE_ARTIFACT)?;
    let r: SourceRef = serde_json::from_slice(&raw.bytes)
        .with_context(|| format!("artifact '{SOURCE_ARTIFACT}' of {}/{key}", stage::IMPORT))?;
    Ok(Some(r))
}

/// The reopened source of `r` and the entity's index there, after checking that the entity's
/// content (`content`: its index and content bytes) is what the import recorded.
fn verified(
    cfg: &rp_config::DatasetConfig,
    r: &SourceRef,
    kind: &str,
    content: impl Fn(&dyn Source, &str) -> anyhow::Result<Option<(usize, Vec<u8>)>>,
) -> anyhow::Result<(Arc<dyn Source>, usize)> {
    let src = open(cfg, r)?;
    // A file deleted (or unreadable) since the import is a change like any other.
    let found = content(src.as_ref(), &r.entity).map_err(|e| changed_because(r, kind, &r.entity, &format!("{e:#}")))?;
    let (i, bytes) = found.ok_or_else(|| gone(r, kind))?;
    if content_hash(&bytes) != r.content {
        // A database image's content holds its scan's files: blame the scan if it changed.
        if let Some((scan, hash)) = &r.scan {
            let now = src.scan_content(scan).ok().flatten().map(|(_, b)| content_hash(&b));
            if now.as_ref() != Some(hash) {
                let why = format!("found reading database image {}", r.entity);
                return Err(changed_because(r, "scan", scan, &why));
            }
        }
        return Err(changed(r, kind));
    }
    Ok((src, i))
}

fn changed(r: &SourceRef, kind: &str) -> anyhow::Error {
    anyhow::anyhow!("the files of {kind} {} in {} changed since it was imported; rerun rp-import", r.entity, r.dataset)
}

fn changed_because(r: &SourceRef, kind: &str, entity: &str, why: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "the files of {kind} {entity} in {} changed since it was imported ({why}); rerun rp-import",
        r.dataset
    )
}

fn gone(r: &SourceRef, kind: &str) -> anyhow::Error {
    anyhow::anyhow!("{kind} {} is no longer in the dataset {}; rerun rp-import", r.entity, r.dataset)
}

/// A scan's points and colours (`rows × cols × 3` each).
pub fn scan_arrays(
    cfg: &rp_config::DatasetConfig,
    ictx: &ItemCtx<'_>,
    name: &str,
) -> anyhow::Result<(Grid<f32>, Grid<u8>)> {
    let key = scan_key(name);
    let Some(r) = source_ref(ictx, &key)? else {
        let xyz: Grid<f32> = load_grid(ictx, stage::IMPORT, &key, "xyz")?;
        let rgb: Grid<u8> = load_grid(ictx, stage::IMPORT, &key, "rgb")?;
        return Ok((xyz, rgb));
    };
    let (src, i) = verified(cfg, &r, "scan", |src, name| src.scan_content(name))?;
    let Scan { xyz, rgb, .. } = src.load_scan(i)?;
    Ok((xyz, rgb))
}

/// A scan's points.
pub fn scan_points(cfg: &rp_config::DatasetConfig, ictx: &ItemCtx<'_>, name: &str) -> anyhow::Result<Arc<Grid<f32>>> {
    let key = scan_key(name);
    let Some(r) = source_ref(ictx, &key)? else {
        return Ok(Arc::new(load_grid(ictx, stage::IMPORT, &key, "xyz")?));
    };
    let (src, i) = verified(cfg, &r, "scan", |src, name| src.scan_content(name))?;
    src.load_scan_points(i)
}

/// What the stages read of a database image.
pub struct DbArrays {
    /// Empty (0 × 0) unless asked for.
    pub xyz: Grid<f32>,
    pub labels: Option<Grid<u16>>,
}

/// A database image's points (scan frame) if `with_xyz`, and its labels if `with_labels` (and it
/// has them).
pub fn db_arrays(
    cfg: &rp_config::DatasetConfig,
    ictx: &ItemCtx<'_>,
    name: &str,
    with_xyz: bool,
    with_labels: bool,
) -> anyhow::Result<DbArrays> {
    let key = db_key(name);
    let Some(r) = source_ref(ictx, &key)? else {
        let xyz = if with_xyz { load_grid(ictx, stage::IMPORT, &key, "xyz")? } else { empty() };
        let labels = with_labels.then(|| load_grid(ictx, stage::IMPORT, &key, "labels")).transpose()?;
        return Ok(DbArrays { xyz, labels });
    };
    let (src, i) = verified(cfg, &r, "database image", |src, name| src.db_content(name))?;
    let parts = DbParts { rgb: false, xyz: with_xyz, labels: with_labels };
    let DbImage { xyz, labels, .. } = src.load_db_parts(i, parts)?;
    Ok(DbArrays { xyz, labels })
}

fn empty<T>() -> Grid<T> {
    Grid { width: 0, height: 0, channels: 3, data: Vec::new() }
}

/// A database image's colours (`H × W × 3`).
pub fn db_rgb(cfg: &rp_config::DatasetConfig, ictx: &ItemCtx<'_>, name: &str) -> anyhow::Result<Grid<u8>> {
    let key = db_key(name);
    let Some(r) = source_ref(ictx, &key)? else {
        return load_grid(ictx, stage::IMPORT, &key, "rgb");
    };
    let (src, i) = verified(cfg, &r, "database image", |src, name| src.db_content(name))?;
    Ok(src.load_db_parts(i, DbParts { rgb: true, xyz: false, labels: false })?.rgb)
}

/// The absolute form of a dataset folder (what a [`SourceRef`] records).
pub fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}
