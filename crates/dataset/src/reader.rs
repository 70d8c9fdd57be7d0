//! `NativeDataset`: opens and validates a native dataset, then loads entities one at a time.

use crate::error::{DatasetError, Result, io_err};
use crate::manifest::*;
use crate::npy;
use image::DynamicImage;
use rp_core::dataset::{Candidate, DbImage, DbParts, Query, Scan, Split};
use rp_core::{Grid, Intrinsics, Iso3, ade20k};
use rp_synth::Dataset;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Number of fields on a line of `candidates.txt`.
const CANDIDATE_FIELDS: usize = 10;
const NUMBER_FIELDS: [&str; 8] = ["qw", "qx", "qy", "qz", "tx", "ty", "tz", "score"];

/// An opened native dataset: manifest and candidates in memory, arrays loaded on demand.
#[derive(Clone, Debug)]
pub struct NativeDataset {
    root: PathBuf,
    manifest: Manifest,
    candidates: Vec<Candidate>,
    /// The points of the scans read last, for cut-outs resampled from them (their cut-outs are
    /// read one after another: two slots serve two threads).
    recent_scans: Arc<Mutex<Vec<RecentScan>>>,
}

/// A scan's index and decoded points.
type RecentScan = (usize, Arc<Grid<f32>>);

/// Scans whose points [`NativeDataset`] keeps for resampling cut-outs.
const RECENT_SCANS: usize = 2;

/// What `validate_all` checked.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ValidationReport {
    pub scans: usize,
    pub db_images: usize,
    pub queries: usize,
    pub candidates: usize,
    pub files: usize,
}

