//! Datasets as the stages read them: the [`Source`] trait the import stage imports from and the
//! one-copy stages read bulk through ([`crate::bulk`]), its native and InLoc readers (kapture's is
//! in [`crate::import_kapture`]), and the item keys of what the import writes.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use rp_core::Grid;
use rp_core::dataset::{Candidate, DbImage, DbParts, Query, Scan};

use crate::Ctx;
use crate::codec::pose_cols;

/// A dataset the import stage can read, entity by entity.
pub trait Source: Send + Sync {
    /// Checks every file without keeping it; the first problem names the file. Returns the
    /// warnings a user should see (one line each: data that imports but is suspicious).
    fn validate(&self) -> anyhow::Result<Vec<String>>;
    /// Names of scans, database images and queries, each with bytes that change whenever the
    /// entity's content does (hashes of its files and its metadata).
    fn scans(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>>;
    fn db_images(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>>;
    fn queries(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>>;
    fn load_scan(&self, i: usize) -> anyhow::Result<Scan>;
    /// A scan's points alone (the default loads the whole scan).
    fn load_scan_points(&self, i: usize) -> anyhow::Result<Arc<Grid<f32>>> {
        Ok(Arc::new(self.load_scan(i)?.xyz))
    }
    fn load_db_image(&self, i: usize) -> anyhow::Result<DbImage>;
    /// A database image with only the arrays `parts` asks for (the default loads them all).
    fn load_db_parts(&self, i: usize, parts: DbParts) -> anyhow::Result<DbImage> {
        let _ = parts;
        self.load_db_image(i)
    }
    fn load_query(&self, i: usize) -> anyhow::Result<Query>;
    /// All candidates, grouped by query, in rank order within a query.
    fn candidates(&self) -> Vec<Candidate>;
    /// The dataset folder, if the source can be opened again from it (then the import keeps one
    /// copy of the bulk: see [`crate::bulk`]); `None` = the import copies it into the cache.
    fn root(&self) -> Option<&Path> {
        None
    }
    /// Index of a scan by name and its content bytes (as [`Source::scans`] gives them), for a
    /// stage reading a scan the import referenced. The default hashes every scan; sources
    /// override it with a lookup of one.
    fn scan_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        Ok(self.scans()?.into_iter().enumerate().find(|(_, (n, _))| n == name).map(|(i, (_, b))| (i, b)))
    }
    /// [`Source::scan_content`] for a database image.
    fn db_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        Ok(self.db_images()?.into_iter().enumerate().find(|(_, (n, _))| n == name).map(|(i, (_, b))| (i, b)))
    }
}

/// blake3 of a file's bytes. A process hashes each file once while its size and modification time
/// stay the same: a cut-out resampled from its scan counts the scan's points file as its content,
/// so without this every cut-out of a scan would hash the scan's file again (at InLoc size 36
/// cut-outs × 16 MB per scan, in every stage that reads them).
pub(crate) fn hash_file(path: &Path) -> anyhow::Result<[u8; 32]> {
    type Seen = std::sync::Mutex<std::collections::HashMap<std::path::PathBuf, (u64, std::time::SystemTime, [u8; 32])>>;
    static SEEN: std::sync::OnceLock<Seen> = std::sync::OnceLock::new();
    let seen = SEEN.get_or_init(Default::default);
    let mut f = std::fs::File::open(path).with_context(|| format!("{}", path.display()))?;
    let meta = f.metadata().with_context(|| format!("{}", path.display()))?;
    let stamp = meta.modified().ok().map(|m| (meta.len(), m));
    if let Some((len, modified)) = stamp
        && let Some(&(l, m, h)) = seen.lock().unwrap().get(path)
        && (l, m) == (len, modified)
    {
        return Ok(h);
    }
    let mut h = blake3::Hasher::new();
    std::io::copy(&mut f, &mut h).with_context(|| format!("{}", path.display()))?;
    let hash = *h.finalize().as_bytes();
    if let Some((len, modified)) = stamp {
        seen.lock().unwrap().insert(path.to_path_buf(), (len, modified, hash));
    }
    Ok(hash)
}

/// [`hash_files`] for files named relative to a dataset root.
fn entity_bytes(meta: &impl serde::Serialize, root: &Path, files: &[&str]) -> anyhow::Result<Vec<u8>> {
    let paths: Vec<std::path::PathBuf> = files.iter().map(|f| root.join(f)).collect();
    let refs: Vec<Option<&Path>> = paths.iter().map(|p| Some(p.as_path())).collect();
    hash_files(meta, &refs)
}

fn native_scan_bytes(ds: &rp_dataset::NativeDataset, e: &rp_dataset::manifest::ScanEntry) -> anyhow::Result<Vec<u8>> {
    entity_bytes(e, ds.root(), &[e.points_file(), &e.rgb])
}

fn native_db_bytes(ds: &rp_dataset::NativeDataset, e: &rp_dataset::manifest::DbImageEntry) -> anyhow::Result<Vec<u8>> {
    let mut files = vec![e.rgb.as_str()];
    match &e.xyz {
        Some(x) => files.push(x),
        // resampled from its scan: the scan's points are its content too
        None => files.extend(ds.manifest().scans.iter().filter(|s| s.name == e.scan).map(|s| s.points_file())),
    }
    files.extend(e.labels.as_deref());
    entity_bytes(e, ds.root(), &files)
}

impl Source for rp_dataset::NativeDataset {
    fn validate(&self) -> anyhow::Result<Vec<String>> {
        self.validate_all()?;
        Ok(vec![])
    }
    fn root(&self) -> Option<&Path> {
        Some(rp_dataset::NativeDataset::root(self))
    }
    fn scans(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        self.manifest().scans.iter().map(|e| Ok((e.name.clone(), native_scan_bytes(self, e)?))).collect()
    }
    fn db_images(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        self.manifest().db_images.iter().map(|e| Ok((e.name.clone(), native_db_bytes(self, e)?))).collect()
    }
    fn scan_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        let Some(i) = self.manifest().scans.iter().position(|e| e.name == name) else { return Ok(None) };
        Ok(Some((i, native_scan_bytes(self, &self.manifest().scans[i])?)))
    }
    fn db_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        let Some(i) = self.manifest().db_images.iter().position(|e| e.name == name) else { return Ok(None) };
        Ok(Some((i, native_db_bytes(self, &self.manifest().db_images[i])?)))
    }
    fn queries(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        self.manifest()
            .queries
            .iter()
            .map(|e| {
                let mut files = vec![e.rgb.as_str()];
                files.extend(e.labels.as_deref());
                files.extend(e.normals.as_deref());
                Ok((e.name.clone(), entity_bytes(e, self.root(), &files)?))
            })
            .collect()
    }
    fn load_scan(&self, i: usize) -> anyhow::Result<Scan> {
        Ok(rp_dataset::NativeDataset::load_scan(self, i)?)
    }
    fn load_db_image(&self, i: usize) -> anyhow::Result<DbImage> {
        Ok(rp_dataset::NativeDataset::load_db_image(self, i)?)
    }
    fn load_scan_points(&self, i: usize) -> anyhow::Result<Arc<Grid<f32>>> {
        Ok(rp_dataset::NativeDataset::load_scan_points(self, i)?)
    }
    fn load_db_parts(&self, i: usize, parts: DbParts) -> anyhow::Result<DbImage> {
        Ok(rp_dataset::NativeDataset::load_db_parts(self, i, parts)?)
    }
    fn load_query(&self, i: usize) -> anyhow::Result<Query> {
        Ok(rp_dataset::NativeDataset::load_query(self, i)?)
    }
    fn candidates(&self) -> Vec<Candidate> {
        rp_dataset::NativeDataset::candidates(self).to_vec()
    }
}

