//! The kapture 1.1 text format read into rightplace's dataset records: a `mapping` part whose
//! RGB-D frames (a depth map and a colour image per timestamp, from separate sensors) become
//! perspective scans and database images, a `query` part whose images become queries (with
//! ground truth where its trajectories give one), and a candidate file in the benchmark's text
//! format. The conventions are in the crate's README.

pub mod error;
pub mod text;
pub mod write;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use rp_core::dataset::{Candidate, DbImage, Query, Scan, ScanProjection, Split};
use rp_core::{Grid, Intrinsics, Iso3};
use serde::{Deserialize, Serialize};

pub use error::{KaptureError, Result};
use error::{io_err, line_err};
use text::{Part, RECORDS_CAMERA_FILE, RECORDS_DEPTH_FILE, Record};

/// How record names are made from a record's path (relative to `sensors/records_data/`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Naming {
    /// `Stem` when the file stems of the records of a kind (scans, database images, queries)
    /// are unique, else `Path` for every record of that kind: frame names repeat across the
    /// sequences of multi-sequence datasets (7-Scenes' `seq-01/frame-000000`, …).
    Auto,
    /// The file name without its extension (`mapping/cam/00001.png` → `00001`).
    Stem,
    /// The whole path without the extension, `/` replaced by `_` (`mapping_cam_00001`).
    Path,
}

/// What a scan point that the colour camera does not see (behind it or outside its image) gets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Uncoloured {
    /// The point is left out (no return, NaN), so no render shows an invented colour.
    Drop,
    /// The point is kept, coloured black (0, 0, 0).
    Black,
}

/// `[dataset.kapture]`: how a kapture dataset is read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KaptureOptions {
    /// Folder of the mapping kapture (scans, database images), relative to the dataset root.
    pub mapping: String,
    /// Folder of the query kapture, relative to the dataset root.
    pub query: String,
    /// Candidate file (benchmark text format), relative to the dataset root (or absolute).
    pub candidates: String,
    /// File listing the training queries (one name a line), relative to the dataset root (or
    /// absolute); empty: every query is a test query.
    pub train_queries: String,
    /// Floor name of every scan (kapture has no floors).
    pub floor: String,
    /// How scan, database image and query names are made from record paths.
    pub names: Naming,
    /// What a depth point outside the colour camera's view gets.
    pub uncoloured_points: Uncoloured,
    /// The mapping part's depth sensor to pair, or a list in order of preference (the first
    /// with records); empty: the only depth sensor with records.
    #[serde(deserialize_with = "one_or_many")]
    pub depth_sensor: Vec<String>,
    /// The mapping part's colour camera to pair, as `depth_sensor`.
    #[serde(deserialize_with = "one_or_many")]
    pub camera: Vec<String>,
    /// Folder holding the camera records' image files (relative to the dataset folder, or
    /// absolute) instead of each part's `sensors/records_data/`; empty: `records_data/`.
    pub images: String,
    /// Depths above this many metres are no return (0 = no limit); 7-Scenes in kapture marks
    /// pixels without a measurement 65.535 m (the sensor's 65535 mm code).
    pub max_depth_m: f64,
}

/// A sensor id or a list of them.
fn one_or_many<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Vec<String>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum OneOrMany {
        One(String),
        Many(Vec<String>),
    }
    Ok(match OneOrMany::deserialize(d)? {
        OneOrMany::One(s) if s.is_empty() => vec![],
        OneOrMany::One(s) => vec![s],
        OneOrMany::Many(v) => v,
    })
}

impl Default for KaptureOptions {
    fn default() -> Self {
        KaptureOptions {
            mapping: "mapping".into(),
            query: "query".into(),
            candidates: "candidates.txt".into(),
            train_queries: String::new(),
            floor: "kapture".into(),
            names: Naming::Auto,
            uncoloured_points: Uncoloured::Drop,
            depth_sensor: vec![],
            camera: vec![],
            images: String::new(),
            max_depth_m: 0.0,
        }
    }
}

/// One RGB-D frame of the mapping part: a scan (its depth map) and a database image (its colour
/// image), taken at the same timestamp.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEntry {
    pub scan: String,
    pub db_image: String,
    pub timestamp: u64,
    pub depth_file: PathBuf,
    pub depth_sensor: String,
    pub depth_intrinsics: Intrinsics,
    pub depth_from_world: Iso3,
    pub colour_file: PathBuf,
    pub colour_sensor: String,
    pub colour_intrinsics: Intrinsics,
    pub colour_from_world: Iso3,
    /// `records_depth.txt` and the depth record's line; `records_camera.txt` and the colour's.
    pub depth_record: (PathBuf, usize),
    pub colour_record: (PathBuf, usize),
}