impl NativeDataset {
    /// Reads and validates `dataset.json` and `candidates.txt` in `dir`.
    pub fn open(dir: &Path) -> Result<NativeDataset> {
        let path = dir.join(MANIFEST_FILE);
        let text = rp_io::read_text(&path, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(&path, e))?;
        let manifest: Manifest =
            serde_json::from_str(&text).map_err(|source| DatasetError::Json { path: path.clone(), source })?;
        let fmt = |message: String| DatasetError::Format { path: path.clone(), message };
        if manifest.format != FORMAT_NAME {
            return Err(fmt(format!("format is {:?}, expected {FORMAT_NAME:?}", manifest.format)));
        }
        if !READABLE_VERSIONS.contains(&manifest.version) {
            return Err(fmt(format!(
                "format version {} is not supported (expected one of {READABLE_VERSIONS:?})",
                manifest.version
            )));
        }
        let floors: BTreeSet<&str> = manifest.floors.iter().map(String::as_str).collect();
        unique(&path, "scan", manifest.scans.iter().map(|s| &s.name))?;
        unique(&path, "database image", manifest.db_images.iter().map(|s| &s.name))?;
        unique(&path, "query", manifest.queries.iter().map(|s| &s.name))?;
        let scans: BTreeSet<&str> = manifest.scans.iter().map(|s| s.name.as_str()).collect();
        let pose = |entity: &str, p: &PoseJson| -> Result<Iso3> {
            p.to_iso().map_err(|source| DatasetError::Pose { path: path.clone(), entity: entity.to_string(), source })
        };
        let intr = |entity: &str, k: &Intrinsics| -> Result<()> {
            k.validate().map_err(|source| DatasetError::Intrinsics {
                path: path.clone(),
                entity: entity.into(),
                source,
            })
        };
        for s in &manifest.scans {
            if !floors.contains(s.floor.as_str()) {
                return Err(fmt(format!("scan {} is on unknown floor {:?}", s.name, s.floor)));
            }
            pose(&s.name, &s.world_from_scan)?;
            s.projection.check_grid(s.rows, s.cols).map_err(|m| fmt(format!("scan {}: {m}", s.name)))?;
            match (&s.xyz, &s.range) {
                (Some(p), None) => relative(&path, p)?,
                (None, Some(p)) if s.projection.is_panoramic() => relative(&path, p)?,
                (None, Some(_)) => {
                    return Err(fmt(format!("scan {}: a range image needs a panoramic scan; give xyz", s.name)));
                }
                _ => return Err(fmt(format!("scan {} needs exactly one of xyz and range", s.name))),
            }
            relative(&path, &s.rgb)?;
        }
        for d in &manifest.db_images {
            if !scans.contains(d.scan.as_str()) {
                return Err(fmt(format!("database image {} names unknown scan {:?}", d.name, d.scan)));
            }
            pose(&d.name, &d.camera_from_world)?;
            intr(&d.name, &d.intrinsics)?;
            if d.xyz.is_none() && manifest.scans.iter().any(|s| s.name == d.scan && !s.projection.is_panoramic()) {
                return Err(fmt(format!(
                    "database image {} has no xyz, but its scan {} is not a panorama to resample them from",
                    d.name, d.scan
                )));
            }
            for p in [Some(&d.rgb), d.xyz.as_ref(), d.labels.as_ref()].into_iter().flatten() {
                relative(&path, p)?;
            }
        }
        for q in &manifest.queries {
            if Split::parse(&q.split).is_none() {
                return Err(fmt(format!("query {} has split {:?}, expected train or test", q.name, q.split)));
            }
            if let Some(p) = &q.camera_from_world {
                pose(&q.name, p)?;
            }
            intr(&q.name, &q.intrinsics)?;
            if let Some(s) = q.rgb_scale
                && !(s.is_finite() && s > 0.0 && s <= 1.0)
            {
                return Err(fmt(format!("query {} has rgb_scale {s}, expected a number in (0, 1]", q.name)));
            }
            for p in [Some(&q.rgb), q.labels.as_ref(), q.normals.as_ref()].into_iter().flatten() {
                relative(&path, p)?;
            }
        }
        relative(&path, &manifest.candidates)?;
        let cpath = dir.join(&manifest.candidates);
        let ctext = rp_io::read_text(&cpath, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(&cpath, e))?;
        let queries: BTreeSet<&str> = manifest.queries.iter().map(|q| q.name.as_str()).collect();
        let dbs: BTreeSet<&str> = manifest.db_images.iter().map(|d| d.name.as_str()).collect();
        let candidates = parse_candidates(&cpath, &ctext, &queries, &dbs)?;
        Ok(NativeDataset { root: dir.to_path_buf(), manifest, candidates, recent_scans: Default::default() })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }
    pub fn floors(&self) -> &[String] {
        &self.manifest.floors
    }
    pub fn num_scans(&self) -> usize {
        self.manifest.scans.len()
    }
    pub fn num_db_images(&self) -> usize {
        self.manifest.db_images.len()
    }
    pub fn num_queries(&self) -> usize {
        self.manifest.queries.len()
    }
    /// All candidates, grouped by query (sorted by name), each group in rank order.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    fn entry_err(&self, kind: &str, i: usize) -> DatasetError {
        DatasetError::Format { path: self.root.join(MANIFEST_FILE), message: format!("{kind} index {i} out of range") }
    }

    /// Loads scan `i` (manifest order).
    pub fn load_scan(&self, i: usize) -> Result<Scan> {
        let e = self.manifest.scans.get(i).ok_or_else(|| self.entry_err("scan", i))?;
        let xyz = self.scan_points(i)?;
        let xyz = Arc::try_unwrap(xyz).unwrap_or_else(|a| (*a).clone());
        let rgb_path = self.root.join(&e.rgb);
        let rgb = read_rgb(&rgb_path, Some((&e.name, e.cols, e.rows)))?;
        Ok(Scan {
            name: e.name.clone(),
            floor: e.floor.clone(),
            world_from_scan: self.pose(&e.name, &e.world_from_scan)?,
            xyz,
            rgb,
            projection: e.projection,
        })
    }

    /// Loads database image `i` (manifest order).
    pub fn load_db_image(&self, i: usize) -> Result<DbImage> {
        self.load_db_parts(i, DbParts::ALL)
    }

    /// The points of scan `i` (`rows × cols × 3`, scan frame), shared with the reader's cache of
    /// recently read scans (which the cut-outs resampled from them use).
    pub fn load_scan_points(&self, i: usize) -> Result<Arc<Grid<f32>>> {
        self.recent_scan_points(i)
    }

    /// [`Self::load_db_image`] with only the arrays `parts` asks for (the others empty grids,
    /// labels `None`): the points alone need no image decoding, the labels alone no resampling.
    pub fn load_db_parts(&self, i: usize, parts: DbParts) -> Result<DbImage> {
        let e = self.manifest.db_images.get(i).ok_or_else(|| self.entry_err("database image", i))?;
        let (w, h) = (e.intrinsics.width, e.intrinsics.height);
        let rgb_path = self.root.join(&e.rgb);
        let rgb = if parts.rgb {
            read_rgb(&rgb_path, Some((&e.name, w, h)))?
        } else {
            Grid { width: 0, height: 0, channels: 3, data: Vec::new() }
        };
        let xyz = match &e.xyz {
            _ if !parts.xyz => Grid { width: 0, height: 0, channels: 3, data: Vec::new() },
            Some(p) => {
                let xyz_path = self.root.join(p);
                read_grid3(&xyz_path, (&e.name, w, h))?
            }
            None => {
                let si = self
                    .manifest
                    .scans
                    .iter()
                    .position(|s| s.name == e.scan)
                    .ok_or_else(|| self.entry_err("scan of", i))?;
                let scan = &self.manifest.scans[si];
                let points = self.recent_scan_points(si)?;
                let camera_from_scan =
                    self.pose(&e.name, &e.camera_from_world)? * self.pose(&scan.name, &scan.world_from_scan)?;
                rp_synth::storage::resample_cutout_xyz(&points, &camera_from_scan, &e.intrinsics)
            }
        };
        let labels = match &e.labels {
            Some(p) if parts.labels => Some(read_labels(&self.root.join(p), (&e.name, w, h))?),
            _ => None,
        };
        Ok(DbImage {
            name: e.name.clone(),
            scan: e.scan.clone(),
            intrinsics: e.intrinsics,
            camera_from_world: self.pose(&e.name, &e.camera_from_world)?,
            rgb,
            xyz,
            labels,
        })
    }

    /// The full-resolution photo of query `i` and its scale (`rgb_scale`), if it has one.
    pub fn load_query_photo(&self, i: usize) -> Result<Option<rp_synth::QueryPhoto>> {
        let e = self.manifest.queries.get(i).ok_or_else(|| self.entry_err("query", i))?;
        let Some(scale) = e.rgb_scale else { return Ok(None) };
        let rgb_path = self.root.join(&e.rgb);
        // its size is checked after decoding (through its scale); the decoder's memory limit
        // bounds what a damaged header can ask for
        let full = read_rgb(&rgb_path, None)?;
        let (w, h) = rp_synth::imresize::imresize_size(full.width, full.height, scale);
        if (w, h) != (e.intrinsics.width, e.intrinsics.height) {
            return Err(DatasetError::Format {
                path: rgb_path,
                message: format!(
                    "photo of {}x{} shrinks by rgb_scale {scale} to {w}x{h}, not the query's {}x{}",
                    full.width, full.height, e.intrinsics.width, e.intrinsics.height
                ),
            });
        }
        Ok(Some(rp_synth::QueryPhoto { query: e.name.clone(), rgb: full, scale }))
    }

    /// Loads query `i` (manifest order); a full-resolution photo (`rgb_scale`) is shrunk by
    /// `rp_synth::imresize::imresize` to the working image.
    pub fn load_query(&self, i: usize) -> Result<Query> {
        self.load_query_with(i, true)
    }

    /// [`Self::load_query`]; with `shrink` false a full-resolution photo is decoded and its size
    /// checked but not shrunk (the query's `rgb` is then empty): what validation needs.
    fn load_query_with(&self, i: usize, shrink: bool) -> Result<Query> {
        let e = self.manifest.queries.get(i).ok_or_else(|| self.entry_err("query", i))?;
        let (w, h) = (e.intrinsics.width, e.intrinsics.height);
        let rgb_path = self.root.join(&e.rgb);
        let rgb = match self.load_query_photo(i)? {
            Some(p) if shrink => rp_synth::imresize::imresize(&p.rgb, p.scale),
            // load_query_photo checked that it shrinks to the query's size
            Some(_) => Grid { width: w, height: h, channels: 3, data: Vec::new() },
            None => read_rgb(&rgb_path, Some((&e.name, w, h)))?,
        };
        check_size(&rgb_path, &e.name, w, h, rgb.width, rgb.height)?;
        let labels = match &e.labels {
            Some(p) => Some(read_labels(&self.root.join(p), (&e.name, w, h))?),
            None => None,
        };
        let normals = match &e.normals {
            Some(p) => Some(read_grid3(&self.root.join(p), (&e.name, w, h))?),
            None => None,
        };
        let split = Split::parse(&e.split).ok_or_else(|| self.entry_err("query split", i))?;
        Ok(Query {
            name: e.name.clone(),
            split,
            intrinsics: e.intrinsics,
            rgb,
            gt_camera_from_world: e.camera_from_world.as_ref().map(|p| self.pose(&e.name, p)).transpose()?,
            labels,
            normals,
        })
    }

    /// The points of scan `i` from its `xyz` file or its `range` image, size-checked.
    fn scan_points(&self, i: usize) -> Result<Arc<Grid<f32>>> {
        let e = self.manifest.scans.get(i).ok_or_else(|| self.entry_err("scan", i))?;
        let path = self.root.join(e.points_file());
        let xyz = if e.range.is_some() {
            let range = read_gray16(&path, (&e.name, e.cols, e.rows))?;
            rp_synth::storage::range_mm_to_xyz(&range)
        } else {
            read_grid3(&path, (&e.name, e.cols, e.rows))?
        };
        Ok(Arc::new(xyz))
    }

    /// [`Self::scan_points`] through the small cache of recently read scans.
    fn recent_scan_points(&self, i: usize) -> Result<Arc<Grid<f32>>> {
        if let Some((_, p)) = self.recent_scans.lock().unwrap().iter().find(|(j, _)| *j == i) {
            return Ok(p.clone());
        }
        let p = self.scan_points(i)?;
        let mut recent = self.recent_scans.lock().unwrap();
        if !recent.iter().any(|(j, _)| *j == i) {
            if recent.len() >= RECENT_SCANS {
                recent.remove(0);
            }
            recent.push((i, p.clone()));
        }
        Ok(p)
    }

    fn pose(&self, entity: &str, p: &PoseJson) -> Result<Iso3> {
        p.to_iso().map_err(|source| DatasetError::Pose {
            path: self.root.join(MANIFEST_FILE),
            entity: entity.to_string(),
            source,
        })
    }

    /// Loads and checks every file (existence, decodability, sizes, label range), one at a time.
    pub fn validate_all(&self) -> Result<ValidationReport> {
        use rayon::prelude::*;
        // In parallel, entity by entity (memory: one entity per thread); the error reported is
        // the first in manifest order, whatever the threads' timing.
        fn first<T: Send>(n: usize, f: impl Fn(usize) -> Result<T> + Sync + Send) -> Result<Vec<T>> {
            (0..n).into_par_iter().map(f).collect::<Vec<_>>().into_iter().collect()
        }
        let mut r = ValidationReport { candidates: self.candidates.len(), files: 2, ..Default::default() };
        r.scans = first(self.num_scans(), |i| self.load_scan(i).map(|_| ()))?.len();
        r.files += 2 * r.scans;
        // Cut-out points resampled from their (already checked) scan have no file to check.
        let db_files = first(self.num_db_images(), |i| {
            let stored = self.manifest.db_images[i].xyz.is_some();
            let d = self.load_db_parts(i, DbParts { xyz: stored, ..DbParts::ALL })?;
            Ok(1 + stored as usize + d.labels.is_some() as usize)
        })?;
        r.db_images = db_files.len();
        r.files += db_files.iter().sum::<usize>();
        // A full-resolution photo is decoded and its size checked, not shrunk.
        let q_files = first(self.num_queries(), |i| {
            let q = self.load_query_with(i, false)?;
            Ok(1 + q.labels.is_some() as usize + q.normals.is_some() as usize)
        })?;
        r.queries = q_files.len();
        r.files += q_files.iter().sum::<usize>();
        Ok(r)
    }

    /// Loads everything into memory (small datasets only).
    pub fn load_all(&self) -> Result<Dataset> {
        Ok(Dataset {
            floors: self.manifest.floors.clone(),
            scans: (0..self.num_scans()).map(|i| self.load_scan(i)).collect::<Result<_>>()?,
            db_images: (0..self.num_db_images()).map(|i| self.load_db_image(i)).collect::<Result<_>>()?,
            queries: (0..self.num_queries()).map(|i| self.load_query(i)).collect::<Result<_>>()?,
            candidates: self.candidates.clone(),
            query_photos: (0..self.num_queries())
                .filter_map(|i| self.load_query_photo(i).transpose())
                .collect::<Result<_>>()?,
        })
    }
}

