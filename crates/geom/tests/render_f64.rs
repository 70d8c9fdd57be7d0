//! The f64 projection against a straightforward double-precision renderer written from the
//! reference rules: world point from the scan-frame f32 coordinates, homogeneous pixel through the
//! multiplied-out camera matrix `K·[R t]` (continuous pixel coordinates, centre at `cx + ½`),
//! kept for depth > 0 and `0 ≤ u < W`, `0 ≤ v < H`, pixel `(⌊v⌋, ⌊u⌋)`, nearest wins and on equal
//! depth the later point.

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::{BackfaceCulling, OcclusionTest, PreparedScan, Projection, RenderConfig, render};

fn f64_cfg(block: usize) -> RenderConfig {
    RenderConfig {
        block_size_cells: block,
        projection: Projection::F64,
        backface_culling: BackfaceCulling::Never,
        occlusion: OcclusionTest::Never,
        ..Default::default()
    }
}

fn rows(iso: &Iso3) -> [[f64; 4]; 3] {
    let m = iso.to_homogeneous();
    let mut out = [[0.0; 4]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, e) in row.iter_mut().enumerate() {
            *e = m[(i, j)];
        }
    }
    out
}

/// `m · [p; 1]`, each row summed left to right.
fn apply(m: &[[f64; 4]; 3], p: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (o, row) in out.iter_mut().zip(m) {
        let mut s = 0.0;
        for (a, b) in row.iter().zip(p) {
            s += a * b;
        }
        *o = s + row[3];
    }
    out
}

/// Winner per pixel (index into `order`) and its depth, visiting the points in `order`.
fn reference(
    xyz: &[[f32; 3]],
    order: &[usize],
    world_from_scan: &Iso3,
    camera_from_world: &Iso3,
    k: &Intrinsics,
) -> (Vec<Option<usize>>, Vec<f64>) {
    let a = rows(world_from_scan);
    let rt = rows(camera_from_world);
    let kk = [[k.fx, 0.0, k.cx + 0.5], [0.0, k.fy, k.cy + 0.5], [0.0, 0.0, 1.0]];
    // P = K·[R t], entry by entry, zero terms left out (they add exact zeros).
    let mut p = [[0.0; 4]; 3];
    for i in 0..3 {
        for j in 0..4 {
            let mut s = 0.0;
            let mut first = true;
            for (l, row) in rt.iter().enumerate() {
                if kk[i][l] != 0.0 {
                    s = if first { kk[i][l] * row[j] } else { s + kk[i][l] * row[j] };
                    first = false;
                }
            }
            p[i][j] = s;
        }
    }
    let mut best = vec![f64::INFINITY; k.width * k.height];
    let mut win = vec![None; k.width * k.height];
    for &i in order {
        let q = xyz[i].map(f64::from);
        let w = apply(&a, q);
        let h = apply(&p, w);
        if h[2] <= 0.0 {
            continue;
        }
        let (u, v) = (h[0] / h[2], h[1] / h[2]);
        if !(u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64) {
            continue;
        }
        let pix = v.floor() as usize * k.width + u.floor() as usize;
        if h[2] <= best[pix] {
            best[pix] = h[2];
            win[pix] = Some(i);
        }
    }
    (win, best)
}

/// Grid indices in the prepared scan's storage order: blocks row by row, points row by row inside.
fn block_major(rows: usize, cols: usize, block: usize) -> Vec<usize> {
    let mut out = Vec::new();
    for r0 in (0..rows).step_by(block) {
        for c0 in (0..cols).step_by(block) {
            for r in r0..(r0 + block).min(rows) {
                for c in c0..(c0 + block).min(cols) {
                    out.push(r * cols + c);
                }
            }
        }
    }
    out
}

fn colour(i: usize) -> [u8; 3] {
    [(i & 255) as u8, ((i >> 8) & 255) as u8, ((i >> 16) & 255) as u8]
}

/// Renders a `rows × cols` scan of `xyz` in f64 mode and checks every pixel against the reference.
fn check(
    xyz: &[[f32; 3]],
    rows_n: usize,
    world_from_scan: &Iso3,
    camera_from_world: &Iso3,
    k: &Intrinsics,
    block: usize,
) {
    let cols = xyz.len() / rows_n;
    let grid = Grid::from_vec(cols, rows_n, 3, xyz.iter().flatten().copied().collect()).unwrap();
    let rgb = Grid::from_vec(cols, rows_n, 3, (0..xyz.len()).flat_map(colour).collect()).unwrap();
    let normals = Grid::filled(cols, rows_n, 3, f32::NAN);
    let cfg = f64_cfg(block);
    let scan = PreparedScan::new(&grid, &rgb, &normals, None, world_from_scan, &cfg).unwrap();
    let r = render(&[&scan], camera_from_world, k, &cfg).unwrap();
    let (win, best) = reference(xyz, &block_major(rows_n, cols, block), world_from_scan, camera_from_world, k);
    let mut valid = 0;
    for (pix, w) in win.iter().enumerate() {
        let (u, v) = (pix % k.width, pix / k.width);
        assert_eq!(r.valid.at(u, v, 0), w.is_some(), "pixel ({u}, {v})");
        if let Some(i) = w {
            valid += 1;
            assert_eq!(r.rgb.pixel(u, v), &colour(*i), "pixel ({u}, {v})");
            assert_eq!(r.depth.at(u, v, 0), best[pix] as f32, "pixel ({u}, {v})");
        }
    }
    assert!(valid > 0);
}

