//! `NativeWriter`: a `DatasetSink` that writes the native format deterministically (sorted
//! manifest, shortest round-trip floats, PNGs with fixed encoder settings).

use crate::error::{DatasetError, Result, io_err};
use crate::manifest::*;
use crate::npy;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ImageBuffer, Luma, Rgb};
use rp_core::dataset::{Candidate, DbImage, Query, Scan};
use rp_core::{Grid, Iso3};
use rp_synth::config::{CutoutXyzStorage, ScanStorage};
use rp_synth::{Dataset, DatasetSink, QueryPhoto, SinkError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Writes a dataset into a directory.
#[derive(Debug)]
pub struct NativeWriter {
    root: PathBuf,
    floors: Vec<String>,
    scans: Vec<ScanEntry>,
    db_images: Vec<DbImageEntry>,
    queries: Vec<QueryEntry>,
    candidates: Vec<Candidate>,
    scan_storage: ScanStorage,
    cutout_xyz: CutoutXyzStorage,
    /// The last scan written (name, points, grid shape), which `from_scan` cut-outs are checked
    /// against: the generator writes each scan's cut-outs right after it.
    last_scan: Option<(String, Grid<f32>, Iso3)>,
}

impl NativeWriter {
    /// How scans and cut-out points are stored (default: `xyz` and `stored`, version 2).
    pub fn with_storage(mut self, scans: ScanStorage, cutout_xyz: CutoutXyzStorage) -> Self {
        self.scan_storage = scans;
        self.cutout_xyz = cutout_xyz;
        self
    }

    /// Prepares `dir` (created if needed) with its `scans/`, `db/` and `queries/` folders.
    pub fn create(dir: &Path) -> Result<Self> {
        for sub in ["", "scans", "db", "queries"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| io_err(&p, e))?;
        }
        Ok(NativeWriter {
            root: dir.to_path_buf(),
            floors: vec![],
            scans: vec![],
            db_images: vec![],
            queries: vec![],
            candidates: vec![],
            scan_storage: ScanStorage::Xyz,
            cutout_xyz: CutoutXyzStorage::Stored,
            last_scan: None,
        })
    }

    fn write_scan(&mut self, scan: &Scan) -> Result<()> {
        let compact = self.scan_storage == ScanStorage::RangeMm && scan.projection.is_panoramic();
        let points =
            if compact { format!("scans/{}.range.png", scan.name) } else { format!("scans/{}.xyz.npy", scan.name) };
        let rgb = format!("scans/{}.rgb.png", scan.name);
        scan.projection.check_grid(scan.xyz.height, scan.xyz.width).map_err(|message| DatasetError::Format {
            path: self.root.join(&points),
            message: format!("scan {}: {message}", scan.name),
        })?;
        if compact {
            let range = rp_synth::storage::xyz_to_range_mm(&scan.xyz).map_err(|e| DatasetError::Format {
                path: self.root.join(&points),
                message: format!("scan {} cannot be stored as a range image: {e}", scan.name),
            })?;
            write_gray16(&self.root.join(&points), &range)?;
        } else {
            npy::write_f32(&self.root.join(&points), &scan.xyz.shape(), &scan.xyz.data)?;
        }
        write_rgb(&self.root.join(&rgb), &scan.rgb)?;
        self.scans.push(ScanEntry {
            name: scan.name.clone(),
            floor: scan.floor.clone(),
            rows: scan.xyz.height,
            cols: scan.xyz.width,
            world_from_scan: PoseJson::from_iso(&scan.world_from_scan),
            xyz: (!compact).then(|| points.clone()),
            range: compact.then_some(points),
            rgb,
            projection: scan.projection,
        });
        if self.cutout_xyz == CutoutXyzStorage::FromScan {
            self.last_scan = Some((scan.name.clone(), scan.xyz.clone(), scan.world_from_scan));
        }
        Ok(())
    }

    /// Whether a cut-out's points are exactly its scan's resampled ones (so need not be stored).
    fn check_from_scan(&self, img: &DbImage) -> Result<()> {
        let path = self.root.join(format!("db/{}.png", img.name));
        let fail = |message: String| Err(DatasetError::Format { path: path.clone(), message });
        let Some((name, xyz, world_from_scan)) = self.last_scan.as_ref().filter(|(n, _, _)| *n == img.scan) else {
            return fail(format!(
                "cut-out {} of scan {}: xyz_storage = \"from_scan\" needs each scan's cut-outs written right after the scan",
                img.name, img.scan
            ));
        };
        let camera_from_scan =
            rp_synth::storage::as_read_back(&img.camera_from_world) * rp_synth::storage::as_read_back(world_from_scan);
        let derived = rp_synth::storage::resample_cutout_xyz(xyz, &camera_from_scan, &img.intrinsics);
        let same = derived.data.len() == img.xyz.data.len()
            && derived.data.iter().zip(&img.xyz.data).all(|(a, b)| a.to_bits() == b.to_bits());
        if !same {
            return fail(format!(
                "cut-out {}'s points are not scan {name}'s points resampled along its pixels' rays; store them (xyz_storage = \"stored\")",
                img.name
            ));
        }
        Ok(())
    }

    fn write_db(&mut self, img: &DbImage) -> Result<()> {
        let entry = self.db_files(img)?;
        self.db_images.push(entry);
        Ok(())
    }

    /// Writes a database image's files and returns its manifest entry.
    fn db_files(&self, img: &DbImage) -> Result<DbImageEntry> {
        let rgb = format!("db/{}.png", img.name);
        let xyz = match self.cutout_xyz {
            CutoutXyzStorage::FromScan => {
                self.check_from_scan(img)?;
                None
            }
            CutoutXyzStorage::Stored => {
                let xyz = format!("db/{}.xyz.npy", img.name);
                npy::write_f32(&self.root.join(&xyz), &img.xyz.shape(), &img.xyz.data)?;
                Some(xyz)
            }
        };
        write_rgb(&self.root.join(&rgb), &img.rgb)?;
        let labels = match &img.labels {
            Some(l) => {
                let p = format!("db/{}.labels.png", img.name);
                write_gray16(&self.root.join(&p), l)?;
                Some(p)
            }
            None => None,
        };
        Ok(DbImageEntry {
            name: img.name.clone(),
            scan: img.scan.clone(),
            intrinsics: img.intrinsics,
            camera_from_world: PoseJson::from_iso(&img.camera_from_world),
            rgb,
            xyz,
            labels,
        })
    }

    fn write_query(&mut self, q: &Query, photo: Option<&QueryPhoto>) -> Result<()> {
        let entry = self.query_files(q, photo)?;
        self.queries.push(entry);
        Ok(())
    }

    /// Writes a query's files and returns its manifest entry.
    fn query_files(&self, q: &Query, photo: Option<&QueryPhoto>) -> Result<QueryEntry> {
        let (rgb, rgb_scale) = match photo {
            Some(p) => {
                let (w, h) = rp_synth::imresize::imresize_size(p.rgb.width, p.rgb.height, p.scale);
                let path = format!("queries/{}.full.png", q.name);
                if p.query != q.name || (w, h) != (q.intrinsics.width, q.intrinsics.height) {
                    return Err(DatasetError::Format {
                        path: self.root.join(&path),
                        message: format!(
                            "photo of {} ({}x{} at scale {}) does not shrink to query {}'s {}x{}",
                            p.query,
                            p.rgb.width,
                            p.rgb.height,
                            p.scale,
                            q.name,
                            q.intrinsics.width,
                            q.intrinsics.height
                        ),
                    });
                }
                write_rgb(&self.root.join(&path), &p.rgb)?;
                (path, Some(p.scale))
            }
            None => {
                let path = format!("queries/{}.png", q.name);
                write_rgb(&self.root.join(&path), &q.rgb)?;
                (path, None)
            }
        };
        let labels = match &q.labels {
            Some(l) => {
                let p = format!("queries/{}.labels.png", q.name);
                write_gray16(&self.root.join(&p), l)?;
                Some(p)
            }
            None => None,
        };
        let normals = match &q.normals {
            Some(n) => {
                let p = format!("queries/{}.normals.npy", q.name);
                npy::write_f32(&self.root.join(&p), &n.shape(), &n.data)?;
                Some(p)
            }
            None => None,
        };
        Ok(QueryEntry {
            name: q.name.clone(),
            split: q.split.as_str().to_string(),
            intrinsics: q.intrinsics,
            camera_from_world: q.gt_camera_from_world.as_ref().map(PoseJson::from_iso),
            rgb,
            rgb_scale,
            labels,
            normals,
        })
    }

    /// Writes `dataset.json` and `candidates.txt`.
    pub fn finish_files(&mut self) -> Result<()> {
        self.scans.sort_by(|a, b| a.name.cmp(&b.name));
        self.db_images.sort_by(|a, b| a.name.cmp(&b.name));
        self.queries.sort_by(|a, b| a.name.cmp(&b.name));
        // candidates grouped by query name, rank order kept within a query
        self.candidates.sort_by(|a, b| a.query.cmp(&b.query).then(a.rank.cmp(&b.rank)));
        let compact = self.scans.iter().any(|s| s.range.is_some()) || self.db_images.iter().any(|d| d.xyz.is_none());
        let manifest = Manifest {
            format: FORMAT_NAME.to_string(),
            version: if compact { COMPACT_FORMAT_VERSION } else { FORMAT_VERSION },
            floors: self.floors.clone(),
            scans: self.scans.clone(),
            db_images: self.db_images.clone(),
            queries: self.queries.clone(),
            candidates: CANDIDATES_FILE.to_string(),
        };
        let path = self.root.join(MANIFEST_FILE);
        let mut text = serde_json::to_string_pretty(&manifest)
            .map_err(|source| DatasetError::Json { path: path.clone(), source })?;
        text.push('\n');
        std::fs::write(&path, text).map_err(|e| io_err(&path, e))?;
        let path = self.root.join(CANDIDATES_FILE);
        std::fs::write(&path, candidates_text(&self.candidates)).map_err(|e| io_err(&path, e))?;
        Ok(())
    }
}