fn unique<'a>(path: &Path, kind: &'static str, names: impl Iterator<Item = &'a String>) -> Result<()> {
    let mut seen = BTreeSet::new();
    for n in names {
        if !seen.insert(n.as_str()) {
            return Err(DatasetError::DuplicateName { path: path.to_path_buf(), kind, name: n.clone() });
        }
    }
    Ok(())
}

/// Paths in the manifest must stay inside the dataset directory.
fn relative(manifest: &Path, p: &str) -> Result<()> {
    let ok = !p.is_empty() && Path::new(p).components().all(|c| matches!(c, Component::Normal(_)));
    if ok {
        Ok(())
    } else {
        Err(DatasetError::Format {
            path: manifest.to_path_buf(),
            message: format!("file path {p:?} must be relative and inside the dataset"),
        })
    }
}

fn check_size(path: &Path, entity: &str, ew: usize, eh: usize, w: usize, h: usize) -> Result<()> {
    if (ew, eh) != (w, h) {
        return Err(DatasetError::SizeMismatch {
            path: path.to_path_buf(),
            entity: entity.to_string(),
            expected_w: ew,
            expected_h: eh,
            found_w: w,
            found_h: h,
        });
    }
    Ok(())
}

/// What a file must hold: its entity's name and the width and height it must have (checked from
/// the file's header before the body is read or decoded).
type Expect<'a> = (&'a str, usize, usize);