/// One image of the query part.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryEntry {
    pub name: String,
    pub split: Split,
    /// The record's path relative to `records_data/` (candidate files may name it so).
    pub record_path: String,
    pub file: PathBuf,
    pub sensor: String,
    pub intrinsics: Intrinsics,
    pub gt_camera_from_world: Option<Iso3>,
    pub record: (PathBuf, usize),
}

/// What `validate_all` checked.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ValidationReport {
    pub scans: usize,
    pub db_images: usize,
    pub queries: usize,
    pub candidates: usize,
    pub failed_candidates: usize,
    /// Depth records (records file, line) whose scan has no valid point: no depth finite and
    /// above 0 (that the colour camera sees, with `uncoloured_points = "drop"`).
    pub empty_scans: Vec<(PathBuf, usize)>,
}

impl ValidationReport {
    /// What a user should hear of, one line each (no line when all is well).
    pub fn warnings(&self) -> Vec<String> {
        let Some((file, _)) = self.empty_scans.first() else { return vec![] };
        let lines: Vec<String> = self.empty_scans.iter().take(5).map(|(_, l)| l.to_string()).collect();
        let more = if self.empty_scans.len() > 5 {
            format!(" and {} more", self.empty_scans.len() - 5)
        } else {
            String::new()
        };
        vec![format!(
            "{}: {} of {} depth frames have no valid depth point (finite, above 0, seen by the colour camera), so their scans are empty: lines {}{more}",
            file.display(),
            self.empty_scans.len(),
            self.scans,
            lines.join(", ")
        )]
    }
}

/// An opened kapture dataset: the text files parsed and cross-checked, data files read on demand.
#[derive(Clone, Debug)]
pub struct KaptureDataset {
    root: PathBuf,
    opts: KaptureOptions,
    /// Sorted by scan name.
    frames: Vec<FrameEntry>,
    /// Database image `i` (sorted by name) is frame `db_order[i]`.
    db_order: Vec<usize>,
    /// Sorted by name.
    queries: Vec<QueryEntry>,
    candidates: Vec<Candidate>,
}

fn record_name(path: &str, naming: Naming) -> String {
    let p = Path::new(path);
    match naming {
        Naming::Stem | Naming::Auto => p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        Naming::Path => p.with_extension("").to_string_lossy().replace(['/', '\\'], "_"),
    }
}

/// The names of records of one kind: `Auto` is `Stem` when the stems are unique, else `Path`.
fn record_names<'a>(paths: impl Iterator<Item = &'a str> + Clone, naming: Naming) -> Vec<String> {
    let naming = match naming {
        Naming::Auto => {
            let stems: Vec<String> = paths.clone().map(|p| record_name(p, Naming::Stem)).collect();
            let unique: BTreeSet<&String> = stems.iter().collect();
            if unique.len() == stems.len() { Naming::Stem } else { Naming::Path }
        }
        n => n,
    };
    paths.map(|p| record_name(p, naming)).collect()
}

/// The sensor of `kind` whose records a part's pairing uses: the first of `wanted` with records
/// (each named sensor must exist), or with none named, the only one with records.
fn choose_sensor(
    part: &Part,
    records: &[Record],
    kind: text::SensorKind,
    wanted: &[String],
    option: &str,
) -> Result<Option<String>> {
    let (kind_name, file) = match kind {
        text::SensorKind::Depth => ("depth", RECORDS_DEPTH_FILE),
        _ => ("camera", RECORDS_CAMERA_FILE),
    };
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for r in records {
        *counts.entry(r.sensor.as_str()).or_default() += 1;
    }
    let found =
        || -> String { counts.iter().map(|(s, n)| format!("{s} ({n} records)")).collect::<Vec<_>>().join(", ") };
    if wanted.is_empty() {
        return match counts.len() {
            0 => Ok(None),
            1 => Ok(counts.keys().next().map(|s| s.to_string())),
            n => Err(KaptureError::File {
                path: part.file(file),
                message: format!(
                    "records of {n} {kind_name} sensors: {}; set [dataset.kapture] {option} to the one to pair (or a list in order of preference)",
                    found()
                ),
            }),
        };
    }
    for w in wanted {
        if !part.sensors.get(w).is_some_and(|s| s.kind == kind) {
            let of_kind: Vec<&str> =
                part.sensors.iter().filter(|(_, s)| s.kind == kind).map(|(id, _)| id.as_str()).collect();
            return Err(KaptureError::File {
                path: part.file(text::SENSORS_FILE),
                message: format!(
                    "[dataset.kapture] {option} names {w:?}, which is not a {kind_name} sensor here ({kind_name} sensors: {})",
                    if of_kind.is_empty() { "none".to_string() } else { of_kind.join(", ") }
                ),
            });
        }
    }
    match wanted.iter().find(|w| counts.contains_key(w.as_str())) {
        Some(w) => Ok(Some(w.clone())),
        None => Err(KaptureError::File {
            path: part.file(file),
            message: format!(
                "none of the sensors [dataset.kapture] {option} names ({}) has records (records of: {})",
                wanted.join(", "),
                if counts.is_empty() { "none".to_string() } else { found() }
            ),
        }),
    }
}