/// The text of `candidates.txt` for candidates already in file order.
pub fn candidates_text(candidates: &[Candidate]) -> String {
    let mut s = String::from("# rightplace-native candidates v1: query db_image qw qx qy qz tx ty tz score\n");
    s.push_str("# camera_from_world; line order = the localiser's rank order per query; NaN pose = failure\n");
    for c in candidates {
        let (q, t) = match &c.camera_from_world {
            Some(p) => rp_core::pose::qt_from_iso(p),
            None => ([f64::NAN; 4], [f64::NAN; 3]),
        };
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {} {} {} {}",
            c.query, c.db_image, q[0], q[1], q[2], q[3], t[0], t[1], t[2], c.score
        );
    }
    s
}

fn encoder(file: std::fs::File) -> PngEncoder<std::io::BufWriter<std::fs::File>> {
    PngEncoder::new_with_quality(std::io::BufWriter::new(file), CompressionType::Fast, FilterType::Adaptive)
}

fn write_rgb(path: &Path, g: &Grid<u8>) -> Result<()> {
    let bad = || DatasetError::Format { path: path.to_path_buf(), message: "RGB grid must have 3 channels".into() };
    if g.channels != 3 {
        return Err(bad());
    }
    let img: ImageBuffer<Rgb<u8>, &[u8]> =
        ImageBuffer::from_raw(g.width as u32, g.height as u32, g.data.as_slice()).ok_or_else(bad)?;
    let file = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    img.write_with_encoder(encoder(file)).map_err(|source| DatasetError::Image { path: path.to_path_buf(), source })
}

