//! The image-scan graph: which panoramic scans each database image sees, by the fraction of its
//! pixels where a scan's z-buffered, front-facing points agree with the image's own depth.

use kiddo::{KdTree, SquaredEuclidean};
use nalgebra::Point3;
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::prepared::PreparedScan;
use crate::render::{RasterOptions, rasterize};
use crate::{GeomError, check_pose, xyz_channels};

/// How the graph is built.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanGraphConfig {
    /// Scans considered per database image: the spatially closest ones (the paper: 10).
    pub nearest_scans: usize,
    /// An edge needs more than this fraction of the image's pixels consistent (the paper: 10 %).
    pub min_overlap: f64,
    /// A scan point agrees with the image's depth `d` if `|Δd| < depth_tolerance_m + depth_tolerance_rel · d`.
    pub depth_tolerance_m: f64,
    pub depth_tolerance_rel: f64,
    /// Scan points whose normal is farther than this from the direction to the camera are hidden.
    pub max_backface_angle_deg: f64,
    /// Keep scan points without a normal when testing back faces.
    pub keep_points_without_normal: bool,
    /// Scan points must lie in front of this camera depth.
    pub min_depth_m: f64,
    /// The overlap test runs on at most this many pixels per database image (0 = full size): an
    /// image over it is tested on blocks of `f × f` pixels, `f` the smallest integer that fits,
    /// and its scans subsampled by the same `f` on their grids, so points per pixel, and so the
    /// overlap ratio, stay about the same (see [`overlap_factor`], [`scan_overlap_counts_subsampled`]).
    pub max_image_pixels: usize,
}

impl Default for ScanGraphConfig {
    fn default() -> Self {
        ScanGraphConfig {
            nearest_scans: 10,
            min_overlap: 0.1,
            depth_tolerance_m: 0.05,
            depth_tolerance_rel: 0.02,
            max_backface_angle_deg: 90.0,
            keep_points_without_normal: true,
            min_depth_m: 0.0,
            max_image_pixels: 49_152,
        }
    }
}

impl ScanGraphConfig {
    /// Checks that the numbers make sense.
    pub fn validate(&self) -> Result<(), GeomError> {
        let bad = |m: &str| Err(GeomError::BadConfig(format!("scan graph: {m}")));
        if self.nearest_scans == 0 {
            return bad("nearest_scans must be at least 1");
        }
        if !(0.0..=1.0).contains(&self.min_overlap) {
            return bad("min_overlap must be in [0, 1]");
        }
        if !(self.depth_tolerance_m.is_finite()
            && self.depth_tolerance_m >= 0.0
            && self.depth_tolerance_rel.is_finite()
            && self.depth_tolerance_rel >= 0.0)
        {
            return bad("depth tolerances must be finite and non-negative");
        }
        if !(self.max_backface_angle_deg.is_finite() && (0.0..=180.0).contains(&self.max_backface_angle_deg)) {
            return bad("max_backface_angle_deg must be in [0, 180]");
        }
        if !(self.min_depth_m.is_finite() && self.min_depth_m >= 0.0) {
            return bad("min_depth_m must be finite and non-negative");
        }
        if self.max_image_pixels != 0 && self.max_image_pixels < 64 {
            return bad("max_image_pixels must be 0 (full size) or at least 64");
        }
        Ok(())
    }
}

/// A database image as the graph sees it: its camera and its own depth map (camera z, NaN = none).
#[derive(Clone, Copy, Debug)]
pub struct DbView<'a> {
    pub intrinsics: Intrinsics,
    pub camera_from_world: Iso3,
    pub depth: &'a Grid<f32>,
}

/// One edge of the graph.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    pub db: usize,
    pub scan: usize,
    /// Consistent pixels over image pixels.
    pub overlap: f64,
}

/// Pixel counts behind an overlap ratio.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OverlapCounts {
    /// Pixels where the scan's visible point agrees with the image's depth.
    pub consistent: usize,
    /// Pixels some point of the scan landed in.
    pub projected: usize,
    /// Pixels with a depth in the database image.
    pub reference: usize,
    /// All pixels of the image.
    pub image: usize,
}

impl OverlapCounts {
    /// The paper's overlap: consistent pixels over image pixels.
    pub fn ratio(&self) -> f64 {
        if self.image == 0 { 0.0 } else { self.consistent as f64 / self.image as f64 }
    }
}

/// The factor the overlap test subsamples a `width × height` database image (and its scans'
/// grids) by: the smallest `f ≥ 1` with `ceil(width / f) · ceil(height / f) ≤ max_pixels`
/// (`max_pixels` 0: 1, full size).
pub fn overlap_factor(width: usize, height: usize, max_pixels: usize) -> usize {
    if max_pixels == 0 {
        return 1;
    }
    let mut f = 1;
    while width.div_ceil(f) * height.div_ceil(f) > max_pixels && f < width.max(height) {
        f += 1;
    }
    f
}

