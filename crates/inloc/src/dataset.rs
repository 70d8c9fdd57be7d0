//! `InlocDataset`: indexes an InLoc-layout folder, then loads scans, cut-outs (database images),
//! queries and candidates as rp-core records, one at a time.

use crate::cutout::{self, CutoutMat};
use crate::error::{InlocError, Result, io_err, layout};
use crate::images;
use crate::imglist::{self, ImgListQuery};
use crate::layout::*;
use crate::options::{InlocOptions, QueryNaming};
use crate::ptx;
use rp_core::dataset::{Candidate, DbImage, Query, Scan, Split};
use rp_core::{Grid, Intrinsics, Iso3};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Default candidate files looked for in the root, in this order.
pub const DEFAULT_CANDIDATE_FILES: [&str; 2] = ["candidates.mat", "candidates.txt"];
/// InLoc_demo's DensePE shortlist (`ht_top100_densePE_localization.m` saves it, variable
/// `ImgList`), read when no [`DEFAULT_CANDIDATE_FILES`] exists; the export writes the training
/// queries' list in [`TRAIN_SHORTLIST`].
pub const DEFAULT_SHORTLIST: &str = "outputs/densePE_top100_shortlist.mat";
pub const TRAIN_SHORTLIST: &str = "outputs/train/densePE_top100_shortlist.mat";
/// Default list of training queries (file names, one a line, `#` comments), relative to the root.
pub const DEFAULT_TRAIN_LIST: &str = "query/train.txt";
/// Default ground-truth pose file, relative to the root.
pub const DEFAULT_POSES_FILE: &str = "query/poses.txt";

/// A scan found in `database/scans/<floor>/<scene>_scan_<id>.ptx.mat`.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanEntry {
    /// `<floor>_<id>`.
    pub name: String,
    pub floor: String,
    pub scene: String,
    pub id: String,
    pub ptx: PathBuf,
    /// From the `<scene>_scan_<id>.grid.txt` sidecar or the options; `None`: one row.
    pub grid: Option<GridShape>,
    pub alignment: PathBuf,
    pub world_from_scan: Iso3,
}

/// A cut-out found in `database/cutouts/<floor>/<id>/<scene>_cutout_<id>_<θ>_<φ>.jpg`.
#[derive(Clone, Debug, PartialEq)]
pub struct CutoutEntry {
    /// `<scan>_yaw<θ>_pitch<±φ>` (see [`db_image_name`]).
    pub name: String,
    /// Index of its scan.
    pub scan: usize,
    pub jpg: PathBuf,
    pub mat: PathBuf,
    /// `<floor>/<id>/<file>.jpg`, as InLoc's ImgList `topNname` names it.
    pub rel_path: String,
    pub labels: Option<PathBuf>,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub camera_from_scan: Iso3,
}

/// A query photo found in one of the query folders.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryEntry {
    pub name: String,
    /// File name with extension (`IMG_0731.JPG`).
    pub file_name: String,
    pub split: Split,
    pub jpg: PathBuf,
    /// `<stem>.rgb.png`: exact pixels, preferred over the JPEG.
    pub lossless: Option<PathBuf>,
    pub labels: Option<PathBuf>,
    pub normals: Option<PathBuf>,
    pub gt_camera_from_world: Option<Iso3>,
}

/// What [`InlocDataset::validate_all`] checked.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ValidationReport {
    pub scans: usize,
    pub db_images: usize,
    pub queries: usize,
    pub candidates: usize,
    /// Candidates whose pose is NaN (a localiser failure, kept with `camera_from_world: None`).
    pub failed_candidates: usize,
    pub points: usize,
}

/// An indexed InLoc-layout dataset.
#[derive(Clone, Debug)]
pub struct InlocDataset {
    root: PathBuf,
    opts: InlocOptions,
    floors: Vec<String>,
    scans: Vec<ScanEntry>,
    cutouts: Vec<CutoutEntry>,
    queries: Vec<QueryEntry>,
    candidates: Vec<Candidate>,
}