fn resolve(root: &Path, p: &str) -> PathBuf {
    if Path::new(p).is_absolute() { PathBuf::from(p) } else { root.join(p) }
}

/// Where a camera record's image is: under `images` when set, else the part's `records_data/`.
fn image_path(root: &Path, opts: &KaptureOptions, part: &Part, r: &Record) -> PathBuf {
    if opts.images.is_empty() { part.data_path(r) } else { resolve(root, &opts.images).join(&r.path) }
}

impl KaptureDataset {
    /// Parses and cross-checks every text file of `root` (not the data files; see
    /// [`KaptureDataset::validate_all`]).
    pub fn open(root: &Path, opts: &KaptureOptions) -> Result<KaptureDataset> {
        let mapping = Part::open(&root.join(&opts.mapping))?;
        let frames = Self::pair_frames(root, &mapping, opts)?;
        let mut db_order: Vec<usize> = (0..frames.len()).collect();
        db_order.sort_by(|a, b| frames[*a].db_image.cmp(&frames[*b].db_image));
        let query = Part::open(&root.join(&opts.query))?;
        let train = Self::train_names(root, opts)?;
        let mut queries = Vec::new();
        let qfile = query.file(RECORDS_CAMERA_FILE);
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        let names = record_names(query.records_camera.iter().map(|r| r.path.as_str()), opts.names);
        for (r, name) in query.records_camera.iter().zip(names) {
            if let Some(prev) = seen.insert(name.clone(), r.line) {
                return Err(line_err(
                    &qfile,
                    r.line,
                    format!("query name {name:?} is already used on line {prev} (set names = \"path\")"),
                ));
            }
            let intrinsics = query.sensors[&r.sensor].intrinsics.expect("camera sensors have intrinsics");
            let split = if train.iter().any(|t| t == &name || t == &r.path || Some(t.as_str()) == file_name(&r.path)) {
                Split::Train
            } else {
                Split::Test
            };
            queries.push(QueryEntry {
                name,
                split,
                record_path: r.path.clone(),
                file: image_path(root, opts, &query, r),
                sensor: r.sensor.clone(),
                intrinsics,
                gt_camera_from_world: query.pose(r.timestamp, &r.sensor),
                record: (qfile.clone(), r.line),
            });
        }
        queries.sort_by(|a, b| a.name.cmp(&b.name));
        for t in &train {
            if !queries
                .iter()
                .any(|q| &q.name == t || &q.record_path == t || file_name(&q.record_path) == Some(t.as_str()))
            {
                let p = resolve(root, &opts.train_queries);
                return Err(KaptureError::File { path: p, message: format!("training query {t:?} is not a query") });
            }
        }
        let mut ds = KaptureDataset {
            root: root.to_path_buf(),
            opts: opts.clone(),
            frames,
            db_order,
            queries,
            candidates: vec![],
        };
        if !opts.candidates.is_empty() {
            ds.candidates = ds.read_candidates(&resolve(root, &opts.candidates))?;
        }
        Ok(ds)
    }

    fn train_names(root: &Path, opts: &KaptureOptions) -> Result<Vec<String>> {
        if opts.train_queries.is_empty() {
            return Ok(vec![]);
        }
        let p = resolve(root, &opts.train_queries);
        let text = rp_io::read_text(&p, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(&p, e))?;
        Ok(text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(String::from).collect())
    }

