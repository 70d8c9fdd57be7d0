//! Normal baking: per-point surface normals by a least-squares plane fit over a grid
//! neighbourhood of each point, for panoramic scans (scan frame) and database images (camera frame).
//!
//! The paper (§3.2) fits the plane to the 3D points that project within a 5×5 pixel patch of the
//! rendered view. Baked once per scan, that patch is a window of the scan grid whose angular size,
//! seen from the scanner, is that of 5 rendered pixels ([`ScanWindow::for_angle`]): its number of
//! cells grows with the scan's density, so the fit covers the same surface whatever the density. A
//! fixed number of cells ([`ScanWindow::square`], `window_unit = "scan_cells"`) shrinks the patch
//! as the scans get denser, and with range noise fixed the fits turn non-planar and are rejected.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Iso3};
use serde::{Deserialize, Serialize};

use crate::{GeomError, check_pose, xyz_channels};

/// Eigenvalue spread below which the neighbourhood counts as a line or a point: the second smallest
/// eigenvalue must exceed this fraction of the largest, or the plane is undetermined.
pub const MIN_LINE_SPREAD_RATIO: f64 = 1e-8;

/// Largest side of a fit's window in grid cells (either unit): the plane fit costs its area per
/// point.
pub const MAX_WINDOW: usize = 31;

/// What `window_size` counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowUnit {
    /// Pixels of the rendered views (the query's working image, the paper's 5×5 patch): per scan,
    /// the scan-grid window of the same angular size seen from the scanner.
    #[default]
    RenderPixels,
    /// Cells of the scan grid, whatever the scan's density.
    ScanCells,
}

/// How normals are fitted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormalsConfig {
    /// Side of the square neighbourhood (odd, ≥ 3), in `window_unit`s; the paper uses 5×5
    /// rendered pixels.
    pub window_size: usize,
    /// What `window_size` counts (database-image normal maps always count their own pixels).
    pub window_unit: WindowUnit,
    /// A window side with more cells than this (odd) is sampled at this many cells spread evenly
    /// over it: the fit covers the same surface, and costs at most its square per point.
    pub max_samples_per_side: usize,
    /// Fewest valid neighbours (the centre included) a fit needs.
    pub min_neighbors: usize,
    /// Largest accepted ratio λ₀/λ₁ of the two smallest covariance eigenvalues; above it the
    /// neighbourhood is not planar (an edge or a corner) and the normal is invalid. A plane with
    /// noise at a third of the point spacing gives about 0.05, a symmetric 90° fold about 0.28.
    pub max_planarity_ratio: f64,
    /// Drop neighbours farther from the centre point than
    /// `max_neighbor_distance_m + max_neighbor_distance_rel · range(centre)` (depth discontinuities).
    pub reject_discontinuities: bool,
    /// Absolute part of the discontinuity threshold, metres.
    pub max_neighbor_distance_m: f64,
    /// Part of the discontinuity threshold proportional to the centre point's range from the sensor.
    pub max_neighbor_distance_rel: f64,
    /// The grid is an equirectangular panorama whose first and last columns are neighbours. Only
    /// [`bake_scan_normals`] uses it; perspective images never wrap.
    pub wrap_columns: bool,
    /// Whether the normals stage also bakes a normal map per database image (for inspection:
    /// nothing downstream reads them, and at InLoc size they cost as much as the scans'). The
    /// functions here ignore it.
    pub db_normal_maps: bool,
}

impl Default for NormalsConfig {
    fn default() -> Self {
        NormalsConfig {
            window_size: 5,
            window_unit: WindowUnit::RenderPixels,
            max_samples_per_side: 9,
            min_neighbors: 6,
            max_planarity_ratio: 0.2,
            reject_discontinuities: true,
            max_neighbor_distance_m: 0.1,
            max_neighbor_distance_rel: 0.05,
            wrap_columns: true,
            db_normal_maps: false,
        }
    }
}

impl NormalsConfig {
    /// Checks that the numbers make sense.
    pub fn validate(&self) -> Result<(), GeomError> {
        let bad = |m: &str| Err(GeomError::BadConfig(format!("normals: {m}")));
        if self.window_size < 3 || self.window_size.is_multiple_of(2) {
            return bad("window_size must be odd and at least 3");
        }
        if self.max_samples_per_side < 3 || self.max_samples_per_side.is_multiple_of(2) {
            return bad("max_samples_per_side must be odd and at least 3");
        }
        if self.min_neighbors < 3 {
            return bad("min_neighbors must be at least 3");
        }
        if !(self.max_planarity_ratio.is_finite() && self.max_planarity_ratio > 0.0) {
            return bad("max_planarity_ratio must be finite and positive");
        }
        if !(self.max_neighbor_distance_m.is_finite()
            && self.max_neighbor_distance_m >= 0.0
            && self.max_neighbor_distance_rel.is_finite()
            && self.max_neighbor_distance_rel >= 0.0)
        {
            return bad("neighbour distance thresholds must be finite and non-negative");
        }
        Ok(())
    }
}

