//! Normal baking: per-point surface normals by a least-squares plane fit over the k×k grid
//! neighbourhood of each point, for panoramic scans (scan frame) and database images (camera frame).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Iso3};
use serde::{Deserialize, Serialize};

use crate::{GeomError, check_pose, xyz_channels};

/// Eigenvalue spread below which the neighbourhood counts as a line or a point: the second smallest
/// eigenvalue must exceed this fraction of the largest, or the plane is undetermined.
pub const MIN_LINE_SPREAD_RATIO: f64 = 1e-8;

/// How normals are fitted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormalsConfig {
    /// Side of the square grid neighbourhood (odd, ≥ 3); the paper uses 5×5.
    pub window_size: usize,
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

/// Per-point normals of a panoramic scan in the scan frame, oriented towards the scanner (the scan
/// frame origin). `xyz` is `rows × cols × 3` in scanner order, NaN where there is no point; the
/// result has the same shape, NaN where no normal could be fitted.
pub fn bake_scan_normals(xyz: &Grid<f32>, cfg: &NormalsConfig) -> Result<Grid<f32>, GeomError> {
    cfg.validate()?;
    xyz_channels(xyz, "scan xyz")?;
    Ok(bake(xyz, cfg, cfg.wrap_columns))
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
    Ok(bake(&in_camera, cfg, false))
}

/// The fit for every point, rows in parallel; each output value depends only on its neighbourhood,
/// so the result is the same on any number of threads.
fn bake(xyz: &Grid<f32>, cfg: &NormalsConfig, wrap: bool) -> Grid<f32> {
    let (w, h) = (xyz.width, xyz.height);
    let mut out = Grid::filled(w, h, 3, f32::NAN);
    if w == 0 || h == 0 {
        return out;
    }
    let half = cfg.window_size / 2;
    out.data.par_chunks_mut(w * 3 * ROWS_PER_TASK).enumerate().for_each(|(task, out_rows)| {
        let mut neighbours: Vec<[f64; 3]> = Vec::with_capacity(cfg.window_size * cfg.window_size);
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
            for col in 0..w {
                if let Some(n) = fit_at(xyz, &band, row, col, cfg, wrap, &mut neighbours) {
                    out_row[col * 3..col * 3 + 3].copy_from_slice(&n);
                }
            }
        }
    });
    out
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

/// Plane fit at one grid cell; `None` where the normal is undetermined.
fn fit_at(
    xyz: &Grid<f32>,
    band: &Band,
    row: usize,
    col: usize,
    cfg: &NormalsConfig,
    wrap: bool,
    neighbours: &mut Vec<[f64; 3]>,
) -> Option<[f32; 3]> {
    let centre = point(xyz, col, row)?;
    let (w, h) = (xyz.width as isize, xyz.height as isize);
    let half = (cfg.window_size / 2) as isize;
    let range = (centre[0] * centre[0] + centre[1] * centre[1] + centre[2] * centre[2]).sqrt();
    let max_dist = cfg.max_neighbor_distance_m + cfg.max_neighbor_distance_rel * range;
    let max_dist2 = max_dist * max_dist;
    neighbours.clear();
    let (col_i, half_u) = (col as isize, half as usize);
    if col_i >= half && col_i + half < w {
        // Away from the side edges no column wraps or leaves the grid: the same neighbours in the
        // same order as the general loop below, with plain indexing.
        let ws = 2 * half_u + 1;
        for r in row.saturating_sub(half_u)..=(row + half_u).min(h as usize - 1) {
            let first = (r - band.first_row) * band.width + col - half_u;
            for p in &band.points[first..first + ws] {
                if p[0].is_nan() {
                    continue;
                }
                let d = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
                if cfg.reject_discontinuities && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > max_dist2 {
                    continue;
                }
                neighbours.push(d);
            }
        }
        return oriented_normal(neighbours, &centre, cfg);
    }
    for dr in -half..=half {
        let r = row as isize + dr;
        if r < 0 || r >= h {
            continue;
        }
        for dc in -half..=half {
            let mut c = col as isize + dc;
            if wrap {
                c = c.rem_euclid(w);
                // A window wider than the grid would visit a column twice.
                if dc != 0 && c == col as isize {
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
            neighbours.push(d);
        }
    }
    oriented_normal(neighbours, &centre, cfg)
}

/// The plane normal of a gathered neighbourhood, oriented towards the sensor at the origin.
#[inline]
fn oriented_normal(neighbours: &[[f64; 3]], centre: &[f64; 3], cfg: &NormalsConfig) -> Option<[f32; 3]> {
    if neighbours.len() < cfg.min_neighbors {
        return None;
    }
    let n = plane_normal(neighbours, cfg.max_planarity_ratio)?;
    // Orient towards the sensor at the origin: n · (0 − p) > 0.
    let facing = -(n.x * centre[0] + n.y * centre[1] + n.z * centre[2]);
    let s = if facing < 0.0 { -1.0 } else { 1.0 };
    Some([(s * n.x) as f32, (s * n.y) as f32, (s * n.z) as f32])
}

/// Unit normal of the least-squares plane through `offsets` (points relative to the centre), or
/// `None` if the points are not planar enough or do not span a plane.
pub(crate) fn plane_normal(offsets: &[[f64; 3]], max_planarity_ratio: f64) -> Option<Vector3<f64>> {
    let n = offsets.len() as f64;
    let mut mean = [0.0f64; 3];
    for d in offsets {
        for k in 0..3 {
            mean[k] += d[k];
        }
    }
    for m in &mut mean {
        *m /= n;
    }
    // The six distinct sums of the outer products v·vᵀ (each entry v_i·v_j, summed in order).
    let mut c = [0.0f64; 6];
    for d in offsets {
        let v = [d[0] - mean[0], d[1] - mean[1], d[2] - mean[2]];
        c[0] += v[0] * v[0];
        c[1] += v[0] * v[1];
        c[2] += v[0] * v[2];
        c[3] += v[1] * v[1];
        c[4] += v[1] * v[2];
        c[5] += v[2] * v[2];
    }
    let c = c.map(|x| x / n);
    let cov = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
    let (values, vector) = smallest_eigen(&cov)?;
    let [l0, l1, l2] = values;
    if l2.is_nan() || l2 <= 0.0 || l1 <= MIN_LINE_SPREAD_RATIO * l2 {
        return None;
    }
    if l0.max(0.0) > max_planarity_ratio * l1 {
        return None;
    }
    Some(vector)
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