    /// Pairs the depth and colour records of the mapping part by timestamp.
    fn pair_frames(root: &Path, m: &Part, opts: &KaptureOptions) -> Result<Vec<FrameEntry>> {
        let dfile = m.file(RECORDS_DEPTH_FILE);
        let cfile = m.file(RECORDS_CAMERA_FILE);
        // The sensors to pair: the records of the others are left out.
        let depth_sensor =
            choose_sensor(m, &m.records_depth, text::SensorKind::Depth, &opts.depth_sensor, "depth_sensor")?;
        let camera = choose_sensor(m, &m.records_camera, text::SensorKind::Camera, &opts.camera, "camera")?;
        let records_depth: Vec<Record> =
            m.records_depth.iter().filter(|r| Some(&r.sensor) == depth_sensor.as_ref()).cloned().collect();
        let records_camera: Vec<Record> =
            m.records_camera.iter().filter(|r| Some(&r.sensor) == camera.as_ref()).cloned().collect();
        if records_depth.is_empty() {
            return Err(KaptureError::File {
                path: dfile,
                message: "the mapping part has no depth records (missing or empty)".into(),
            });
        }
        let by_ts = |records: &[Record], file: &Path, what: &str| -> Result<BTreeMap<u64, usize>> {
            let mut out = BTreeMap::new();
            for (i, r) in records.iter().enumerate() {
                if let Some(prev) = out.insert(r.timestamp, i) {
                    return Err(line_err(
                        file,
                        r.line,
                        format!(
                            "second {what} record at timestamp {} (first on line {}); one depth and one colour frame are paired per timestamp",
                            r.timestamp, records[prev].line
                        ),
                    ));
                }
            }
            Ok(out)
        };
        let depth_at = by_ts(&records_depth, &dfile, "depth")?;
        let colour_at = by_ts(&records_camera, &cfile, "colour")?;
        for (ts, i) in &colour_at {
            if !depth_at.contains_key(ts) {
                return Err(line_err(
                    &cfile,
                    records_camera[*i].line,
                    format!("colour frame at timestamp {ts} has no depth frame in {RECORDS_DEPTH_FILE}"),
                ));
            }
        }
        let pose = |r: &Record, file: &Path| -> Result<Iso3> {
            m.pose(r.timestamp, &r.sensor).ok_or_else(|| {
                line_err(
                    file,
                    r.line,
                    format!("record without a pose: sensor {:?} has none at timestamp {} (neither in trajectories.txt nor through a rig)", r.sensor, r.timestamp),
                )
            })
        };
        let mut frames = Vec::new();
        for (ts, di) in &depth_at {
            let d = &records_depth[*di];
            let Some(ci) = colour_at.get(ts) else {
                return Err(line_err(
                    &dfile,
                    d.line,
                    format!("depth frame at timestamp {ts} has no colour frame in {RECORDS_CAMERA_FILE}"),
                ));
            };
            let c = &records_camera[*ci];
            frames.push(FrameEntry {
                scan: d.path.clone(),
                db_image: c.path.clone(),
                timestamp: *ts,
                depth_file: m.data_path(d),
                depth_sensor: d.sensor.clone(),
                depth_intrinsics: m.sensors[&d.sensor].intrinsics.expect("depth sensors have intrinsics"),
                depth_from_world: pose(d, &dfile)?,
                colour_file: image_path(root, opts, m, c),
                colour_sensor: c.sensor.clone(),
                colour_intrinsics: m.sensors[&c.sensor].intrinsics.expect("camera sensors have intrinsics"),
                colour_from_world: pose(c, &cfile)?,
                depth_record: (dfile.clone(), d.line),
                colour_record: (cfile.clone(), c.line),
            });
        }
        // Names from the paths (the fields hold the paths until here).
        let scans = record_names(frames.iter().map(|f| f.scan.as_str()), opts.names);
        let dbs = record_names(frames.iter().map(|f| f.db_image.as_str()), opts.names);
        for ((f, s), d) in frames.iter_mut().zip(scans).zip(dbs) {
            f.scan = s;
            f.db_image = d;
        }
        for (kind, get) in [("scan", 0), ("database image", 1)] {
            let mut seen: BTreeMap<&str, &(PathBuf, usize)> = BTreeMap::new();
            for f in &frames {
                let (name, rec) =
                    if get == 0 { (f.scan.as_str(), &f.depth_record) } else { (f.db_image.as_str(), &f.colour_record) };
                if let Some(prev) = seen.insert(name, rec) {
                    return Err(line_err(
                        &rec.0,
                        rec.1,
                        format!("{kind} name {name:?} is already used on line {} (set names = \"path\")", prev.1),
                    ));
                }
            }
        }
        frames.sort_by(|a, b| a.scan.cmp(&b.scan));
        Ok(frames)
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn options(&self) -> &KaptureOptions {
        &self.opts
    }
    /// The mapping frames, sorted by scan name (scan `i` is frame `i`).
    pub fn frames(&self) -> &[FrameEntry] {
        &self.frames
    }
    /// The frame of database image `i` (database images sorted by name).
    pub fn db_frame(&self, i: usize) -> Option<&FrameEntry> {
        self.db_order.get(i).map(|j| &self.frames[*j])
    }
    pub fn queries(&self) -> &[QueryEntry] {
        &self.queries
    }
    /// All candidates, grouped by query (sorted by name), in rank order.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    fn range_err(&self, what: &str, i: usize) -> KaptureError {
        KaptureError::File { path: self.root.clone(), message: format!("{what} index {i} out of range") }
    }