fn read_grid3(path: &Path, (entity, w, h): Expect<'_>) -> Result<Grid<f32>> {
    let (shape, data) = npy::read_f32_at_most(path, w * h * 3)?;
    if shape.len() != 3 || shape[2] != 3 {
        return Err(DatasetError::Npy { path: path.to_path_buf(), message: format!("shape {shape:?} is not H×W×3") });
    }
    check_size(path, entity, w, h, shape[1], shape[0])?;
    Grid::from_vec(shape[1], shape[0], 3, data)
        .map_err(|e| DatasetError::Npy { path: path.to_path_buf(), message: e.to_string() })
}

/// Decodes a PNG streamed from its file; with `expect`, its header's size is checked first.
fn decode(path: &Path, expect: Option<Expect<'_>>) -> Result<DynamicImage> {
    use image::ImageDecoder;
    let f = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let reader = image::ImageReader::with_format(std::io::BufReader::new(f), image::ImageFormat::Png);
    let image_err = |source| DatasetError::Image { path: path.to_path_buf(), source };
    let decoder = reader.into_decoder().map_err(image_err)?;
    if let Some((entity, w, h)) = expect {
        let (dw, dh) = decoder.dimensions();
        check_size(path, entity, w, h, dw as usize, dh as usize)?;
    }
    DynamicImage::from_decoder(decoder).map_err(image_err)
}