#[test]
fn random_scenes_match_the_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for case in 0..40 {
        let k = if case % 2 == 0 {
            Intrinsics::iphone7(120, 90)
        } else {
            Intrinsics { width: 64, height: 48, fx: 50.0, fy: 47.5, cx: 31.5, cy: 23.5 }
        };
        let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let world_from_scan = Iso3::from_parts(
            Vector3::new(rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0), rng.random_range(-5.0..5.0))
                .into(),
            UnitQuaternion::from_scaled_axis(axis * 2.0),
        );
        let axis = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let camera_from_world = Iso3::from_parts(
            Vector3::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)).into(),
            UnitQuaternion::from_scaled_axis(axis * 2.0),
        );
        let scan_from_camera = (camera_from_world * world_from_scan).inverse();
        let (rows_n, cols) = (40, 60);
        let mut xyz = Vec::with_capacity(rows_n * cols);
        for i in 0..rows_n * cols {
            // Points in the camera frame over a little more than the image, some behind; every
            // tenth a copy of an earlier one (equal depths in one pixel).
            if i % 10 == 9 {
                let j = rng.random_range(0..i);
                xyz.push(xyz[j]);
                continue;
            }
            let z: f64 = rng.random_range(-0.5..8.0);
            let u = rng.random_range(-0.1..1.1) * k.width as f64 - 0.5;
            let v = rng.random_range(-0.1..1.1) * k.height as f64 - 0.5;
            let c = Vector3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
            let s = scan_from_camera * nalgebra::Point3::from(c);
            xyz.push([s.x as f32, s.y as f32, s.z as f32]);
        }
        for block in [1, 7, 32] {
            check(&xyz, rows_n, &world_from_scan, &camera_from_world, &k, block);
        }
    }
}

/// Points exactly on pixel borders and on the image's edges (exact in binary: f = 8, depths 1 and
/// 2, coordinates in eighths), equal depths in one pixel, identity poses.
#[test]
fn pixel_borders_edges_and_ties_follow_the_reference() {
    let k = Intrinsics::centered(8, 6, 8.0);
    let mut xyz = Vec::new();
    for z in [1.0f32, 2.0] {
        for a in -5..=5 {
            for b in -4..=4 {
                // u = 8·x/z + 4 lands on every integer from below 0 to above 8.
                xyz.push([a as f32 * z / 8.0, b as f32 * z / 8.0, z]);
            }
        }
    }
    // Duplicates (equal depths) after the originals, and a point at u = v = 0 exactly.
    let dups: Vec<[f32; 3]> = xyz.iter().step_by(3).copied().collect();
    xyz.extend(dups);
    xyz.push([-0.5, -0.375, 1.0]);
    while xyz.len() % 2 != 0 {
        xyz.push([f32::NAN; 3]);
    }
    let n = xyz.len();
    let finite: Vec<[f32; 3]> = xyz.to_vec();
    for block in [1, 5, 64] {
        check(&finite, 1, &Iso3::identity(), &Iso3::identity(), &k, block);
        check(&finite, 2, &Iso3::identity(), &Iso3::identity(), &k, block);
    }
    // u = 0 is in the image in f64 mode, out of it in f32 mode (0 < u + ½ there).
    let one = [[-0.5f32, -0.375, 1.0]];
    let g = Grid::from_vec(1, 1, 3, one.iter().flatten().copied().collect()).unwrap();
    let rgb = Grid::filled(1, 1, 3, 9u8);
    let normals = Grid::filled(1, 1, 3, f32::NAN);
    for (p, want) in [(Projection::F64, 1), (Projection::F32, 0)] {
        let cfg = RenderConfig { projection: p, ..Default::default() };
        let s = PreparedScan::new(&g, &rgb, &normals, None, &Iso3::identity(), &cfg).unwrap();
        assert_eq!(render(&[&s], &Iso3::identity(), &k, &cfg).unwrap().valid_pixels(), want, "{p:?}");
    }
    assert!(n > 0);
}

#[test]
fn f64_render_needs_scans_prepared_for_it() {
    let g = Grid::from_vec(1, 1, 3, vec![0.0f32, 0.0, 2.0]).unwrap();
    let (rgb, normals) = (Grid::filled(1, 1, 3, 0u8), Grid::filled(1, 1, 3, f32::NAN));
    let f32_cfg = RenderConfig { projection: Projection::F32, ..Default::default() };
    let s = PreparedScan::new(&g, &rgb, &normals, None, &Iso3::identity(), &f32_cfg).unwrap();
    let k = Intrinsics::centered(8, 6, 8.0);
    assert!(render(&[&s], &Iso3::identity(), &k, &f64_cfg(32)).is_err());
    assert_eq!(render(&[&s], &Iso3::identity(), &k, &f32_cfg).unwrap().valid_pixels(), 1);
}
