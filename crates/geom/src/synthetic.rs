//! Synthetic panoramic scans of box rooms with known geometry, for tests and benchmarks.

use rp_core::Grid;
use std::f64::consts::{PI, TAU};

/// An axis-aligned box room seen by a scanner inside it; coordinates in the room (world) frame,
/// metres. The scan frame is the room frame translated to the scanner.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxRoom {
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub scanner: [f64; 3],
}

impl Default for BoxRoom {
    fn default() -> Self {
        BoxRoom { min: [0.0, 0.0, 0.0], max: [6.0, 4.0, 3.0], scanner: [2.5, 1.8, 1.5] }
    }
}

/// Unit direction of equirectangular cell `(row, col)` of a `rows × cols` panorama: row 0 looks
/// up (elevation just below +90°), columns sweep the azimuth from +x towards +y.
pub fn panorama_ray(row: usize, col: usize, rows: usize, cols: usize) -> [f64; 3] {
    let elevation = PI / 2.0 - (row as f64 + 0.5) * PI / rows as f64;
    let azimuth = TAU * col as f64 / cols as f64;
    [elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin()]
}

/// Distance along `dir` from the scanner to the room's boundary, and the axis of the face hit.
pub fn hit_box(room: &BoxRoom, dir: &[f64; 3]) -> (f64, usize) {
    let mut best = (f64::INFINITY, 0);
    for (k, &d) in dir.iter().enumerate() {
        if d == 0.0 {
            continue;
        }
        let bound = if d > 0.0 { room.max[k] } else { room.min[k] };
        let t = (bound - room.scanner[k]) / d;
        if t < best.0 {
            best = (t, k);
        }
    }
    best
}

/// `rows × cols × 3` points of the room in the scan frame, in scanner order.
pub fn box_room_scan(room: &BoxRoom, rows: usize, cols: usize) -> Grid<f32> {
    let mut g = Grid::filled(cols, rows, 3, f32::NAN);
    for (i, p) in g.data.chunks_exact_mut(3).enumerate() {
        let d = panorama_ray(i / cols, i % cols, rows, cols);
        let (t, _) = hit_box(room, &d);
        for k in 0..3 {
            p[k] = (t * d[k]) as f32;
        }
    }
    g
}

/// Exact normals of [`box_room_scan`]: each face's inward normal (towards the scanner).
pub fn box_room_normals(room: &BoxRoom, rows: usize, cols: usize) -> Grid<f32> {
    let mut g = Grid::filled(cols, rows, 3, 0.0f32);
    for (i, n) in g.data.chunks_exact_mut(3).enumerate() {
        let d = panorama_ray(i / cols, i % cols, rows, cols);
        let (_, k) = hit_box(room, &d);
        n[k] = if d[k] > 0.0 { -1.0 } else { 1.0 };
    }
    g
}

/// A colour per face with a 0.5 m checkerboard, so renders have texture.
pub fn box_room_rgb(room: &BoxRoom, xyz: &Grid<f32>) -> Grid<u8> {
    const CHECKER_M: f64 = 0.5;
    let mut g = Grid::filled(xyz.width, xyz.height, 3, 0u8);
    for (p, c) in xyz.data.chunks_exact(3).zip(g.data.chunks_exact_mut(3)) {
        let w = [p[0] as f64 + room.scanner[0], p[1] as f64 + room.scanner[1], p[2] as f64 + room.scanner[2]];
        let cell = w.iter().map(|v| (v / CHECKER_M).floor() as i64).sum::<i64>();
        let shade = if cell.rem_euclid(2) == 0 { 200 } else { 90 };
        c.copy_from_slice(&[shade, (w[2] * 60.0) as u8, (w[0] * 30.0) as u8]);
    }
    g
}

/// The room of the render benchmarks: 10 × 8 × 3 m, the scanner near its middle.
pub fn bench_room() -> BoxRoom {
    BoxRoom { min: [0.0, 0.0, 0.0], max: [10.0, 8.0, 3.0], scanner: [4.0, 3.5, 1.5] }
}

/// An equirectangular `rows × 2·rows` grid with about `points` cells.
pub fn equirect_shape(points: usize) -> (usize, usize) {
    let rows = ((points / 2) as f64).sqrt().round() as usize;
    (rows, 2 * rows)
}

/// [`bench_room`] scanned on an [`equirect_shape`] grid of about `points` cells, grey, with its
/// world frame shifted by `offset` (x, y metres), prepared for rendering.
pub fn bench_scan(
    points: usize,
    cfg: &crate::RenderConfig,
    offset: [f64; 2],
) -> Result<crate::PreparedScan, crate::GeomError> {
    bench_scan_on(points, cfg, offset, false)
}

/// [`bench_scan`] with its points moved onto the range-image points of its grid
/// ([`to_range_grid`]), so a preparation for the `f64` projection keeps them as ranges.
pub fn bench_range_scan(
    points: usize,
    cfg: &crate::RenderConfig,
    offset: [f64; 2],
) -> Result<crate::PreparedScan, crate::GeomError> {
    bench_scan_on(points, cfg, offset, true)
}

fn bench_scan_on(
    points: usize,
    cfg: &crate::RenderConfig,
    offset: [f64; 2],
    range_grid: bool,
) -> Result<crate::PreparedScan, crate::GeomError> {
    let (rows, cols) = equirect_shape(points);
    let r = bench_room();
    let mut xyz = box_room_scan(&r, rows, cols);
    if range_grid {
        to_range_grid(&mut xyz);
    }
    let normals = box_room_normals(&r, rows, cols);
    let rgb = Grid::filled(cols, rows, 3, 128u8);
    let world_from_scan = rp_core::Iso3::translation(r.scanner[0] + offset[0], r.scanner[1] + offset[1], r.scanner[2]);
    crate::PreparedScan::new(&xyz, &rgb, &normals, None, &world_from_scan, cfg)
}

/// Moves every valid point of a panoramic `rows × cols × 3` grid to its cell's range-image point
/// ([`rp_core::RangeGrid::point`]) at its range rounded to millimetres (at least 1): what a scan
/// stored as a 16-bit millimetre range image reads back as.
pub fn to_range_grid(xyz: &mut Grid<f32>) {
    let (rows, cols) = (xyz.height, xyz.width);
    let grid = rp_core::RangeGrid::new(rows, cols);
    for (i, p) in xyz.data.chunks_exact_mut(3).enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let len = p.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt();
        let mm = (len * 1000.0).round().clamp(1.0, u16::MAX as f64) as u16;
        p.copy_from_slice(&grid.point(i / cols, i % cols, mm));
    }
}

/// `n` candidate poses near [`bench_room`]'s scanner, each looking roughly horizontally at a wall.
pub fn bench_candidates(n: usize) -> Vec<rp_core::Iso3> {
    use nalgebra::{Point3, Vector3};
    (0..n)
        .map(|i| {
            let yaw = i as f64 * TAU / n as f64 + 0.3;
            let eye = Point3::new(4.3 + 0.2 * (i % 3) as f64, 3.2 + 0.1 * (i % 2) as f64, 1.4);
            let target = eye + Vector3::new(yaw.cos(), yaw.sin(), -0.1);
            rp_core::pose::look_at(&eye, &target, &-Vector3::z())
        })
        .collect()
}