/// The grid neighbourhood of a scan's plane fits: `rows` grid rows, and per grid row the number of
/// columns (both odd), centred on the point.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScanWindow {
    pub rows: usize,
    pub cols: Vec<usize>,
}

impl ScanWindow {
    /// `size × size` cells on every row of a grid `height` rows high.
    pub fn square(size: usize, height: usize) -> ScanWindow {
        ScanWindow { rows: size, cols: vec![size; height] }
    }

    /// The window whose angular size, seen from the scanner at the scan-frame origin, is
    /// `angle_rad` in both directions: rows from the median angle between vertically adjacent
    /// points, columns per grid row from that row's median angle between horizontally adjacent
    /// points (a panorama's rows shrink towards the poles, so they get more columns). Each side is
    /// odd, at least 3 and at most [`MAX_WINDOW`] (and never wider than the grid). `None` if no two
    /// adjacent points are valid.
    pub fn for_angle(xyz: &Grid<f32>, angle_rad: f64) -> Result<Option<ScanWindow>, GeomError> {
        xyz_channels(xyz, "scan xyz")?;
        if !(angle_rad.is_finite() && angle_rad > 0.0) {
            return Err(GeomError::BadConfig(format!("normals: window angle must be positive, got {angle_rad}")));
        }
        let (w, h) = (xyz.width, xyz.height);
        let at = |r: usize, c: usize| &xyz.data[(r * w + c) * 3..(r * w + c) * 3 + 3];
        // Per grid row: the median angle to the right-hand neighbour, and to the one below.
        let per_row: Vec<(f64, f64)> = (0..h)
            .into_par_iter()
            .map(|r| {
                let across: Vec<f64> =
                    (0..w.saturating_sub(1)).filter_map(|c| angle_between(at(r, c), at(r, c + 1))).collect();
                let down: Vec<f64> = if r + 1 < h {
                    (0..w).filter_map(|c| angle_between(at(r, c), at(r + 1, c))).collect()
                } else {
                    Vec::new()
                };
                (median(across), median(down))
            })
            .collect();
        let vertical = median(per_row.iter().map(|p| p.1).filter(|a| a.is_finite()).collect());
        let horizontal = median(per_row.iter().map(|p| p.0).filter(|a| a.is_finite()).collect());
        if !vertical.is_finite() && !horizontal.is_finite() {
            return Ok(None);
        }
        // A grid one point high or wide has only one direction: square cells.
        let vertical = if vertical.is_finite() { vertical } else { horizontal };
        let horizontal = if horizontal.is_finite() { horizontal } else { vertical };
        let widest = if w % 2 == 1 { w } else { w.saturating_sub(1) }.max(1);
        let side = |cell: f64, cap: usize| -> usize {
            let cells = angle_rad / cell;
            let half = if cells.is_finite() { ((cells - 1.0) / 2.0).round().max(1.0) } else { f64::INFINITY };
            let cap_half = (cap.max(3) - 1) / 2;
            2 * (half.min(cap_half as f64) as usize) + 1
        };
        let rows = side(vertical, MAX_WINDOW.min(if h % 2 == 1 { h } else { h.saturating_sub(1) }));
        let cols = per_row
            .iter()
            .map(|p| side(if p.0.is_finite() { p.0 } else { horizontal }, MAX_WINDOW.min(widest)))
            .collect();
        Ok(Some(ScanWindow { rows, cols }))
    }

    /// A short description: `13 rows × 13 cols`, or `13 rows × 13–31 cols`.
    pub fn describe(&self) -> String {
        let lo = self.cols.iter().min().copied().unwrap_or(0);
        let hi = self.cols.iter().max().copied().unwrap_or(0);
        if lo == hi {
            format!("{} rows × {lo} cols", self.rows)
        } else {
            format!("{} rows × {lo}–{hi} cols", self.rows)
        }
    }

    fn check(&self, height: usize) -> Result<(), GeomError> {
        let odd = |n: usize| n >= 1 && n % 2 == 1;
        if !odd(self.rows) || self.cols.len() != height || !self.cols.iter().all(|&c| odd(c)) {
            return Err(GeomError::BadConfig(format!(
                "normals: a window needs an odd number of rows and an odd number of columns for each of the {height} grid rows"
            )));
        }
        Ok(())
    }
}

/// The angle between the directions of two points from the origin; `None` unless both are valid
/// and away from the origin.
#[inline]
fn angle_between(p: &[f32], q: &[f32]) -> Option<f64> {
    if !(p.iter().chain(q).all(|v| v.is_finite())) {
        return None;
    }
    let a = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let b = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
    if a.norm_squared() == 0.0 || b.norm_squared() == 0.0 {
        return None;
    }
    Some(a.cross(&b).norm().atan2(a.dot(&b)))
}