    /// Scan `i` (sorted by name): the depth grid back-projected, coloured from the colour frame.
    pub fn load_scan(&self, i: usize) -> Result<Scan> {
        let f = self.frames.get(i).ok_or_else(|| self.range_err("scan", i))?;
        let depth = self.read_depth(f)?;
        let colour = read_image(&f.colour_file, &f.colour_intrinsics, &f.colour_record)?;
        Ok(depth_frame_scan(f, &depth, &colour, self.opts.uncoloured_points, &self.opts.floor))
    }

    /// Database image `i` (sorted by name): the colour frame with its depth frame's points.
    pub fn load_db_image(&self, i: usize) -> Result<DbImage> {
        let f = self.db_frame(i).ok_or_else(|| self.range_err("database image", i))?;
        let depth = self.read_depth(f)?;
        let rgb = read_image(&f.colour_file, &f.colour_intrinsics, &f.colour_record)?;
        Ok(DbImage {
            name: f.db_image.clone(),
            scan: f.scan.clone(),
            intrinsics: f.colour_intrinsics,
            camera_from_world: f.colour_from_world,
            rgb,
            xyz: colour_frame_points(f, &depth),
            labels: None,
        })
    }

    /// A frame's depth map, depths over `max_depth_m` (when set) made no return.
    fn read_depth(&self, f: &FrameEntry) -> Result<Grid<f32>> {
        let mut d = read_depth(f)?;
        if self.opts.max_depth_m > 0.0 {
            let max = self.opts.max_depth_m as f32;
            d.data.iter_mut().filter(|v| **v > max).for_each(|v| *v = f32::NAN);
        }
        Ok(d)
    }

    /// Index of the scan named `name`.
    pub fn scan_index(&self, name: &str) -> Option<usize> {
        self.frames.binary_search_by(|f| f.scan.as_str().cmp(name)).ok()
    }

    /// Index of the database image named `name`.
    pub fn db_index(&self, name: &str) -> Option<usize> {
        self.db_order.binary_search_by(|j| self.frames[*j].db_image.as_str().cmp(name)).ok()
    }

    /// Query `i` (sorted by name).
    pub fn load_query(&self, i: usize) -> Result<Query> {
        let q = self.queries.get(i).ok_or_else(|| self.range_err("query", i))?;
        let rgb = read_image(&q.file, &q.intrinsics, &q.record)?;
        Ok(Query {
            name: q.name.clone(),
            split: q.split,
            intrinsics: q.intrinsics,
            rgb,
            gt_camera_from_world: q.gt_camera_from_world,
            labels: None,
            normals: None,
        })
    }

    /// Reads every data file (depth maps, images) and checks it, keeping nothing. Records whose
    /// file is missing are found first and reported together (how many, the first few by line).
    pub fn validate_all(&self) -> Result<ValidationReport> {
        self.check_files_exist()?;
        let mut empty_scans = Vec::new();
        for i in 0..self.frames.len() {
            if self.load_scan(i)?.valid_points() == 0 {
                empty_scans.push(self.frames[i].depth_record.clone());
            }
            self.load_db_image(i)?;
        }
        for i in 0..self.queries.len() {
            self.load_query(i)?;
        }
        empty_scans.sort();
        Ok(ValidationReport {
            scans: self.frames.len(),
            db_images: self.frames.len(),
            queries: self.queries.len(),
            candidates: self.candidates.len(),
            failed_candidates: self.candidates.iter().filter(|c| c.camera_from_world.is_none()).count(),
            empty_scans,
        })
    }