fn read_rgb(path: &Path, expect: Option<Expect<'_>>) -> Result<Grid<u8>> {
    match decode(path, expect)? {
        DynamicImage::ImageRgb8(img) => {
            let (w, h) = img.dimensions();
            Ok(Grid { width: w as usize, height: h as usize, channels: 3, data: img.into_raw() })
        }
        other => Err(DatasetError::ImageKind {
            path: path.to_path_buf(),
            expected: "8-bit RGB",
            found: format!("{:?}", other.color()),
        }),
    }
}

/// A 16-bit grayscale PNG as it is (a millimetre range image).
fn read_gray16(path: &Path, expect: Expect<'_>) -> Result<Grid<u16>> {
    match decode(path, Some(expect))? {
        DynamicImage::ImageLuma16(img) => {
            let (w, h) = img.dimensions();
            Ok(Grid { width: w as usize, height: h as usize, channels: 1, data: img.into_raw() })
        }
        other => Err(DatasetError::ImageKind {
            path: path.to_path_buf(),
            expected: "16-bit grayscale",
            found: format!("{:?}", other.color()),
        }),
    }
}

fn read_labels(path: &Path, expect: Expect<'_>) -> Result<Grid<u16>> {
    let g = read_gray16(path, expect)?;
    if let Some(&value) = g.data.iter().find(|&&v| v > ade20k::NUM_CLASSES) {
        return Err(DatasetError::BadLabel { path: path.to_path_buf(), value, max: ade20k::NUM_CLASSES });
    }
    Ok(g)
}