/// Sorted entries of a folder: `(file name, path, is_dir)`.
fn list_dir(dir: &Path) -> Result<Vec<(String, PathBuf, bool)>> {
    let rd = std::fs::read_dir(dir).map_err(|e| io_err(dir, e))?;
    let mut out = vec![];
    for e in rd {
        let e = e.map_err(|e| io_err(dir, e))?;
        let path = e.path();
        let Some(name) = e.file_name().to_str().map(String::from) else {
            return Err(layout(&path, "file name is not UTF-8"));
        };
        let is_dir = path.is_dir();
        out.push((name, path, is_dir));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

fn existing(p: PathBuf) -> Option<PathBuf> {
    p.is_file().then_some(p)
}

/// A query photo file: `.jpg`, `.jpeg` or `.png`, but not one of the sidecars
/// (`<stem>.labels.png`, `<stem>.rgb.png`).
fn is_photo(name: &str) -> bool {
    let l = name.to_ascii_lowercase();
    if l.ends_with(LABELS_SUFFIX) || l.ends_with(LOSSLESS_SUFFIX) {
        return false;
    }
    l.ends_with(".jpg") || l.ends_with(".jpeg") || l.ends_with(".png")
}

fn stem(file_name: &str) -> &str {
    file_name.rsplit_once('.').map_or(file_name, |(s, _)| s)
}

impl InlocDataset {
    /// Indexes the layout under `root`: scans with their alignments (read and checked rigid),
    /// cut-outs (names parsed, `.jpg.mat` present), queries, ground-truth poses and candidates.
    /// Arrays are read later, by the loaders.
    pub fn open(root: &Path, opts: &InlocOptions) -> Result<InlocDataset> {
        let scans_dir = root.join(SCANS_DIR);
        if !scans_dir.is_dir() {
            return Err(InlocError::Missing { path: scans_dir, what: "folder of scans (database/scans/<floor>/)" });
        }
        let mut scans = vec![];
        let mut floors = vec![];
        for (floor, fdir, is_dir) in list_dir(&scans_dir)? {
            if !is_dir {
                continue;
            }
            let mut any = false;
            for (file, path, _) in list_dir(&fdir)? {
                if !file.ends_with(SCAN_SUFFIX) {
                    continue;
                }
                let (scene, id) = parse_scan_file(&file)
                    .ok_or_else(|| layout(&path, "scan file name is not <scene>_scan_<id>.ptx.mat"))?;
                let sidecar = fdir.join(format!("{scene}_scan_{id}{GRID_SUFFIX}"));
                let grid = if sidecar.is_file() {
                    Some(read_grid_sidecar(&sidecar)?)
                } else {
                    opts.scan_grid.map(|[rows, cols]| GridShape { rows, cols, order: opts.scan_order })
                };
                let alignment = root.join(alignment_rel_path(&floor, &scene, &id));
                if !alignment.is_file() {
                    return Err(InlocError::Missing { path: alignment, what: "alignment (P_after) of a scan" });
                }
                let world_from_scan = read_alignment(&alignment)?;
                scans.push(ScanEntry {
                    name: scan_name(&floor, &id),
                    floor: floor.clone(),
                    scene,
                    id,
                    ptx: path,
                    grid,
                    alignment,
                    world_from_scan,
                });
                any = true;
            }
            if any {
                floors.push(floor);
            }
        }
        scans.sort_by(|a, b| a.name.cmp(&b.name));
        for w in scans.windows(2) {
            if w[0].name == w[1].name {
                return Err(layout(&w[1].ptx, format!("scan name {} also used by {}", w[1].name, w[0].ptx.display())));
            }
        }
        let scan_index: BTreeMap<(String, String), usize> =
            scans.iter().enumerate().map(|(i, s)| ((s.floor.clone(), s.id.clone()), i)).collect();

        let mut cutouts = vec![];
        let cut_dir = root.join(CUTOUTS_DIR);
        if cut_dir.is_dir() {
            for (floor, fdir, is_dir) in list_dir(&cut_dir)? {
                if !is_dir {
                    continue;
                }
                for (id, idir, is_dir) in list_dir(&fdir)? {
                    if !is_dir {
                        continue;
                    }
                    for (file, jpg, _) in list_dir(&idir)? {
                        if !file.ends_with(".jpg") {
                            continue;
                        }
                        let (_scene, fid, yaw, pitch) = parse_cutout_file(&file).ok_or_else(|| {
                            layout(&jpg, "cut-out file name is not <scene>_cutout_<id>_<theta>_<phi>.jpg")
                        })?;
                        if let Some(why) = cutout_angle_range_error(yaw, pitch) {
                            return Err(layout(&jpg, format!("cut-out name: {why}")));
                        }
                        if fid != id {
                            return Err(layout(&jpg, format!("cut-out of scan {fid} is in the folder of scan {id}")));
                        }
                        let scan = *scan_index.get(&(floor.clone(), id.clone())).ok_or_else(|| {
                            layout(&jpg, format!("cut-out of scan {}, which has no .ptx.mat", scan_name(&floor, &id)))
                        })?;
                        let mat = idir.join(format!("{file}.mat"));
                        if !mat.is_file() {
                            return Err(InlocError::Missing { path: mat, what: "cut-out .jpg.mat (XYZcut)" });
                        }
                        let labels = existing(idir.join(format!("{}{LABELS_SUFFIX}", stem(&file))));
                        cutouts.push(CutoutEntry {
                            name: db_image_name(&scans[scan].name, yaw, pitch),
                            scan,
                            jpg,
                            mat,
                            rel_path: format!("{floor}/{id}/{file}"),
                            labels,
                            yaw_deg: yaw,
                            pitch_deg: pitch,
                            camera_from_scan: cutout_camera_from_scan(yaw, pitch),
                        });
                    }
                }
            }
        }
        cutouts.sort_by(|a, b| a.name.cmp(&b.name));
        for w in cutouts.windows(2) {
            if w[0].name == w[1].name {
                return Err(layout(
                    &w[1].jpg,
                    format!("database image name {} also used by {}", w[1].name, w[0].jpg.display()),
                ));
            }
        }

        let train_list = match &opts.train_queries {
            Some(p) => Some(root.join(p)),
            None => existing(root.join(DEFAULT_TRAIN_LIST)),
        };
        let train_names: BTreeSet<String> = match &train_list {
            Some(p) => rp_io::read_text(p, rp_io::TextLimits::DEFAULT)
                .map_err(|e| io_err(p, e))?
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .map(String::from)
                .collect(),
            None => BTreeSet::new(),
        };
        let mut queries = vec![];
        for set in &opts.query_sets {
            let dir = root.join(&set.dir);
            if !dir.is_dir() {
                continue;
            }
            for (file, jpg, is_dir) in list_dir(&dir)? {
                if is_dir || !is_photo(&file) {
                    continue;
                }
                let st = stem(&file).to_string();
                let side = |suffix: &str| {
                    existing(dir.join(format!("{st}{suffix}")))
                        .or_else(|| existing(dir.join(format!("{file}{suffix}"))))
                };
                queries.push(QueryEntry {
                    name: match opts.query_naming {
                        QueryNaming::FileName => file.clone(),
                        QueryNaming::Stem => st.clone(),
                    },
                    lossless: existing(dir.join(format!("{st}{LOSSLESS_SUFFIX}"))),
                    labels: side(LABELS_SUFFIX),
                    normals: side(NORMALS_SUFFIX),
                    split: if train_names.contains(&file) { Split::Train } else { set.split.split() },
                    file_name: file,
                    jpg,
                    gt_camera_from_world: None,
                });
            }
        }
        queries.sort_by(|a, b| a.name.cmp(&b.name));
        for w in queries.windows(2) {
            if w[0].name == w[1].name {
                return Err(layout(&w[1].jpg, format!("query name {} also used by {}", w[1].name, w[0].jpg.display())));
            }
        }
        let mut query_keys: BTreeMap<String, usize> = BTreeMap::new();
        for (i, q) in queries.iter().enumerate() {
            for k in [q.name.clone(), q.file_name.clone(), stem(&q.file_name).to_string()] {
                query_keys.entry(k).or_insert(i);
            }
        }

        let poses = match &opts.query_poses {
            Some(p) => Some(root.join(p)),
            None => existing(root.join(DEFAULT_POSES_FILE)),
        };
        if let Some(path) = poses {
            read_poses(&path, &query_keys, &mut queries)?;
        }

        let mut ds = InlocDataset {
            root: root.to_path_buf(),
            opts: opts.clone(),
            floors,
            scans,
            cutouts,
            queries,
            candidates: vec![],
        };
        let cand_paths: Vec<PathBuf> = match &opts.candidates {
            Some(p) => vec![root.join(p)],
            None => match DEFAULT_CANDIDATE_FILES.iter().map(|f| root.join(f)).find(|p| p.is_file()) {
                Some(p) => vec![p],
                None => [DEFAULT_SHORTLIST, TRAIN_SHORTLIST].iter().filter_map(|f| existing(root.join(f))).collect(),
            },
        };
        for path in cand_paths {
            let more = ds.read_candidates(&path, &query_keys)?;
            ds.candidates.extend(more);
        }
        ds.candidates.sort_by(|a, b| a.query.cmp(&b.query).then(a.rank.cmp(&b.rank)));
        Ok(ds)
    }

    fn read_candidates(&self, path: &Path, query_keys: &BTreeMap<String, usize>) -> Result<Vec<Candidate>> {
        let db_keys: BTreeMap<&str, usize> = self
            .cutouts
            .iter()
            .enumerate()
            .flat_map(|(i, c)| [(c.name.as_str(), i), (c.rel_path.as_str(), i)])
            .collect();
        let lists: Vec<ImgListQuery> = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mat")) {
            imglist::read_imglist(path, &self.opts.imglist_variable)?
        } else {
            let text = rp_io::read_text(path, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(path, e))?;
            let qs: BTreeSet<&str> = query_keys.keys().map(String::as_str).collect();
            let ds: BTreeSet<&str> = db_keys.keys().copied().collect();
            let parsed = rp_dataset::reader::parse_candidates(path, &text, &qs, &ds)?;
            let mut lists: Vec<ImgListQuery> = vec![];
            for c in parsed {
                if lists.last().is_none_or(|l| l.0 != c.query) {
                    lists.push((c.query.clone(), vec![]));
                }
                if let Some(l) = lists.last_mut() {
                    l.1.push((c.db_image, c.score, c.camera_from_world));
                }
            }
            lists
        };
        let is_mat = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mat"));
        let mut out = vec![];
        for (qi, (query, cands)) in lists.into_iter().enumerate() {
            let place =
                |what: String| if is_mat { format!("{}({}).{what}", self.opts.imglist_variable, qi + 1) } else { what };
            let q = *query_keys.get(&query).ok_or_else(|| InlocError::UnknownName {
                path: path.to_path_buf(),
                place: place("queryname".into()),
                kind: "query",
                name: query.clone(),
            })?;
            for (k, (db, score, pose)) in cands.into_iter().enumerate() {
                let d = *db_keys.get(db.as_str()).ok_or_else(|| InlocError::UnknownName {
                    path: path.to_path_buf(),
                    place: place(format!("topNname{{{}}} of query {query}", k + 1)),
                    kind: "database image",
                    name: db.clone(),
                })?;
                out.push(Candidate {
                    query: self.queries[q].name.clone(),
                    rank: 0,
                    db_image: self.cutouts[d].name.clone(),
                    camera_from_world: pose,
                    score,
                });
            }
        }
        // Grouped by query name, each group in list order, ranks counted per query.
        out.sort_by(|a, b| a.query.cmp(&b.query));
        let mut rank: BTreeMap<String, usize> = BTreeMap::new();
        for c in &mut out {
            let r = rank.entry(c.query.clone()).or_insert(0);
            c.rank = *r;
            *r += 1;
        }
        Ok(out)
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn options(&self) -> &InlocOptions {
        &self.opts
    }
    /// Floors that have scans, sorted.
    pub fn floors(&self) -> &[String] {
        &self.floors
    }
    pub fn scans(&self) -> &[ScanEntry] {
        &self.scans
    }
    pub fn cutouts(&self) -> &[CutoutEntry] {
        &self.cutouts
    }
    pub fn queries(&self) -> &[QueryEntry] {
        &self.queries
    }
    pub fn num_scans(&self) -> usize {
        self.scans.len()
    }
    pub fn num_db_images(&self) -> usize {
        self.cutouts.len()
    }
    pub fn num_queries(&self) -> usize {
        self.queries.len()
    }
    /// All candidates, grouped by query (sorted by name), each group in rank order.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }
    /// The ImgList name (`<floor>/<id>/<file>.jpg`) of database image `db_name`.
    pub fn cutout_path(&self, db_name: &str) -> Option<&str> {
        self.cutouts.iter().find(|c| c.name == db_name).map(|c| c.rel_path.as_str())
    }
    /// The file name of query `name` (what ImgList and the benchmark call it).
    pub fn query_file_name(&self, name: &str) -> Option<&str> {
        self.queries.iter().find(|q| q.name == name).map(|q| q.file_name.as_str())
    }

    /// Writes an ImgList for candidates named by record names, translating database images to
    /// cut-out paths and queries to file names (unknown names are an error).
    pub fn write_imglist(&self, path: &Path, per_query: &[ImgListQuery]) -> Result<()> {
        let mut out = Vec::with_capacity(per_query.len());
        for (q, cands) in per_query {
            let qf = self.query_file_name(q).ok_or_else(|| InlocError::UnknownName {
                path: path.to_path_buf(),
                place: "ImgList to write".into(),
                kind: "query",
                name: q.clone(),
            })?;
            let mut cs = Vec::with_capacity(cands.len());
            for (d, score, pose) in cands {
                let p = self.cutout_path(d).ok_or_else(|| InlocError::UnknownName {
                    path: path.to_path_buf(),
                    place: format!("ImgList to write, query {q}"),
                    kind: "database image",
                    name: d.clone(),
                })?;
                cs.push((p.to_string(), *score, *pose));
            }
            out.push((qf.to_string(), cs));
        }
        imglist::write_imglist(path, &out)
    }

    fn range_err(&self, kind: &str, i: usize) -> InlocError {
        layout(&self.root, format!("{kind} index {i} out of range"))
    }

    /// Loads scan `i` (sorted by name).
    pub fn load_scan(&self, i: usize) -> Result<Scan> {
        let e = self.scans.get(i).ok_or_else(|| self.range_err("scan", i))?;
        let s = ptx::read_ptx(&e.ptx, &self.opts.scan_variable, e.grid)?;
        Ok(Scan {
            name: e.name.clone(),
            floor: e.floor.clone(),
            world_from_scan: e.world_from_scan,
            xyz: s.xyz,
            rgb: s.rgb,
            projection: rp_core::dataset::ScanProjection::Panoramic,
        })
    }

    /// Loads database image (cut-out) `i` (sorted by name): pixels from `RGBcut` (or the JPEG),
    /// points from `XYZcut`, intrinsics from `Kcut`, the options or a fit, all checked by
    /// reprojecting `XYZcut` with the pose from the file name.
    pub fn load_db_image(&self, i: usize) -> Result<DbImage> {
        self.load_db_image_inner(i, false)
    }

    fn load_db_image_inner(&self, i: usize, decode_jpeg: bool) -> Result<DbImage> {
        let e = self.cutouts.get(i).ok_or_else(|| self.range_err("database image", i))?;
        let scan = &self.scans[e.scan];
        let (jw, jh) = images::dimensions(&e.jpg)?;
        let CutoutMat { xyz, rgb, k } = cutout::read_cutout_mat(&e.mat, self.opts.prefer_rgbcut)?;
        if (xyz.width, xyz.height) != (jw, jh) {
            return Err(InlocError::SizeMismatch {
                path: e.mat.clone(),
                what: format!("XYZcut against the JPEG {}", e.jpg.display()),
                expected_w: jw,
                expected_h: jh,
                found_w: xyz.width,
                found_h: xyz.height,
            });
        }
        let jpeg = if rgb.is_none() || decode_jpeg { Some(images::read_rgb(&e.jpg)?) } else { None };
        let rgb = match (rgb, jpeg) {
            (Some(r), _) | (None, Some(r)) => r,
            (None, None) => images::read_rgb(&e.jpg)?,
        };
        let intrinsics = match k.or(self.opts.cutout_intrinsics) {
            Some(p) => {
                let k = p.with_size(xyz.width, xyz.height);
                k.validate()
                    .map_err(|err| InlocError::Cutout { path: e.mat.clone(), message: format!("intrinsics: {err}") })?;
                k
            }
            None => cutout::fit_intrinsics(&e.mat, &xyz, &e.camera_from_scan)?,
        };
        cutout::check_reprojection(&e.mat, &xyz, &e.camera_from_scan, &intrinsics, self.opts.max_cutout_residual_px)?;
        let labels = match &e.labels {
            Some(p) => Some(sized(p, images::read_labels(p)?, jw, jh, &e.name)?),
            None => None,
        };
        Ok(DbImage {
            name: e.name.clone(),
            scan: scan.name.clone(),
            intrinsics,
            camera_from_world: e.camera_from_scan * scan.world_from_scan.inverse(),
            rgb,
            xyz,
            labels,
        })
    }

    /// Loads query `i` (sorted by name): the photo upright (EXIF orientation applied; the
    /// lossless `<stem>.rgb.png` instead when present), shrunk by `query_scale` as InLoc's DensePV
    /// does (`imresize(I, s)`, [`images::imresize_rgb`]) with InLoc's camera: focal length
    /// `W_full · query_focal_over_width · s`, principal point at the centre of the shrunk image
    /// (`W/2`, `H/2` in continuous pixel coordinates = `(W−1)/2`, `(H−1)/2` 0-based).
    pub fn load_query(&self, i: usize) -> Result<Query> {
        let e = self.queries.get(i).ok_or_else(|| self.range_err("query", i))?;
        let rgb = match &e.lossless {
            Some(p) => images::read_rgb(p)?,
            None => images::read_photo(&e.jpg)?.0,
        };
        let (w, h) = (rgb.width, rgb.height);
        let fl = w as f64 * self.opts.query_focal_over_width;
        let full = Intrinsics::centered(w, h, fl);
        full.validate()
            .map_err(|err| layout(&e.jpg, format!("query intrinsics: {err} (check query_focal_over_width)")))?;
        let (intrinsics, scale) = match self.opts.query_scale {
            Some(s) if s != 1.0 => {
                if !(s.is_finite() && s > 0.0) {
                    return Err(layout(&e.jpg, format!("query_scale {s} must be positive")));
                }
                let (sw, sh) = rp_synth::imresize::imresize_size(w, h, s);
                let k = Intrinsics {
                    width: sw,
                    height: sh,
                    fx: fl * s,
                    fy: fl * s,
                    cx: sw as f64 / 2.0 - 0.5,
                    cy: sh as f64 / 2.0 - 0.5,
                };
                (k, Some(s))
            }
            _ => (full, None),
        };
        let (sw, sh) = (intrinsics.width, intrinsics.height);
        // Maps may be at full resolution or already at the scaled one.
        let fit = |p: &Path, g_w: usize, g_h: usize| -> Result<bool> {
            if (g_w, g_h) == (w, h) || (g_w, g_h) == (sw, sh) {
                Ok(true)
            } else {
                Err(InlocError::SizeMismatch {
                    path: p.to_path_buf(),
                    what: format!("query {}", e.name),
                    expected_w: w,
                    expected_h: h,
                    found_w: g_w,
                    found_h: g_h,
                })
            }
        };
        let labels = match &e.labels {
            Some(p) => {
                let l = images::read_labels(p)?;
                fit(p, l.width, l.height)?;
                Some(images::resize_nearest(&l, sw, sh))
            }
            None => None,
        };
        let normals = match &e.normals {
            Some(p) => {
                // at full resolution at most (the bound is checked before the file is read)
                let (shape, data) = rp_dataset::npy::read_f32_at_most(p, w * h * 3)?;
                if shape.len() != 3 || shape[2] != 3 {
                    return Err(layout(p, format!("normal map has shape {shape:?}, expected H×W×3")));
                }
                let n = Grid::from_vec(shape[1], shape[0], 3, data).map_err(|err| layout(p, err.to_string()))?;
                fit(p, n.width, n.height)?;
                Some(images::resize_nearest(&n, sw, sh))
            }
            None => None,
        };
        let rgb = match scale {
            Some(s) => images::imresize_rgb(&rgb, s),
            None => rgb,
        };
        Ok(Query {
            name: e.name.clone(),
            split: e.split,
            intrinsics,
            rgb,
            gt_camera_from_world: e.gt_camera_from_world,
            labels,
            normals,
        })
    }

    /// Loads and checks every scan, cut-out (including a full JPEG decode) and query, one at a
    /// time and without keeping them, so that an import can refuse a damaged dataset before it
    /// writes anything. Candidates were checked by [`InlocDataset::open`].
    pub fn validate_all(&self) -> Result<ValidationReport> {
        let mut r = ValidationReport {
            candidates: self.candidates.len(),
            failed_candidates: self.candidates.iter().filter(|c| c.camera_from_world.is_none()).count(),
            ..Default::default()
        };
        for i in 0..self.num_scans() {
            let s = self.load_scan(i)?;
            r.points += s.xyz.pixels();
            r.scans += 1;
        }
        for i in 0..self.num_db_images() {
            self.load_db_image_inner(i, true)?;
            r.db_images += 1;
        }
        for i in 0..self.num_queries() {
            self.load_query(i)?;
            r.queries += 1;
        }
        Ok(r)
    }
}

fn sized<T>(path: &Path, g: Grid<T>, w: usize, h: usize, entity: &str) -> Result<Grid<T>> {
    if (g.width, g.height) != (w, h) {
        return Err(InlocError::SizeMismatch {
            path: path.to_path_buf(),
            what: entity.to_string(),
            expected_w: w,
            expected_h: h,
            found_w: g.width,
            found_h: g.height,
        });
    }
    Ok(g)
}

/// Reads `name qw qx qy qz tx ty tz` lines (camera_from_world) into the queries.
fn read_poses(path: &Path, keys: &BTreeMap<String, usize>, queries: &mut [QueryEntry]) -> Result<()> {
    let text = rp_io::read_text(path, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(path, e))?;
    for (ln, line) in text.lines().enumerate() {
        let line_no = ln + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |message: String| InlocError::BadLine { path: path.to_path_buf(), line: line_no, message };
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 8 {
            return Err(bad(format!("expected `name qw qx qy qz tx ty tz`, found {} fields", f.len())));
        }
        let mut v = [0f64; 7];
        for (k, t) in f[1..].iter().enumerate() {
            v[k] = t.parse().map_err(|_| bad(format!("bad number {t:?}")))?;
        }
        let q = *keys.get(f[0]).ok_or_else(|| InlocError::UnknownName {
            path: path.to_path_buf(),
            place: format!("line {line_no}"),
            kind: "query",
            name: f[0].to_string(),
        })?;
        let pose = rp_core::pose::iso_from_qt([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]]).map_err(|source| {
            InlocError::NotRigid { path: path.to_path_buf(), what: format!("pose on line {line_no}"), source }
        })?;
        queries[q].gt_camera_from_world = Some(pose);
    }
    Ok(())
}