/// The upper median (NaN if empty).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Per-point normals of a panoramic scan in the scan frame, oriented towards the scanner (the scan
/// frame origin), over `window_size × window_size` grid cells. `xyz` is `rows × cols × 3` in
/// scanner order, NaN where there is no point; the result has the same shape, NaN where no normal
/// could be fitted.
pub fn bake_scan_normals(xyz: &Grid<f32>, cfg: &NormalsConfig) -> Result<Grid<f32>, GeomError> {
    bake_scan_normals_in(xyz, cfg, &ScanWindow::square(cfg.window_size, xyz.height))
}

/// [`bake_scan_normals`] over the given window (`cfg.window_size` is not read).
pub fn bake_scan_normals_in(xyz: &Grid<f32>, cfg: &NormalsConfig, window: &ScanWindow) -> Result<Grid<f32>, GeomError> {
    cfg.validate()?;
    xyz_channels(xyz, "scan xyz")?;
    window.check(xyz.height)?;
    Ok(bake(xyz, cfg, window, cfg.wrap_columns))
}

/// Normal map of a database image in the camera frame, oriented towards the camera. `xyz` is the
/// image's `height × width × 3` points in the scan frame (InLoc's `XYZcut`).
pub fn bake_image_normals(
    xyz: &Grid<f32>,
    camera_from_scan: &Iso3,
    cfg: &NormalsConfig,
) -> Result<Grid<f32>, GeomError> {
    cfg.validate()?;
    xyz_channels(xyz, "image xyz")?;
    check_pose(camera_from_scan)?;
    let m = camera_from_scan.to_homogeneous();
    let mut in_camera = xyz.clone();
    for p in in_camera.data.chunks_exact_mut(3) {
        let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let q = m.fixed_view::<3, 3>(0, 0) * v + m.fixed_view::<3, 1>(0, 3);
        p[0] = q.x as f32;
        p[1] = q.y as f32;
        p[2] = q.z as f32;
    }
    Ok(bake(&in_camera, cfg, &ScanWindow::square(cfg.window_size, xyz.height), false))
}

/// The fit for every point, rows in parallel; each output value depends only on its neighbourhood,
/// so the result is the same on any number of threads.
fn bake(xyz: &Grid<f32>, cfg: &NormalsConfig, window: &ScanWindow, wrap: bool) -> Grid<f32> {
    let (w, h) = (xyz.width, xyz.height);
    let mut out = Grid::filled(w, h, 3, f32::NAN);
    if w == 0 || h == 0 {
        return out;
    }
    let half = window.rows / 2;
    let row_offsets = sampled_offsets(half, cfg.max_samples_per_side);
    out.data.par_chunks_mut(w * 3 * ROWS_PER_TASK).enumerate().for_each(|(task, out_rows)| {
        // The task's rows and the window's reach above and below, in f64, NaN where no point.
        let first_row = (task * ROWS_PER_TASK).saturating_sub(half);
        let end_row = ((task + 1) * ROWS_PER_TASK + half).min(h);
        let band: Vec<[f64; 3]> = xyz.data[first_row * w * 3..end_row * w * 3]
            .chunks_exact(3)
            .map(|p| {
                if p[0].is_finite() && p[1].is_finite() && p[2].is_finite() {
                    [p[0] as f64, p[1] as f64, p[2] as f64]
                } else {
                    [f64::NAN; 3]
                }
            })
            .collect();
        let band = Band { points: &band, first_row, width: w };
        for (i, out_row) in out_rows.chunks_exact_mut(w * 3).enumerate() {
            let row = task * ROWS_PER_TASK + i;
            let col_offsets = sampled_offsets(window.cols[row] / 2, cfg.max_samples_per_side);
            let window = Offsets { rows: &row_offsets, cols: &col_offsets };
            for col in 0..w {
                if let Some(n) = fit_at(xyz, &band, row, col, window, cfg, wrap) {
                    out_row[col * 3..col * 3 + 3].copy_from_slice(&n);
                }
            }
        }
    });
    out
}

/// The offsets `-half..=half` a window visits along one side: all of them, or, when there are
/// more than `max_samples` (odd), that many spread evenly (the nearest cells to equal steps from
/// `-half` to `half`, the centre and both ends included).
fn sampled_offsets(half: usize, max_samples: usize) -> Vec<isize> {
    let m = max_samples / 2;
    if half <= m || m == 0 {
        return (-(half as isize)..=half as isize).collect();
    }
    (-(m as isize)..=m as isize).map(|k| (k as f64 * half as f64 / m as f64).round() as isize).collect()
}

/// Grid rows per parallel task of [`bake`].
const ROWS_PER_TASK: usize = 16;

/// Consecutive grid rows converted to f64 (NaN where the point is missing).
struct Band<'a> {
    points: &'a [[f64; 3]],
    first_row: usize,
    width: usize,
}