    /// One error for every record whose data file is missing: the count and the first five,
    /// each with its records file and line, at the first one's line.
    fn check_files_exist(&self) -> Result<()> {
        let mut missing: Vec<(&(PathBuf, usize), &Path)> = Vec::new();
        for f in &self.frames {
            for (file, rec) in [(&f.depth_file, &f.depth_record), (&f.colour_file, &f.colour_record)] {
                if !file.exists() {
                    missing.push((rec, file));
                }
            }
        }
        for q in &self.queries {
            if !q.file.exists() {
                missing.push((&q.record, &q.file));
            }
        }
        missing.sort();
        missing.dedup();
        let Some(((first_file, first_line), _)) = missing.first() else { return Ok(()) };
        let rel = |p: &Path| p.strip_prefix(&self.root).unwrap_or(p).display().to_string();
        let shown: Vec<String> =
            missing.iter().take(5).map(|((f, l), data)| format!("{}:{l} {}", rel(f), rel(data))).collect();
        let more = if missing.len() > 5 { format!("; and {} more", missing.len() - 5) } else { String::new() };
        Err(line_err(
            first_file,
            *first_line,
            format!(
                "{} point{} to missing files: {}{more}",
                if missing.len() == 1 { "1 record".to_string() } else { format!("{} records", missing.len()) },
                if missing.len() == 1 { "s" } else { "" },
                shown.join("; ")
            ),
        ))
    }

    /// The candidate file: `name qw qx qy qz tx ty tz [db_image [score]]`, whitespace-separated,
    /// `camera_from_world`, `#` comments; lines of one query in rank order.
    fn read_candidates(&self, path: &Path) -> Result<Vec<Candidate>> {
        let text = rp_io::read_text(path, rp_io::TextLimits::DEFAULT).map_err(|e| io_err(path, e))?;
        let centres: Vec<Vector3<f64>> =
            self.db_order.iter().map(|j| camera_centre(&self.frames[*j].colour_from_world)).collect();
        let mut per_query: BTreeMap<&str, Vec<CandidateLine>> = BTreeMap::new();
        for (i, raw) in text.lines().enumerate() {
            let no = i + 1;
            let t = raw.trim();
            if t.is_empty() || t.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = t.split_whitespace().collect();
            if !(8..=10).contains(&f.len()) {
                return Err(line_err(
                    path,
                    no,
                    format!("expected name qw qx qy qz tx ty tz [db_image [score]], found {} fields", f.len()),
                ));
            }
            // By name or record path, else by file name (which must then be unambiguous: frame
            // names repeat across sequences).
            let by_file: Vec<&QueryEntry> =
                self.queries.iter().filter(|q| file_name(&q.record_path) == Some(f[0])).collect();
            let q = match self.queries.iter().find(|q| q.name == f[0] || q.record_path == f[0]) {
                Some(q) => q,
                None if by_file.len() == 1 => by_file[0],
                None if by_file.is_empty() => return Err(line_err(path, no, format!("unknown query {:?}", f[0]))),
                None => {
                    let some: Vec<&str> = by_file.iter().take(3).map(|q| q.record_path.as_str()).collect();
                    return Err(line_err(
                        path,
                        no,
                        format!(
                            "query {:?} is the file name of {} queries ({}, …); name it by its record path",
                            f[0],
                            by_file.len(),
                            some.join(", ")
                        ),
                    ));
                }
            };
            let mut v = [0.0; 7];
            for (j, name) in ["qw", "qx", "qy", "qz", "tx", "ty", "tz"].iter().enumerate() {
                v[j] = f[1 + j]
                    .parse::<f64>()
                    .map_err(|_| line_err(path, no, format!("bad number {:?} in field {name}", f[1 + j])))?;
            }
            let pose = if v.iter().all(|x| x.is_nan()) {
                None
            } else {
                text::check_translation([v[4], v[5], v[6]]).map_err(|m| line_err(path, no, m))?;
                Some(
                    rp_core::pose::iso_from_qt([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
                        .map_err(|e| line_err(path, no, format!("pose is not a rotation: {e}")))?,
                )
            };
            let db = match f.get(8) {
                Some(name) => {
                    let exact = self.db_order.iter().position(|j| self.frames[*j].db_image == *name);
                    let by_path: Vec<usize> = (0..self.db_order.len())
                        .filter(|i| self.frames[self.db_order[*i]].colour_file.ends_with(name))
                        .collect();
                    match (exact, by_path.len()) {
                        (Some(i), _) => Some(i),
                        (None, 1) => Some(by_path[0]),
                        (None, 0) => return Err(line_err(path, no, format!("unknown database image {name:?}"))),
                        (None, n) => {
                            return Err(line_err(
                                path,
                                no,
                                format!(
                                    "database image {name:?} ends the path of {n} colour records; name it by its record path"
                                ),
                            ));
                        }
                    }
                }
                None => None,
            };
            let score = match f.get(9) {
                Some(s) => Some(
                    s.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| line_err(path, no, format!("bad number {s:?} in field score")))?,
                ),
                None => None,
            };
            per_query.entry(q.name.as_str()).or_default().push((pose, db, score));
        }
        let mut out = Vec::new();
        for (q, list) in per_query {
            let n = list.len();
            for (rank, (pose, db, score)) in list.into_iter().enumerate() {
                let db = db.or_else(|| pose.as_ref().map(|p| nearest(&centres, &camera_centre(p)))).unwrap_or(0);
                let name = self.db_frame(db).map(|f| f.db_image.clone()).ok_or_else(|| KaptureError::File {
                    path: path.to_path_buf(),
                    message: "candidates need at least one database image".into(),
                })?;
                out.push(Candidate {
                    query: q.to_string(),
                    rank,
                    db_image: name,
                    camera_from_world: pose,
                    score: score.unwrap_or((n - rank) as f64),
                });
            }
        }
        Ok(out)
    }
}

/// A candidate line read: its pose, database image index (given) and score (given).
type CandidateLine = (Option<Iso3>, Option<usize>, Option<f64>);

fn file_name(path: &str) -> Option<&str> {
    Path::new(path).file_name().and_then(|s| s.to_str())
}

/// c = −Rᵀt.
fn camera_centre(camera_from_world: &Iso3) -> Vector3<f64> {
    camera_from_world.inverse().translation.vector
}

/// Index of the nearest centre (the first of equals).
fn nearest(centres: &[Vector3<f64>], c: &Vector3<f64>) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (i, x) in centres.iter().enumerate() {
        let d = (x - c).norm_squared();
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

/// The raw little-endian `f32` depth map of a frame, `height × width` of its depth sensor. A file
/// of any other size is an error naming the record; a larger one (or a device) is refused
/// without being read whole.
fn read_depth(f: &FrameEntry) -> Result<Grid<f32>> {
    let k = &f.depth_intrinsics;
    let want = k.width * k.height * 4;
    let what = format!("a {} x {} float32 depth map (sensor {:?}) has", k.width, k.height, f.depth_sensor);
    let bytes = rp_io::read_at_most(&f.depth_file, want as u64, &what).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => {
            line_err(&f.depth_record.0, f.depth_record.1, format!("{}: missing depth map", f.depth_file.display()))
        }
        std::io::ErrorKind::InvalidData => {
            line_err(&f.depth_record.0, f.depth_record.1, format!("depth map {}: {e}", f.depth_file.display()))
        }
        _ => io_err(&f.depth_file, e),
    })?;
    if bytes.len() != want {
        return Err(line_err(
            &f.depth_record.0,
            f.depth_record.1,
            format!(
                "depth map {} has {} bytes, expected {} x {} x 4 = {want} (sensor {:?})",
                f.depth_file.display(),
                bytes.len(),
                k.width,
                k.height,
                f.depth_sensor
            ),
        ));
    }
    let data = bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Ok(Grid { width: k.width, height: k.height, channels: 1, data })
}