/// Parses `candidates.txt`; ranks count per query in line order.
pub fn parse_candidates(
    path: &Path,
    text: &str,
    queries: &BTreeSet<&str>,
    dbs: &BTreeSet<&str>,
) -> Result<Vec<Candidate>> {
    let mut out = vec![];
    let mut rank: BTreeMap<String, usize> = BTreeMap::new();
    for (ln, line) in text.lines().enumerate() {
        let line_no = ln + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != CANDIDATE_FIELDS {
            return Err(DatasetError::BadLine {
                path: path.to_path_buf(),
                line: line_no,
                message: format!("expected {CANDIDATE_FIELDS} fields, found {}", f.len()),
            });
        }
        if !queries.contains(f[0]) {
            return Err(DatasetError::UnknownName {
                path: path.to_path_buf(),
                line: line_no,
                kind: "query",
                name: f[0].into(),
            });
        }
        if !dbs.contains(f[1]) {
            return Err(DatasetError::UnknownName {
                path: path.to_path_buf(),
                line: line_no,
                kind: "database image",
                name: f[1].into(),
            });
        }
        let mut v = [0.0f64; 8];
        for (k, text) in f[2..].iter().enumerate() {
            v[k] = text.parse::<f64>().map_err(|_| DatasetError::BadNumber {
                path: path.to_path_buf(),
                line: line_no,
                field: NUMBER_FIELDS[k],
                text: text.to_string(),
            })?;
        }
        if !v[7].is_finite() {
            return Err(DatasetError::BadNumber {
                path: path.to_path_buf(),
                line: line_no,
                field: "score",
                text: f[9].into(),
            });
        }
        let pose = if v[..7].iter().any(|x| x.is_nan()) {
            None // the localiser failed (InLoc writes NaN poses)
        } else {
            Some(rp_core::pose::iso_from_qt([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]]).map_err(|source| {
                DatasetError::Pose { path: path.to_path_buf(), entity: format!("line {line_no}"), source }
            })?)
        };
        let r = rank.entry(f[0].to_string()).or_insert(0);
        out.push(Candidate {
            query: f[0].into(),
            rank: *r,
            db_image: f[1].into(),
            camera_from_world: pose,
            score: v[7],
        });
        *r += 1;
    }
    Ok(out)
}