#[inline]
fn point(xyz: &Grid<f32>, col: usize, row: usize) -> Option<[f64; 3]> {
    let i = (row * xyz.width + col) * 3;
    let p = &xyz.data[i..i + 3];
    if p[0].is_finite() && p[1].is_finite() && p[2].is_finite() {
        Some([p[0] as f64, p[1] as f64, p[2] as f64])
    } else {
        None
    }
}

/// The grid offsets a fit visits around its centre: rows, and columns on every row (ascending,
/// 0 included).
#[derive(Clone, Copy)]
struct Offsets<'a> {
    rows: &'a [isize],
    cols: &'a [isize],
}

/// Plane fit at one grid cell; `None` where the normal is undetermined.
fn fit_at(
    xyz: &Grid<f32>,
    band: &Band,
    row: usize,
    col: usize,
    window: Offsets,
    cfg: &NormalsConfig,
    wrap: bool,
) -> Option<[f32; 3]> {
    let centre = point(xyz, col, row)?;
    let (w, h) = (xyz.width as isize, xyz.height as isize);
    let reach = window.cols.last().copied().unwrap_or(0);
    let range = (centre[0] * centre[0] + centre[1] * centre[1] + centre[2] * centre[2]).sqrt();
    let max_dist = cfg.max_neighbor_distance_m + cfg.max_neighbor_distance_rel * range;
    let max_dist2 = max_dist * max_dist;
    let mut sums = Moments::default();
    let (row_i, col_i) = (row as isize, col as isize);
    if col_i >= reach && col_i + reach < w {
        // Away from the side edges no column wraps or leaves the grid: the same neighbours in the
        // same order as the general loop below, with plain indexing.
        for &dr in window.rows {
            let r = row_i + dr;
            if r < 0 || r >= h {
                continue;
            }
            let centre_at = (r as usize - band.first_row) * band.width + col;
            for &dc in window.cols {
                let p = &band.points[(centre_at as isize + dc) as usize];
                if p[0].is_nan() {
                    continue;
                }
                let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
                if cfg.reject_discontinuities && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > max_dist2 {
                    continue;
                }
                sums.add(d);
            }
        }
        return oriented_normal(&sums, &centre, cfg);
    }
    for &dr in window.rows {
        let r = row_i + dr;
        if r < 0 || r >= h {
            continue;
        }
        for &dc in window.cols {
            let mut c = col_i + dc;
            if wrap {
                c = c.rem_euclid(w);
                // A window wider than the grid would visit a column twice.
                if dc != 0 && c == col_i {
                    continue;
                }
            } else if c < 0 || c >= w {
                continue;
            }
            let Some(p) = point(xyz, c as usize, r as usize) else { continue };
            let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
            if cfg.reject_discontinuities && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > max_dist2 {
                continue;
            }
            sums.add(d);
        }
    }
    oriented_normal(&sums, &centre, cfg)
}

/// Running sums of a neighbourhood's offsets from its centre point: how many, `Σ d` and the six
/// distinct `Σ d_i·d_j`. The offsets are small (within the discontinuity threshold of the
/// centre), so the covariance from the sums loses nothing a two-pass mean would keep.
#[derive(Clone, Copy, Default)]
struct Moments {
    n: usize,
    s: [f64; 3],
    ss: [f64; 6],
}

impl Moments {
    #[inline]
    fn add(&mut self, d: [f64; 3]) {
        self.n += 1;
        for (s, v) in self.s.iter_mut().zip(d) {
            *s += v;
        }
        self.ss[0] += d[0] * d[0];
        self.ss[1] += d[0] * d[1];
        self.ss[2] += d[0] * d[2];
        self.ss[3] += d[1] * d[1];
        self.ss[4] += d[1] * d[2];
        self.ss[5] += d[2] * d[2];
    }

    /// The covariance of the offsets about their mean.
    fn covariance(&self) -> Matrix3<f64> {
        let n = self.n as f64;
        let m = self.s.map(|v| v / n);
        let c = [
            self.ss[0] / n - m[0] * m[0],
            self.ss[1] / n - m[0] * m[1],
            self.ss[2] / n - m[0] * m[2],
            self.ss[3] / n - m[1] * m[1],
            self.ss[4] / n - m[1] * m[2],
            self.ss[5] / n - m[2] * m[2],
        ];
        Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5])
    }
}

/// The plane normal of a neighbourhood from its sums, oriented towards the sensor at the origin.
#[inline]
fn oriented_normal(sums: &Moments, centre: &[f64; 3], cfg: &NormalsConfig) -> Option<[f32; 3]> {
    if sums.n < cfg.min_neighbors {
        return None;
    }
    let n = plane_of(&sums.covariance(), cfg.max_planarity_ratio)?;
    // Orient towards the sensor at the origin: n · (0 − p) > 0.
    let facing = -(n.x * centre[0] + n.y * centre[1] + n.z * centre[2]);
    let s = if facing < 0.0 { -1.0 } else { 1.0 };
    Some([(s * n.x) as f32, (s * n.y) as f32, (s * n.z) as f32])
}