/// An 8-bit RGB image of the sensor's size (the size is read from the file's header and checked
/// before the image is decoded).
fn read_image(path: &Path, k: &Intrinsics, record: &(PathBuf, usize)) -> Result<Grid<u8>> {
    use image::ImageDecoder;
    if !path.exists() {
        return Err(line_err(&record.0, record.1, format!("{}: missing image", path.display())));
    }
    let decoder = image::ImageReader::open(path)
        .map_err(|e| io_err(path, e))?
        .with_guessed_format()
        .map_err(|e| io_err(path, e))?
        .into_decoder()
        .map_err(|source| KaptureError::Image { path: path.to_path_buf(), source })?;
    let (w, h) = decoder.dimensions();
    if (w as usize, h as usize) != (k.width, k.height) {
        return Err(line_err(
            &record.0,
            record.1,
            format!("image {} is {w}x{h}, its sensor's camera {}x{}", path.display(), k.width, k.height),
        ));
    }
    let img = image::DynamicImage::from_decoder(decoder)
        .map_err(|source| KaptureError::Image { path: path.to_path_buf(), source })?
        .to_rgb8();
    Ok(Grid { width: k.width, height: k.height, channels: 3, data: img.into_raw() })
}

/// The point of depth pixel `(u, v)` in the depth camera's frame, if the depth is a return
/// (finite and positive): `d · K⁻¹ (u, v, 1)`.
pub fn back_project(k: &Intrinsics, u: usize, v: usize, d: f32) -> Option<Vector3<f64>> {
    (d.is_finite() && d > 0.0).then(|| k.ray(u as f64, v as f64) * d as f64)
}

