//! `export_native_as_inloc`: writes a native (built-in) dataset in the InLoc layout so that
//! [`crate::InlocDataset`] (with [`crate::InlocOptions::for_native_export`]) reads back the same
//! records: lossless pixels travel beside the lossy JPEGs (`RGBcut`, `<stem>.rgb.png`).

use crate::cutout;
use crate::error::{InlocError, Result, io_err};
use crate::images;
use crate::imglist::{self, ImgListQuery};
use crate::layout::*;
use crate::ptx::{self, PtxWriteOptions};
use rp_core::Intrinsics;
use rp_core::dataset::Split;
use rp_dataset::NativeDataset;
use rp_dataset::manifest::Manifest;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// Folder of every exported query photo, training and test (InLoc's DensePV reads only this
/// folder, `params.data.q.dir`); the training ones are listed in `query/train.txt`.
pub const QUERY_DIR: &str = "query/iphone7";
/// Extension of exported query photos: lossless PNG, so that the file InLoc's DensePV reads
/// decodes to the same pixels under MATLAB/Octave and here.
pub const QUERY_EXT: &str = "png";

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ExportReport {
    pub scans: usize,
    pub db_images: usize,
    pub queries: usize,
    pub candidates: usize,
    /// Queries written at working size because the native dataset has no full-resolution photo
    /// of them (read such an export with `query_scale` unset).
    pub working_size_queries: usize,
}

/// The InLoc scene prefix of a floor: its name without trailing digits (`DUC1` → `DUC`).
pub fn scene_of_floor(floor: &str) -> String {
    let s = floor.trim_end_matches(|c: char| c.is_ascii_digit());
    if s.is_empty() { floor.to_string() } else { s.to_string() }
}

fn unrep(entity: &str, message: impl Into<String>) -> InlocError {
    InlocError::Unrepresentable { entity: entity.to_string(), message: message.into() }
}

fn plain(entity: &str, s: &str) -> Result<()> {
    if s.is_empty() || s.contains(['/', '\\']) || s.chars().any(char::is_whitespace) || s == "." || s == ".." {
        return Err(unrep(entity, format!("{s:?} cannot be used in a file name")));
    }
    Ok(())
}

struct ScanPlan {
    floor: String,
    scene: String,
    id: String,
}

struct DbPlan {
    dir: String,
    file: String,
}

/// Checks, from the manifest alone, that every record can be written in the InLoc layout, and
/// decides the file names (nothing is written if this fails).
fn plan(m: &Manifest) -> Result<(BTreeMap<String, ScanPlan>, BTreeMap<String, DbPlan>)> {
    let mut scans = BTreeMap::new();
    for s in &m.scans {
        plain(&format!("scan {}", s.name), &s.floor)?;
        if !s.projection.is_panoramic() {
            return Err(unrep(
                &format!("scan {}", s.name),
                "a perspective depth frame has no InLoc form (InLoc scans are panoramas)",
            ));
        }
        let id = s.name.strip_prefix(&format!("{}_", s.floor)).ok_or_else(|| {
            unrep(&format!("scan {}", s.name), format!("its name must be <floor>_<id> (floor {})", s.floor))
        })?;
        plain(&format!("scan {}", s.name), id)?;
        let scene = scene_of_floor(&s.floor);
        if scene.contains("_scan_") || scene.contains("_cutout_") {
            return Err(unrep(&format!("scan {}", s.name), "floor name contains _scan_ or _cutout_"));
        }
        scans.insert(s.name.clone(), ScanPlan { floor: s.floor.clone(), scene, id: id.to_string() });
    }
    let mut dbs = BTreeMap::new();
    let mut files = BTreeMap::new();
    for d in &m.db_images {
        let entity = format!("database image {}", d.name);
        let s = m.scans.iter().find(|s| s.name == d.scan).ok_or_else(|| unrep(&entity, "unknown scan"))?;
        let sp = &scans[&s.name];
        let world_from_scan = s.world_from_scan.to_iso().map_err(|e| unrep(&entity, e.to_string()))?;
        let cfw = d.camera_from_world.to_iso().map_err(|e| unrep(&entity, e.to_string()))?;
        let (yaw, pitch) = cutout_angles(&(cfw * world_from_scan)).ok_or_else(|| {
            unrep(
                &entity,
                "its pose is not a cut-out pose of its scan (camera at the scan origin, yaw and pitch, no roll)",
            )
        })?;
        let expected = db_image_name(&s.name, yaw, pitch);
        if expected != d.name {
            return Err(unrep(
                &entity,
                format!("the InLoc layout names it {expected} (from scan, yaw {yaw}, pitch {pitch})"),
            ));
        }
        let file = cutout_file_name(&sp.scene, &sp.id, yaw, pitch);
        let dir = format!("{CUTOUTS_DIR}/{}/{}", sp.floor, sp.id);
        if let Some(other) = files.insert(format!("{dir}/{file}"), d.name.clone()) {
            return Err(unrep(&entity, format!("same cut-out file as {other}")));
        }
        dbs.insert(d.name.clone(), DbPlan { dir, file });
    }
    for q in &m.queries {
        let entity = format!("query {}", q.name);
        plain(&entity, &q.name)?;
        let k = q.intrinsics;
        let expected = Intrinsics::iphone7(k.width, k.height);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
        if !(close(k.fx, expected.fx)
            && close(k.fy, expected.fy)
            && close(k.cx, expected.cx)
            && close(k.cy, expected.cy))
        {
            return Err(unrep(
                &entity,
                format!("InLoc query intrinsics are width·28/36 with a centred principal point; {k:?} is not"),
            ));
        }
    }
    Ok((scans, dbs))
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| io_err(p, e))
}