fn hash_files(meta: &impl serde::Serialize, files: &[Option<&Path>]) -> anyhow::Result<Vec<u8>> {
    let mut out = serde_json::to_vec(meta)?;
    for f in files.iter().flatten() {
        out.extend_from_slice(&hash_file(f)?);
    }
    Ok(out)
}

fn inloc_scan_bytes(e: &rp_inloc::ScanEntry) -> anyhow::Result<Vec<u8>> {
    let grid = e.grid.map(|g| format!("{g:?}"));
    hash_files(&(&e.name, grid), &[Some(&e.ptx), Some(&e.alignment)])
}

fn inloc_db_bytes(e: &rp_inloc::CutoutEntry) -> anyhow::Result<Vec<u8>> {
    let meta = (&e.name, e.scan, e.yaw_deg.to_bits());
    hash_files(&meta, &[Some(&e.jpg), Some(&e.mat), e.labels.as_deref()])
}

impl Source for rp_inloc::InlocDataset {
    fn validate(&self) -> anyhow::Result<Vec<String>> {
        self.validate_all()?;
        Ok(vec![])
    }
    fn root(&self) -> Option<&Path> {
        Some(rp_inloc::InlocDataset::root(self))
    }
    fn scans(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        rp_inloc::InlocDataset::scans(self).iter().map(|e| Ok((e.name.clone(), inloc_scan_bytes(e)?))).collect()
    }
    fn db_images(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        self.cutouts().iter().map(|e| Ok((e.name.clone(), inloc_db_bytes(e)?))).collect()
    }
    fn scan_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        let scans = rp_inloc::InlocDataset::scans(self);
        let Some(i) = scans.iter().position(|e| e.name == name) else { return Ok(None) };
        Ok(Some((i, inloc_scan_bytes(&scans[i])?)))
    }
    fn db_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        let Some(i) = self.cutouts().iter().position(|e| e.name == name) else { return Ok(None) };
        Ok(Some((i, inloc_db_bytes(&self.cutouts()[i])?)))
    }
    fn queries(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        rp_inloc::InlocDataset::queries(self)
            .iter()
            .map(|e| {
                let pose = e.gt_camera_from_world.as_ref().map(pose_cols).map(|p| p.map(f64::to_bits));
                let meta = (&e.name, e.split.as_str(), pose);
                let files = [Some(e.jpg.as_path()), e.lossless.as_deref(), e.labels.as_deref(), e.normals.as_deref()];
                Ok((e.name.clone(), hash_files(&meta, &files)?))
            })
            .collect()
    }
    fn load_scan(&self, i: usize) -> anyhow::Result<Scan> {
        Ok(rp_inloc::InlocDataset::load_scan(self, i)?)
    }
    fn load_db_image(&self, i: usize) -> anyhow::Result<DbImage> {
        Ok(rp_inloc::InlocDataset::load_db_image(self, i)?)
    }
    fn load_query(&self, i: usize) -> anyhow::Result<Query> {
        Ok(rp_inloc::InlocDataset::load_query(self, i)?)
    }
    fn candidates(&self) -> Vec<Candidate> {
        rp_inloc::InlocDataset::candidates(self).to_vec()
    }
}