/// A 16-bit grayscale PNG (labels, millimetre ranges).
fn write_gray16(path: &Path, g: &Grid<u16>) -> Result<()> {
    let bad = || DatasetError::Format { path: path.to_path_buf(), message: "16-bit grid must have 1 channel".into() };
    if g.channels != 1 {
        return Err(bad());
    }
    let img: ImageBuffer<Luma<u16>, &[u16]> =
        ImageBuffer::from_raw(g.width as u32, g.height as u32, g.data.as_slice()).ok_or_else(bad)?;
    let file = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    img.write_with_encoder(encoder(file)).map_err(|source| DatasetError::Image { path: path.to_path_buf(), source })
}

impl DatasetSink for NativeWriter {
    fn begin(&mut self, floors: &[String]) -> std::result::Result<(), SinkError> {
        self.floors = floors.to_vec();
        Ok(())
    }
    fn scan(&mut self, scan: Scan) -> std::result::Result<(), SinkError> {
        Ok(self.write_scan(&scan)?)
    }
    fn db_image(&mut self, image: DbImage) -> std::result::Result<(), SinkError> {
        Ok(self.write_db(&image)?)
    }
    fn query(&mut self, query: Query) -> std::result::Result<(), SinkError> {
        Ok(self.write_query(&query, None)?)
    }
    fn query_with_photo(&mut self, query: Query, photo: QueryPhoto) -> std::result::Result<(), SinkError> {
        Ok(self.write_query(&query, Some(&photo))?)
    }
    fn candidates(&mut self, _query: &str, candidates: Vec<Candidate>) -> std::result::Result<(), SinkError> {
        self.candidates.extend(candidates);
        Ok(())
    }
    /// Encodes the images' files in parallel (the same bytes as one at a time), records them in
    /// order; the first failure in order is the error.
    fn db_images(&mut self, images: Vec<DbImage>) -> std::result::Result<(), SinkError> {
        use rayon::prelude::*;
        let entries: Vec<Result<DbImageEntry>> = images.par_iter().map(|img| self.db_files(img)).collect();
        for e in entries {
            self.db_images.push(e?);
        }
        Ok(())
    }
    /// [`Self::db_images`] for queries.
    fn queries(&mut self, queries: Vec<rp_synth::QueryBundle>) -> std::result::Result<(), SinkError> {
        use rayon::prelude::*;
        let entries: Vec<Result<QueryEntry>> =
            queries.par_iter().map(|(q, photo, _)| self.query_files(q, photo.as_ref())).collect();
        for (e, (_, _, cands)) in entries.into_iter().zip(queries) {
            self.queries.push(e?);
            self.candidates.extend(cands);
        }
        Ok(())
    }
    fn finish(&mut self) -> std::result::Result<(), SinkError> {
        Ok(self.finish_files()?)
    }
}

/// Writes an in-memory dataset to `dir`.
pub fn write_dataset(dataset: &Dataset, dir: &Path) -> Result<()> {
    let mut w = NativeWriter::create(dir)?;
    w.floors = dataset.floors.clone();
    for s in &dataset.scans {
        w.write_scan(s)?;
    }
    for d in &dataset.db_images {
        w.write_db(d)?;
    }
    for q in &dataset.queries {
        w.write_query(q, dataset.query_photos.iter().find(|p| p.query == q.name))?;
    }
    w.candidates = dataset.candidates.clone();
    w.finish_files()
}