/// The camera of a database image subsampled by `factor`: coarse pixel `(i, j)` stands for the
/// `f × f` block of image pixels `f·i .. f·i + f − 1` (columns) by `f·j .. f·j + f − 1` (rows),
/// cut at the image's edge; `fx' = fx / f`, `cx' = (cx − (f − 1) / 2) / f`, so a point projects into
/// the coarse pixel whose block it projects into at full size (the overlap test's projection
/// rounds to the nearest pixel centre).
pub fn subsampled_intrinsics(intrinsics: &Intrinsics, factor: usize) -> Intrinsics {
    if factor <= 1 {
        return *intrinsics;
    }
    let (f, o) = (factor as f64, (factor as f64 - 1.0) / 2.0);
    Intrinsics {
        width: intrinsics.width.div_ceil(factor),
        height: intrinsics.height.div_ceil(factor),
        fx: intrinsics.fx / f,
        fy: intrinsics.fy / f,
        cx: (intrinsics.cx - o) / f,
        cy: (intrinsics.cy - o) / f,
    }
}

/// Camera-z depth map of a database image from its per-pixel scan-frame points (`XYZcut`), NaN
/// where there is no point.
pub fn db_depth_map(xyz: &Grid<f32>, camera_from_scan: &Iso3) -> Result<Grid<f32>, GeomError> {
    xyz_channels(xyz, "image xyz")?;
    check_pose(camera_from_scan)?;
    let m = camera_from_scan.to_homogeneous();
    let mut out = Grid::filled(xyz.width, xyz.height, 1, f32::NAN);
    for (p, d) in xyz.data.chunks_exact(3).zip(&mut out.data) {
        if p.iter().all(|v| v.is_finite()) {
            let z = m[(2, 0)] * p[0] as f64 + m[(2, 1)] * p[1] as f64 + m[(2, 2)] * p[2] as f64 + m[(2, 3)];
            *d = z as f32;
        }
    }
    Ok(out)
}

/// Indices of the `k` scan centres closest to `db_camera_center`, nearest first, ties by index.
pub fn nearest_scans(
    db_camera_center: &Point3<f64>,
    scan_centers: &[Point3<f64>],
    k: usize,
) -> Result<Vec<usize>, GeomError> {
    Ok(NearestScans::new(scan_centers)?.query(db_camera_center, k))
}

/// A k-d tree over the distinct scan centres (kiddo's fixed leaves cannot hold many identical
/// points, so coincident centres share one entry).
struct NearestScans {
    tree: KdTree<f64, 3>,
    /// Scan indices at each distinct centre, ascending.
    groups: Vec<Vec<usize>>,
}

impl NearestScans {
    fn new(centers: &[Point3<f64>]) -> Result<NearestScans, GeomError> {
        let mut by_position: BTreeMap<[u64; 3], usize> = BTreeMap::new();
        let mut groups: Vec<Vec<usize>> = Vec::new();
        let mut tree: KdTree<f64, 3> = KdTree::new();
        for (i, c) in centers.iter().enumerate() {
            if !c.coords.iter().all(|v| v.is_finite()) {
                return Err(GeomError::BadScanCenter(i));
            }
            // +0.0 and −0.0 are the same position.
            let key = [c.x + 0.0, c.y + 0.0, c.z + 0.0].map(f64::to_bits);
            let g = *by_position.entry(key).or_insert_with(|| {
                tree.add(&[c.x, c.y, c.z], groups.len() as u64);
                groups.push(Vec::new());
                groups.len() - 1
            });
            groups[g].push(i);
        }
        Ok(NearestScans { tree, groups })
    }

    fn query(&self, q: &Point3<f64>, k: usize) -> Vec<usize> {
        if k == 0 || self.groups.is_empty() || !q.coords.iter().all(|v| v.is_finite()) {
            return Vec::new();
        }
        let q = [q.x, q.y, q.z];
        let nearest = self.tree.nearest_n::<SquaredEuclidean>(&q, k.min(self.groups.len()));
        let Some(radius) = nearest.iter().map(|n| n.distance).max_by(f64::total_cmp) else { return Vec::new() };
        // Everything as near as the k-th, so ties at the boundary resolve by index, not tree order.
        let mut hits: Vec<(f64, usize)> = self
            .tree
            .within_unsorted::<SquaredEuclidean>(&q, radius)
            .into_iter()
            .chain(nearest)
            .flat_map(|n| self.groups[n.item as usize].iter().map(move |&i| (n.distance, i)))
            .collect();
        hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        hits.dedup_by_key(|h| h.1);
        hits.truncate(k);
        hits.into_iter().map(|h| h.1).collect()
    }
}

/// Projects `scan` into the database image (z-buffer, back faces dropped) and counts the pixels
/// where its visible point agrees with the image's own depth.
pub fn scan_overlap_counts(
    db: &DbView,
    scan: &PreparedScan,
    cfg: &ScanGraphConfig,
) -> Result<OverlapCounts, GeomError> {
    scan_overlap_counts_subsampled(db, scan, cfg, 1)
}