fn write_text(p: &Path, text: &str) -> Result<()> {
    std::fs::write(p, text).map_err(|e| io_err(p, e))
}

/// Writes `native` under `out` in the InLoc layout:
///
/// - `database/scans/<floor>/<scene>_scan_<id>.ptx.mat` (`A`, column-major PTX order, NaN for
///   no return) with `<scene>_scan_<id>.grid.txt` giving `rows cols column-major`;
/// - `database/alignments/<floor>/transformations/<scene>_trans_<id>.txt` (`P_after`, lines 8–11);
/// - `database/cutouts/<floor>/<id>/<scene>_cutout_<id>_<θ>_<φ>.jpg` + `.jpg.mat` (`XYZcut`,
///   lossless `RGBcut`, `Kcut`) + `<stem>.labels.png`;
/// - `query/iphone7/<name>.png` for every query (the full-resolution photo when the native
///   dataset has one, else the working image), with `<name>.labels.png`, `<name>.normals.npy`
///   (working size); `query/train.txt` (training queries), `query/poses.txt`;
/// - `candidates.mat` (ImgList of every query: `queryname` = `<name>.png`, `topNname` = cut-out
///   paths) and the same split by split as InLoc_demo names its DensePE output:
///   `outputs/densePE_top100_shortlist.mat` (test), `outputs/train/densePE_top100_shortlist.mat`.
///
/// Every record is first checked to be representable (scan names `<floor>_<id>`, database
/// images cut-out poses named by [`db_image_name`], iPhone-7 query intrinsics).
pub fn export_native_as_inloc(native: &NativeDataset, out: &Path) -> Result<ExportReport> {
    let (scan_plan, db_plan) = plan(native.manifest())?;
    let mut report = ExportReport::default();
    for i in 0..native.num_scans() {
        let s = native.load_scan(i)?;
        let p = &scan_plan[&s.name];
        let dir = out.join(SCANS_DIR).join(&p.floor);
        mkdir(&dir)?;
        let stem = format!("{}_scan_{}", p.scene, p.id);
        let opts = PtxWriteOptions { compression_level: Some(6), order: PointOrder::ColumnMajor };
        ptx::write_ptx(&dir.join(format!("{stem}{SCAN_SUFFIX}")), "A", &s.xyz, &s.rgb, &opts)?;
        let shape = GridShape { rows: s.xyz.height, cols: s.xyz.width, order: PointOrder::ColumnMajor };
        write_text(&dir.join(format!("{stem}{GRID_SUFFIX}")), &grid_sidecar_text(&shape))?;
        let ap = out.join(alignment_rel_path(&p.floor, &p.scene, &p.id));
        if let Some(parent) = ap.parent() {
            mkdir(parent)?;
        }
        write_text(&ap, &alignment_text(&s.name, &s.world_from_scan))?;
        report.scans += 1;
    }
    for i in 0..native.num_db_images() {
        let d = native.load_db_image(i)?;
        let p = &db_plan[&d.name];
        let dir = out.join(&p.dir);
        mkdir(&dir)?;
        images::write_jpeg(&dir.join(&p.file), &d.rgb)?;
        cutout::write_cutout_mat(&dir.join(format!("{}.mat", p.file)), &d.xyz, &d.rgb, &d.intrinsics)?;
        if let Some(l) = &d.labels {
            let stem = p.file.trim_end_matches(".jpg");
            images::write_png_labels(&dir.join(format!("{stem}{LABELS_SUFFIX}")), l)?;
        }
        report.db_images += 1;
    }
    let mut poses = String::from("# ground-truth query poses: name qw qx qy qz tx ty tz (camera_from_world)\n");
    let mut train = String::from("# training queries (rightplace's split; InLoc_demo does not read this file)\n");
    let mut split_of = BTreeMap::new();
    for i in 0..native.num_queries() {
        let q = native.load_query(i)?;
        let dir = out.join(QUERY_DIR);
        mkdir(&dir)?;
        let file = format!("{}.{QUERY_EXT}", q.name);
        match native.load_query_photo(i)? {
            Some(photo) => images::write_png_rgb(&dir.join(&file), &photo.rgb)?,
            None => {
                images::write_png_rgb(&dir.join(&file), &q.rgb)?;
                report.working_size_queries += 1;
            }
        }
        if q.split == Split::Train {
            let _ = writeln!(train, "{file}");
        }
        split_of.insert(file, q.split);
        if let Some(l) = &q.labels {
            images::write_png_labels(&dir.join(format!("{}{LABELS_SUFFIX}", q.name)), l)?;
        }
        if let Some(n) = &q.normals {
            rp_dataset::npy::write_f32(&dir.join(format!("{}{NORMALS_SUFFIX}", q.name)), &n.shape(), &n.data)?;
        }
        if let Some(p) = &q.gt_camera_from_world {
            let (qq, t) = rp_core::pose::qt_from_iso(p);
            let _ = writeln!(poses, "{} {} {} {} {} {} {} {}", q.name, qq[0], qq[1], qq[2], qq[3], t[0], t[1], t[2]);
        }
        report.queries += 1;
    }
    if report.queries > 0 {
        mkdir(&out.join("query"))?;
        write_text(&out.join(crate::dataset::DEFAULT_POSES_FILE), &poses)?;
        write_text(&out.join(crate::dataset::DEFAULT_TRAIN_LIST), &train)?;
    }
    let mut lists: Vec<ImgListQuery> = vec![];
    for c in native.candidates() {
        let qname = format!("{}.{QUERY_EXT}", c.query);
        if lists.last().is_none_or(|l| l.0 != qname) {
            lists.push((qname, vec![]));
        }
        let p = db_plan
            .get(&c.db_image)
            .ok_or_else(|| unrep(&format!("candidate of {}", c.query), "unknown database image"))?;
        let rel = format!("{}/{}", p.dir.trim_start_matches(&format!("{CUTOUTS_DIR}/")), p.file);
        if let Some(l) = lists.last_mut() {
            l.1.push((rel, c.score, c.camera_from_world));
        }
        report.candidates += 1;
    }
    mkdir(out)?;
    imglist::write_imglist(&out.join(crate::dataset::DEFAULT_CANDIDATE_FILES[0]), &lists)?;
    // One DensePE shortlist per split, where InLoc_demo's scripts look for it
    // (`params.output.dir = 'outputs'`, resp. 'outputs/train').
    for (split, rel) in
        [(Split::Test, crate::dataset::DEFAULT_SHORTLIST), (Split::Train, crate::dataset::TRAIN_SHORTLIST)]
    {
        let part: Vec<ImgListQuery> = lists.iter().filter(|l| split_of.get(&l.0) == Some(&split)).cloned().collect();
        let path = out.join(rel);
        if let Some(parent) = path.parent() {
            mkdir(parent)?;
        }
        imglist::write_imglist(&path, &part)?;
    }
    Ok(report)
}