/// The smallest-eigenvalue direction of a neighbourhood's covariance, if the neighbourhood is a
/// plane: spread in two directions and flat enough in the third.
fn plane_of(cov: &Matrix3<f64>, max_planarity_ratio: f64) -> Option<Vector3<f64>> {
    let (values, vector) = smallest_eigen(cov)?;
    let [l0, l1, l2] = values;
    if l2.is_nan() || l2 <= 0.0 || l1 <= MIN_LINE_SPREAD_RATIO * l2 {
        return None;
    }
    if l0.max(0.0) > max_planarity_ratio * l1 {
        return None;
    }
    Some(vector)
}

/// The two-pass covariance (mean first, then the outer products about it) the fit used before
/// [`Moments`]: the reference the one-pass sums are tested against.
#[cfg(test)]
fn two_pass_covariance(offsets: &[[f64; 3]]) -> Matrix3<f64> {
    let n = offsets.len() as f64;
    let mut mean = [0.0f64; 3];
    for d in offsets {
        for k in 0..3 {
            mean[k] += d[k] / n;
        }
    }
    let mut c = Matrix3::zeros();
    for d in offsets {
        let v = Vector3::new(d[0] - mean[0], d[1] - mean[1], d[2] - mean[2]);
        c += v * v.transpose() / n;
    }
    c
}

/// Ascending eigenvalues of a symmetric 3×3 matrix and the unit eigenvector of the smallest, by the
/// closed-form trigonometric solution; falls back to nalgebra's iterative solver when the
/// closed form cannot isolate the eigenvector.
fn smallest_eigen(a: &Matrix3<f64>) -> Option<([f64; 3], Vector3<f64>)> {
    if a.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p == 0.0 {
        // A multiple of the identity: no preferred direction.
        return None;
    }
    let b = (a - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let l2 = q + 2.0 * p * phi.cos();
    let l0 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let l1 = 3.0 * q - l2 - l0;
    // The eigenvector of l0 is orthogonal to the rows of (A − l0·I); take the best-conditioned
    // cross product of two rows.
    let m = a - Matrix3::identity() * l0;
    let (r0, r1, r2) = (m.row(0).transpose(), m.row(1).transpose(), m.row(2).transpose());
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = c.iter().max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let scale = m.norm_squared();
    if best.norm_squared() > CROSS_PRODUCT_CONDITION * scale * scale {
        return Some(([l0, l1, l2], best.normalize()));
    }
    let eig = SymmetricEigen::new(*a);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let v = eig.eigenvectors.column(order[0]).into_owned();
    Some(([eig.eigenvalues[order[0]], eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]], v.normalize()))
}