/// [`scan_overlap_counts`] on the database image subsampled by `factor` (see
/// [`subsampled_intrinsics`]), for a `scan` the caller subsampled by the same factor on its grid
/// (every `factor`-th cell of every `factor`-th row), so that points per pixel stay about those
/// at full size. The counts are of coarse pixels (blocks): one has a reference depth if any pixel
/// of its block has one, and its visible point (the nearest of the block's) is consistent if it
/// agrees with the depth of the image pixel it falls in at full size. Factor 1 is the full-size
/// test.
pub fn scan_overlap_counts_subsampled(
    db: &DbView,
    scan: &PreparedScan,
    cfg: &ScanGraphConfig,
    factor: usize,
) -> Result<OverlapCounts, GeomError> {
    cfg.validate()?;
    let k = &db.intrinsics;
    k.validate()?;
    if db.depth.width != k.width
        || db.depth.height != k.height
        || db.depth.channels != 1
        || db.depth.data.len() != k.width * k.height
    {
        return Err(GeomError::Shape {
            what: "database depth map",
            expected: format!("{}x{}x1", k.height, k.width),
            got: format!("{}x{}x{}", db.depth.height, db.depth.width, db.depth.channels),
        });
    }
    let f = factor.max(1);
    let kc = subsampled_intrinsics(k, f);
    let opts = RasterOptions {
        min_depth_m: cfg.min_depth_m,
        max_depth_m: None,
        backface_cos: Some(cfg.max_backface_angle_deg.to_radians().cos()),
        keep_points_without_normal: cfg.keep_points_without_normal,
        projection: crate::render::Projection::F32,
    };
    let zb = rasterize(&[scan], &db.camera_from_world, &kc, &opts)?;
    let mut counts = OverlapCounts { consistent: 0, projected: 0, reference: 0, image: kc.width * kc.height };
    let agrees = |d: f64, d_ref: f64| (d - d_ref).abs() < cfg.depth_tolerance_m + cfg.depth_tolerance_rel * d_ref;
    let m = db.camera_from_world.to_homogeneous();
    // The image pixel a visible point falls in at full size (nearest centre, kept in its block).
    let fine_pixel = |idx: usize, cols: &std::ops::Range<usize>, rows: &std::ops::Range<usize>| {
        let p = scan.point_world(idx).map(f64::from);
        let c: [f64; 3] = std::array::from_fn(|r| m[(r, 0)] * p[0] + m[(r, 1)] * p[1] + m[(r, 2)] * p[2] + m[(r, 3)]);
        let u = (k.fx * c[0] / c[2] + k.cx + 0.5).floor().clamp(cols.start as f64, (cols.end - 1) as f64);
        let v = (k.fy * c[1] / c[2] + k.cy + 0.5).floor().clamp(rows.start as f64, (rows.end - 1) as f64);
        v as usize * k.width + u as usize
    };
    for j in 0..kc.height {
        let rows = f * j..(f * j + f).min(k.height);
        for i in 0..kc.width {
            let cols = f * i..(f * i + f).min(k.width);
            let has_ref = rows
                .clone()
                .any(|y| db.depth.data[y * k.width + cols.start..y * k.width + cols.end].iter().any(|d| d.is_finite()));
            counts.reference += has_ref as usize;
            let Some((_, idx, d)) = zb.winner(j * kc.width + i) else { continue };
            counts.projected += 1;
            let at = if f == 1 { j * k.width + i } else { fine_pixel(idx, &cols, &rows) };
            let d_ref = db.depth.data[at];
            if d_ref.is_finite() && agrees(d as f64, d_ref as f64) {
                counts.consistent += 1;
            }
        }
    }
    Ok(counts)
}

/// The paper's overlap of `scan` with the database image: consistent pixels over image pixels.
pub fn scan_overlap(db: &DbView, scan: &PreparedScan, cfg: &ScanGraphConfig) -> Result<f64, GeomError> {
    Ok(scan_overlap_counts(db, scan, cfg)?.ratio())
}

/// Edges of the image-scan graph at full size (`max_image_pixels` is the caller's to apply, as
/// the scan-graph stage does with [`overlap_factor`]): for every database image, its
/// `nearest_scans` closest scans whose overlap exceeds `min_overlap`; sorted by database index, then scan index. Database images
/// run in parallel; the result is the same on any number of threads.
pub fn build_edges(dbs: &[DbView], scans: &[&PreparedScan], cfg: &ScanGraphConfig) -> Result<Vec<Edge>, GeomError> {
    cfg.validate()?;
    let centers: Vec<Point3<f64>> = scans.iter().map(|s| s.center()).collect();
    let index = NearestScans::new(&centers)?;
    let per_db: Vec<Result<Vec<Edge>, GeomError>> = dbs
        .par_iter()
        .enumerate()
        .map(|(d, db)| {
            check_pose(&db.camera_from_world)?;
            let c = rp_core::pose::camera_center(&db.camera_from_world);
            let mut near = index.query(&c, cfg.nearest_scans);
            near.sort_unstable();
            let mut edges = Vec::new();
            for s in near {
                let overlap = scan_overlap(db, scans[s], cfg)?;
                if overlap > cfg.min_overlap {
                    edges.push(Edge { db: d, scan: s, overlap });
                }
            }
            Ok(edges)
        })
        .collect();
    let mut out = Vec::new();
    for e in per_db {
        out.extend(e?);
    }
    Ok(out)
}