/// Opens the dataset named by the config (or `path_override`).
pub fn open_source(ctx: &Ctx<'_>, path_override: Option<&Path>) -> anyhow::Result<Box<dyn Source>> {
    let path = path_override.map(Path::to_path_buf).unwrap_or_else(|| ctx.cfg.resolve(&ctx.cfg.dataset.path));
    open_source_at(&ctx.cfg.dataset, &path)
}

/// Opens the dataset in `path` as `[dataset]` says (its format and reader options).
pub fn open_source_at(cfg: &rp_config::DatasetConfig, path: &Path) -> anyhow::Result<Box<dyn Source>> {
    match cfg.format {
        rp_config::DatasetFormat::Native => Ok(Box::new(rp_dataset::NativeDataset::open(path)?)),
        rp_config::DatasetFormat::Inloc => Ok(Box::new(rp_inloc::InlocDataset::open(path, &cfg.inloc)?)),
        rp_config::DatasetFormat::Kapture => Ok(Box::new(rp_kapture::KaptureDataset::open(path, &cfg.kapture)?)),
    }
}

/// Item key of a scan, database image, query or candidate list.
pub fn scan_key(name: &str) -> String {
    format!("scan/{name}")
}
pub fn db_key(name: &str) -> String {
    format!("db/{name}")
}
pub fn query_key(name: &str) -> String {
    format!("query/{name}")
}
pub fn candidates_key(query: &str) -> String {
    format!("cand/{query}")
}