/// Below this squared-norm ratio the cross product of two rows is too ill-conditioned to give the
/// eigenvector (the two smallest eigenvalues nearly coincide).
const CROSS_PRODUCT_CONDITION: f64 = 1e-12;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const MAX_NORMAL_ERR_DEG: f64 = 1.0;
    /// A corner cell fits only 3×3 noisy points.
    const NOISY_MAX_NORMAL_ERR_DEG: f64 = 2.0;

    fn grid(w: usize, h: usize, mut f: impl FnMut(usize, usize) -> [f32; 3]) -> Grid<f32> {
        let mut g = Grid::filled(w, h, 3, f32::NAN);
        for y in 0..h {
            for x in 0..w {
                g.pixel_mut(x, y).copy_from_slice(&f(x, y));
            }
        }
        g
    }

    fn angle_deg(a: &[f32], b: &Vector3<f64>) -> f64 {
        let a = Vector3::new(a[0] as f64, a[1] as f64, a[2] as f64);
        (a.dot(b) / a.norm() / b.norm()).clamp(-1.0, 1.0).acos().to_degrees()
    }

    #[test]
    fn tilted_noisy_plane_gives_its_normal_towards_the_scanner() {
        // Plane through (0, 0, 3) with normal (0.3, -0.2, 1) (pointing away from the origin).
        let n = Vector3::new(0.3, -0.2, 1.0).normalize();
        let u = n.cross(&Vector3::x()).normalize();
        let v = n.cross(&u);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise_m = 0.001;
        let spacing_m = 0.02;
        let g = grid(20, 15, |x, y| {
            let p = Vector3::new(0.0, 0.0, 3.0)
                + u * (x as f64 - 10.0) * spacing_m
                + v * (y as f64 - 7.0) * spacing_m
                + n * rng.random_range(-noise_m..noise_m);
            [p.x as f32, p.y as f32, p.z as f32]
        });
        let cfg = NormalsConfig { wrap_columns: false, ..Default::default() };
        let out = bake_scan_normals(&g, &cfg).unwrap();
        for (x, y) in [(0, 0), (10, 7), (19, 14), (5, 12)] {
            // Towards the scanner: opposite to n.
            let err = angle_deg(out.pixel(x, y), &-n);
            assert!(err < NOISY_MAX_NORMAL_ERR_DEG, "({x},{y}) off by {err}°");
        }
    }

    /// An equirectangular panorama (`h` rows of elevation over the full sphere, `2h` columns of
    /// azimuth) of a wall at `x = 3 m` with range noise, NaN where a ray misses it (`y` down).
    fn wall_panorama(h: usize, noise_m: f64, seed: u64) -> Grid<f32> {
        let w = 2 * h;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        grid(w, h, |c, r| {
            let el = std::f64::consts::PI * ((r as f64 + 0.5) / h as f64 - 0.5);
            let az = std::f64::consts::TAU * (c as f64 + 0.5) / w as f64 - std::f64::consts::PI;
            let d = Vector3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin());
            if d.x < 0.2 {
                return [f32::NAN; 3];
            }
            let noise = if noise_m > 0.0 { rng.random_range(-noise_m..noise_m) } else { 0.0 };
            let p = d * (3.0 / d.x + noise);
            [p.x as f32, p.y as f32, p.z as f32]
        })
    }

    #[test]
    fn window_for_an_angle_follows_the_grid_density() {
        let step = std::f64::consts::PI / 128.0;
        let g = wall_panorama(128, 0.0, 1);
        // Five cells' angle: 5 rows; on the equator 5 columns, near the poles (rows shrink with
        // cos(elevation)) more.
        let win = ScanWindow::for_angle(&g, 5.0 * step).unwrap().unwrap();
        assert_eq!(win.rows, 5);
        assert_eq!(win.cols[64], 5);
        // Row 16: elevation −67.5°, cos ≈ 0.38: about 13 columns.
        assert!((11..=15).contains(&win.cols[16]), "{:?}", &win.cols[14..18]);
        assert!(win.cols.iter().all(|&c| c % 2 == 1 && (5..=MAX_WINDOW).contains(&c)));
        // Twice the density: twice the cells (10, between 9 and 11: a tie goes to the larger).
        let g2 = wall_panorama(256, 0.0, 1);
        let win2 = ScanWindow::for_angle(&g2, 5.0 * step).unwrap().unwrap();
        assert_eq!((win2.rows, win2.cols[128]), (11, 11));
        // Tiny angles still fit 3 x 3; huge ones are capped.
        let small = ScanWindow::for_angle(&g, 0.1 * step).unwrap().unwrap();
        assert_eq!((small.rows, small.cols[64]), (3, 3));
        let big = ScanWindow::for_angle(&g, 100.0 * step).unwrap().unwrap();
        assert_eq!((big.rows, big.cols[64]), (MAX_WINDOW, MAX_WINDOW));
        assert_eq!(big.describe(), format!("{MAX_WINDOW} rows × {MAX_WINDOW} cols"));
        // No two adjacent points: no window; a bad angle is an error.
        let lonely = grid(4, 4, |x, y| if (x + y) % 2 == 0 { [1.0, 0.0, 0.0] } else { [f32::NAN; 3] });
        assert_eq!(ScanWindow::for_angle(&lonely, 0.1).unwrap(), None);
        assert!(ScanWindow::for_angle(&g, 0.0).is_err());
        assert!(ScanWindow::for_angle(&g, f64::NAN).is_err());
    }

    /// Fraction of the wall's points seen within 45° of its normal that get a normal within 5° of
    /// the true one.
    fn good_fraction(g: &Grid<f32>, n: &Grid<f32>) -> f64 {
        let truth = Vector3::new(-1.0, 0.0, 0.0);
        let (mut valid, mut good) = (0usize, 0usize);
        for (p, q) in g.data.chunks_exact(3).zip(n.data.chunks_exact(3)) {
            let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            if p[0].is_finite() && p[0] / range > std::f32::consts::FRAC_1_SQRT_2 {
                valid += 1;
                good += usize::from(q[0].is_finite() && angle_deg(q, &truth) < 5.0);
            }
        }
        good as f64 / valid as f64
    }

    #[test]
    fn a_window_of_fixed_angle_keeps_normals_at_higher_density() {
        // Range noise at half the coarse grid's spacing on the wall (the demo's 5 mm at 1 cm): at 2x
        // the rows and columns a 5 x 5 cell window spans half the surface it did and the plane
        // fits fail more often; a window of fixed angle keeps them.
        let cfg = NormalsConfig::default();
        let angle = 5.0 * std::f64::consts::PI / 96.0;
        let coarse = wall_panorama(96, 0.05, 2);
        let dense = wall_panorama(192, 0.05, 3);
        let cells_coarse = good_fraction(&coarse, &bake_scan_normals(&coarse, &cfg).unwrap());
        let cells_dense = good_fraction(&dense, &bake_scan_normals(&dense, &cfg).unwrap());
        let win = ScanWindow::for_angle(&dense, angle).unwrap().unwrap();
        let angle_dense = good_fraction(&dense, &bake_scan_normals_in(&dense, &cfg, &win).unwrap());
        assert!(cells_dense < cells_coarse - 0.05, "fixed cells: {cells_coarse} -> {cells_dense}");
        assert!(angle_dense > cells_coarse - 0.01, "fixed angle: {cells_coarse} -> {angle_dense}");
    }

    #[test]
    fn one_pass_sums_give_the_two_pass_covariance() {
        // Neighbourhoods as the fit sees them: offsets from a centre point of a noisy plane patch
        // up to 30 cm wide (5 mm noise), some off the plane (a fold), at any orientation.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..500 {
            let n = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                .normalize();
            let u = n.cross(&Vector3::new(0.3, 1.0, -0.2)).normalize();
            let v = n.cross(&u);
            let half_m = rng.random_range(0.01..0.15);
            let count = rng.random_range(6..82);
            let fold = trial % 5 == 0;
            let offsets: Vec<[f64; 3]> = (0..count)
                .map(|_| {
                    let (a, b): (f64, f64) = (rng.random_range(-half_m..half_m), rng.random_range(-half_m..half_m));
                    let h = rng.random_range(-0.005..0.005) + if fold && a > 0.0 { a } else { 0.0 };
                    let p = u * a + v * b + n * h;
                    [p.x, p.y, p.z]
                })
                .collect();
            let mut sums = Moments::default();
            offsets.iter().for_each(|d| sums.add(*d));
            let (one, two) = (sums.covariance(), two_pass_covariance(&offsets));
            let scale = two.norm();
            assert!((one - two).norm() <= 1e-12 * scale.max(1e-12), "trial {trial}: {one} vs {two}");
            let (va, na) = smallest_eigen(&one).unwrap();
            let (vb, nb) = smallest_eigen(&two).unwrap();
            assert!(na.dot(&nb).abs() > 1.0 - 1e-9, "trial {trial}: {na} vs {nb}");
            assert!((va[0] - vb[0]).abs() <= 1e-12 * vb[2], "trial {trial}: {va:?} vs {vb:?}");
            assert_eq!(plane_of(&one, 0.2).is_some(), plane_of(&two, 0.2).is_some(), "trial {trial}");
        }
    }

    #[test]
    fn long_window_sides_are_sampled_evenly_with_both_ends() {
        assert_eq!(sampled_offsets(2, 9), vec![-2, -1, 0, 1, 2]);
        assert_eq!(sampled_offsets(4, 9), (-4..=4).collect::<Vec<_>>());
        assert_eq!(sampled_offsets(8, 9), vec![-8, -6, -4, -2, 0, 2, 4, 6, 8]);
        assert_eq!(sampled_offsets(5, 9), vec![-5, -4, -3, -1, 0, 1, 3, 4, 5]);
        assert_eq!(sampled_offsets(15, 3), vec![-15, 0, 15]);
        // Sampled or whole, a window of the same angle fits the same wall.
        let g = wall_panorama(192, 0.05, 5);
        let win = ScanWindow::for_angle(&g, 10.0 * std::f64::consts::PI / 192.0).unwrap().unwrap();
        let whole = NormalsConfig { max_samples_per_side: MAX_WINDOW, ..Default::default() };
        let a = good_fraction(&g, &bake_scan_normals_in(&g, &whole, &win).unwrap());
        let b = good_fraction(&g, &bake_scan_normals_in(&g, &NormalsConfig::default(), &win).unwrap());
        assert!(a > 0.95 && b > 0.95, "whole {a}, sampled {b}");
        assert!(NormalsConfig { max_samples_per_side: 4, ..Default::default() }.validate().is_err());
    }

    #[test]
    fn a_square_window_is_the_fixed_one_and_bad_windows_are_refused() {
        let g = wall_panorama(32, 0.002, 4);
        let cfg = NormalsConfig { window_size: 7, ..Default::default() };
        let a = bake_scan_normals(&g, &cfg).unwrap();
        let b = bake_scan_normals_in(&g, &NormalsConfig::default(), &ScanWindow::square(7, 32)).unwrap();
        assert_eq!(
            a.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        let bad = [ScanWindow::square(4, 32), ScanWindow::square(5, 31), ScanWindow { rows: 5, cols: vec![6; 32] }];
        for w in bad {
            assert!(bake_scan_normals_in(&g, &cfg, &w).is_err(), "{w:?}");
        }
    }

    #[test]
    fn edge_point_rejected_or_kept_as_configured() {
        // A 90° fold along x = 0: z = 3 + |x|. Its neighbourhood spans two planes.
        let spacing = 0.02f32;
        let g = grid(11, 11, |x, y| {
            let px = (x as f32 - 5.0) * spacing;
            [px, (y as f32 - 5.0) * spacing, 3.0 + px.abs()]
        });
        let strict = NormalsConfig { wrap_columns: false, reject_discontinuities: false, ..Default::default() };
        let out = bake_scan_normals(&g, &strict).unwrap();
        assert!(out.pixel(5, 5)[0].is_nan(), "fold point must be rejected");
        // Far from the fold the plane is clean: z = 3 + x has normal ∝ (1, 0, −1) towards the origin.
        assert!(angle_deg(out.pixel(9, 5), &Vector3::new(1.0, 0.0, -1.0)) < MAX_NORMAL_ERR_DEG);
        let lenient = NormalsConfig { max_planarity_ratio: 1.0, ..strict };
        let out = bake_scan_normals(&g, &lenient).unwrap();
        let c = out.pixel(5, 5);
        // The symmetric fold averages to the bisector −z.
        assert!(angle_deg(c, &-Vector3::z()) < MAX_NORMAL_ERR_DEG, "{c:?}");
    }

    #[test]
    fn too_few_neighbours_and_discontinuities() {
        // Only a 2×2 patch valid: 4 points < min_neighbors = 6.
        let g = grid(8, 8, |x, y| if x < 2 && y < 2 { [x as f32 * 0.01, y as f32 * 0.01, 2.0] } else { [f32::NAN; 3] });
        let cfg = NormalsConfig { wrap_columns: false, ..Default::default() };
        let out = bake_scan_normals(&g, &cfg).unwrap();
        assert!(out.data.iter().all(|v| v.is_nan()));
        // A step: left half at z = 2, right half at z = 5. With rejection the columns next to the
        // step keep a clean normal (-z); without it they mix both sides.
        let step = grid(12, 12, |x, y| [x as f32 * 0.01, y as f32 * 0.01, if x < 6 { 2.0 } else { 5.0 }]);
        let with = bake_scan_normals(&step, &cfg).unwrap();
        assert!(angle_deg(with.pixel(5, 6), &-Vector3::z()) < MAX_NORMAL_ERR_DEG);
        let without =
            bake_scan_normals(&step, &NormalsConfig { reject_discontinuities: false, ..cfg.clone() }).unwrap();
        let p = without.pixel(5, 6);
        assert!(p[0].is_nan() || angle_deg(p, &-Vector3::z()) > MAX_NORMAL_ERR_DEG);
    }

    #[test]
    fn columns_wrap_around_the_panorama() {
        // Points valid only in columns 0 and w−1 (2 columns × 5 rows = 10 points ≥ 6): only with
        // wrapping do they see each other.
        let w = 10;
        let g = grid(w, 5, |x, y| {
            if x == 0 || x == w - 1 {
                let px = if x == 0 { 0.01 } else { -0.01 };
                [px, y as f32 * 0.01, 2.0]
            } else {
                [f32::NAN; 3]
            }
        });
        let cfg = NormalsConfig { min_neighbors: 8, ..Default::default() };
        let wrapped = bake_scan_normals(&g, &cfg).unwrap();
        assert!(angle_deg(wrapped.pixel(0, 2), &-Vector3::z()) < MAX_NORMAL_ERR_DEG);
        let flat = bake_scan_normals(&g, &NormalsConfig { wrap_columns: false, ..cfg }).unwrap();
        assert!(flat.pixel(0, 2)[0].is_nan());
    }

    #[test]
    fn image_normals_are_in_the_camera_frame() {
        // Wall z = 3 in the scan frame; a camera rotated by 90° about y sees it along its x axis.
        let g = grid(9, 9, |x, y| [x as f32 * 0.02, y as f32 * 0.02, 3.0]);
        let camera_from_scan = Iso3::rotation(Vector3::new(0.0, std::f64::consts::FRAC_PI_2, 0.0));
        let out = bake_image_normals(&g, &camera_from_scan, &NormalsConfig::default()).unwrap();
        let expected = -(camera_from_scan.rotation * Vector3::z());
        assert!(angle_deg(out.pixel(4, 4), &expected) < MAX_NORMAL_ERR_DEG);
    }

    #[test]
    fn bad_config_and_shape_are_errors() {
        let g = Grid::filled(4, 4, 3, 0.0f32);
        assert!(bake_scan_normals(&g, &NormalsConfig { window_size: 4, ..Default::default() }).is_err());
        assert!(bake_scan_normals(&Grid::filled(4, 4, 2, 0.0f32), &NormalsConfig::default()).is_err());
    }

    #[test]
    fn same_on_one_and_two_threads() {
        let g = crate::synthetic::box_room_scan(&crate::synthetic::BoxRoom::default(), 60, 120);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| bake_scan_normals(&g, &NormalsConfig::default()).unwrap())
        };
        let (a, b) = (run(1), run(2));
        assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a.data.iter().filter(|v| v.is_finite()).count() > a.data.len() / 2);
    }
}