/// The pixel a camera-frame point falls in: the one whose centre is nearest its projection
/// (`⌊x + ½⌋`), if it is in front of the camera and inside the image.
pub fn pixel_of(k: &Intrinsics, p: &Point3<f64>) -> Option<(usize, usize)> {
    let uv = k.project(p)?;
    let (u, v) = ((uv.x + 0.5).floor(), (uv.y + 0.5).floor());
    (u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64).then_some((u as usize, v as usize))
}

/// A depth frame as a perspective scan: the depth grid kept, each return back-projected into the
/// depth camera's frame (`world_from_scan = depth_from_world⁻¹`), coloured by the colour-image
/// pixel it projects into; a point the colour camera does not see is dropped or black.
pub fn depth_frame_scan(
    f: &FrameEntry,
    depth: &Grid<f32>,
    colour: &Grid<u8>,
    uncoloured: Uncoloured,
    floor: &str,
) -> Scan {
    let k = &f.depth_intrinsics;
    let colour_from_depth = f.colour_from_world * f.depth_from_world.inverse();
    let mut xyz = Grid::filled(k.width, k.height, 3, f32::NAN);
    let mut rgb = Grid::filled(k.width, k.height, 3, 0u8);
    for v in 0..k.height {
        for u in 0..k.width {
            let i = v * k.width + u;
            let Some(p) = back_project(k, u, v, depth.data[i]) else { continue };
            let seen = pixel_of(&f.colour_intrinsics, &(colour_from_depth * Point3::from(p)));
            if seen.is_none() && uncoloured == Uncoloured::Drop {
                continue;
            }
            xyz.data[i * 3..i * 3 + 3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
            if let Some((cu, cv)) = seen {
                let j = (cv * colour.width + cu) * 3;
                rgb.data[i * 3..i * 3 + 3].copy_from_slice(&colour.data[j..j + 3]);
            }
        }
    }
    Scan {
        name: f.scan.clone(),
        floor: floor.to_string(),
        world_from_scan: f.depth_from_world.inverse(),
        xyz,
        rgb,
        projection: ScanProjection::Perspective { intrinsics: *k },
    }
}

/// The points of a colour frame, in its scan's (the depth camera's) frame: each depth return
/// projected into the colour image lands in the pixel nearest its projection; where several
/// land, the nearest to the colour camera wins (the first in depth-grid order among equals);
/// pixels no return lands in have no point (NaN).
pub fn colour_frame_points(f: &FrameEntry, depth: &Grid<f32>) -> Grid<f32> {
    let (kd, kc) = (&f.depth_intrinsics, &f.colour_intrinsics);
    let colour_from_depth = f.colour_from_world * f.depth_from_world.inverse();
    let mut xyz = Grid::filled(kc.width, kc.height, 3, f32::NAN);
    let mut zbuf = vec![f64::INFINITY; kc.width * kc.height];
    for v in 0..kd.height {
        for u in 0..kd.width {
            let Some(p) = back_project(kd, u, v, depth.data[v * kd.width + u]) else { continue };
            let q = colour_from_depth * Point3::from(p);
            let Some((cu, cv)) = pixel_of(kc, &q) else { continue };
            let j = cv * kc.width + cu;
            if q.z < zbuf[j] {
                zbuf[j] = q.z;
                xyz.data[j * 3..j * 3 + 3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
            }
        }
    }
    xyz
}

/// Names of the frames' scans, for checks.
pub fn scan_names(ds: &KaptureDataset) -> BTreeSet<&str> {
    ds.frames.iter().map(|f| f.scan.as_str()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_names_are_stems_unless_stems_repeat() {
        let unique = ["seq-01/frame-000000.depth", "seq-01/frame-000001.depth"];
        assert_eq!(record_names(unique.iter().copied(), Naming::Auto), ["frame-000000", "frame-000001"]);
        // 7-Scenes: the same frame names in every sequence.
        let repeated =
            ["seq-01/frame-000000.color.jpg", "seq-02/frame-000000.color.jpg", "seq-02/frame-000001.color.jpg"];
        assert_eq!(
            record_names(repeated.iter().copied(), Naming::Auto),
            ["seq-01_frame-000000.color", "seq-02_frame-000000.color", "seq-02_frame-000001.color"]
        );
        assert_eq!(record_names(repeated.iter().copied(), Naming::Stem)[0], "frame-000000.color");
        assert_eq!(record_names(unique.iter().copied(), Naming::Path)[1], "seq-01_frame-000001");
    }
}
