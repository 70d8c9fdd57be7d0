//! Times normal baking and the image-scan graph on in-memory scans of the `inloc` preset's size
//! (2048×4096 panoramas, 1024×768 cut-outs at 60° hfov, 12 yaws × 3 pitches per scan, 10 nearest
//! scans per cut-out) and extrapolates to the preset's scan and database-image counts.
//! `cargo run --release -p rp-geom --example inloc_timing [-- SCANS]` (default 76 scans: 10 rooms per
//! floor × 2 floors × 3 scans + about 8 corridor scans per floor).

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_rgb, box_room_scan, hit_box};
use rp_geom::{
    DbView, NormalsConfig, PreparedScan, RenderConfig, ScanGraphConfig, bake_image_normals, bake_scan_normals,
    db_depth_map, scan_overlap,
};
use std::hint::black_box;
use std::time::Instant;

const ROWS: usize = 2048;
const COLS: usize = 4096;
const DB_W: usize = 1024;
const DB_H: usize = 768;
const YAWS: usize = 12;
const PITCHES_DEG: [f64; 3] = [-30.0, 0.0, 30.0];
const REPEATS: usize = 3;
/// The preset's range noise, metres.
const RANGE_NOISE_M: f64 = 0.005;

/// Deterministic noise in [−1, 1).
fn noise(i: u64) -> f64 {
    let mut x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Range noise along the rays of a scan-frame point grid.
fn add_range_noise(xyz: &mut Grid<f32>, seed: u64) {
    for (i, p) in xyz.data.chunks_exact_mut(3).enumerate() {
        let range = p.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
        let s = 1.0 + RANGE_NOISE_M * noise(seed ^ (i as u64) << 8) / range;
        p.iter_mut().for_each(|v| *v = (*v as f64 * s) as f32);
    }
}

/// CPU time of this process so far (user + system), seconds; 0 where /proc is missing.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')').map_or("", |r| r.1);
    let f: Vec<f64> = rest.split_whitespace().skip(11).take(2).filter_map(|v| v.parse().ok()).collect();
    f.iter().sum::<f64>() / 100.0
}

/// Least wall time and least CPU time (all threads) of `REPEATS` runs, seconds. On a shared
/// machine the CPU time is the steadier figure; divided by the core count it is the wall time on
/// an idle machine.
fn min_s<T>(mut f: impl FnMut() -> T) -> (f64, f64) {
    (0..REPEATS)
        .map(|_| {
            let (t, c) = (Instant::now(), cpu_s());
            black_box(f());
            (t.elapsed().as_secs_f64(), cpu_s() - c)
        })
        .fold((f64::INFINITY, f64::INFINITY), |a, b| (a.0.min(b.0), a.1.min(b.1)))
}

/// A 5.5 m × 5 m × 2.9 m room with the scanner at `scanner` (room frame = world frame shifted by
/// `offset`).
fn room(scanner: [f64; 2]) -> BoxRoom {
    BoxRoom { min: [0.0, 0.0, 0.0], max: [5.5, 5.0, 2.9], scanner: [scanner[0], scanner[1], 1.55] }
}

/// The cut-out camera at `yaw`, `pitch` from the scanner, and its scan-frame xyz (ray cast).
fn cutout(r: &BoxRoom, world_from_room: &Iso3, yaw: f64, pitch: f64) -> (Iso3, Intrinsics, Grid<f32>) {
    let k = Intrinsics::from_hfov(DB_W, DB_H, 60f64.to_radians());
    let eye_room = Point3::from(r.scanner);
    let dir = Vector3::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), pitch.sin());
    let camera_from_room = rp_core::pose::look_at(&eye_room, &(eye_room + dir), &-Vector3::z());
    let room_from_camera = camera_from_room.inverse();
    let mut xyz = Grid::filled(DB_W, DB_H, 3, f32::NAN);
    for (i, p) in xyz.data.chunks_exact_mut(3).enumerate() {
        let ray = k.ray((i % DB_W) as f64, (i / DB_W) as f64);
        let d = room_from_camera.rotation * ray.normalize();
        let (t, _) = hit_box(r, &[d.x, d.y, d.z]);
        for a in 0..3 {
            p[a] = (t * d[a]) as f32;
        }
    }
    add_range_noise(&mut xyz, (yaw * 1e3) as u64 ^ (pitch * 1e3) as u64);
    (camera_from_room * world_from_room.inverse(), k, xyz)
}

fn main() {
    let scans: usize = std::env::args().nth(1).map_or(76, |a| a.parse().expect("a scan count"));
    let db_images = scans * YAWS * PITCHES_DEG.len();
    let threads = rayon::current_num_threads();
    println!(
        "threads: {threads}; extrapolating to {scans} scans of {ROWS}x{COLS}, {db_images} cut-outs of {DB_W}x{DB_H}"
    );
    let ncfg = NormalsConfig::default();
    let rcfg = RenderConfig::default();
    let gcfg = ScanGraphConfig::default();

    // Three scanner positions in a room; 10 scans: the room's own three and its neighbours' (the
    // same rooms shifted along a corridor and across it).
    let slots = [[1.5, 1.5], [4.0, 2.5], [2.5, 3.8]];
    let rooms: Vec<BoxRoom> = slots.iter().map(|s| room(*s)).collect();
    let t = Instant::now();
    let xyz: Vec<Grid<f32>> = rooms
        .par_iter()
        .enumerate()
        .map(|(i, r)| {
            let mut g = box_room_scan(r, ROWS, COLS);
            add_range_noise(&mut g, i as u64);
            g
        })
        .collect();
    let gen_s = t.elapsed().as_secs_f64();
    println!("(scan generation {gen_s:.1} s for 3)");
    let normals_s = min_s(|| bake_scan_normals(&xyz[0], &ncfg).unwrap());
    report("bake_scan_normals per scan", normals_s);
    // The cut-outs of scan 0.
    let views: Vec<(Iso3, Intrinsics, Grid<f32>)> = (0..YAWS)
        .flat_map(|y| PITCHES_DEG.iter().map(move |p| (y, *p)))
        .collect::<Vec<_>>()
        .par_iter()
        .map(|&(y, p)| {
            cutout(&rooms[0], &Iso3::identity(), y as f64 * std::f64::consts::TAU / YAWS as f64, p.to_radians())
        })
        .collect();
    let scan0_from_world = Iso3::translation(-rooms[0].scanner[0], -rooms[0].scanner[1], -1.55);
    let db_normals_s = min_s(|| {
        views
            .par_iter()
            .map(|(c, _, xyz)| bake_image_normals(xyz, &(c * scan0_from_world.inverse()), &ncfg).unwrap())
            .count()
    });
    let db_normals_s = per(db_normals_s, views.len());
    report("bake_image_normals per cut-out", db_normals_s);
    let normals_total = (scans as f64 * normals_s.0 + db_images as f64 * db_normals_s.0) / 60.0;
    let normals_idle = (scans as f64 * normals_s.1 + db_images as f64 * db_normals_s.1) / 60.0 / threads as f64;
    println!(
        "extrapolated normals stage ({scans} scans + {db_images} cut-outs, no I/O): {normals_total:.1} min at this \
         load, {normals_idle:.1} min from CPU time on {threads} idle cores"
    );
    if std::env::var("RP_ONLY").is_ok_and(|v| v == "normals") {
        return;
    }
    let normals: Vec<Grid<f32>> = rooms.iter().map(|r| box_room_normals(r, ROWS, COLS)).collect();
    let offsets = [[0.0, 0.0], [5.6, 0.0], [-5.6, 0.0], [11.2, 0.0], [0.0, 7.5], [5.6, 7.5], [-5.6, 7.5], [11.2, 7.5]];
    let mut placed: Vec<(usize, Iso3)> = (0..3).map(|s| (s, Iso3::identity())).collect();
    for (i, o) in offsets.iter().enumerate().skip(1) {
        placed.push((i % 3, Iso3::translation(o[0], o[1], 0.0)));
    }
    placed.truncate(gcfg.nearest_scans);
    let rgb: Vec<Grid<u8>> = rooms.iter().zip(&xyz).map(|(r, x)| box_room_rgb(r, x)).collect();
    let prepare = |(s, world_from_room): &(usize, Iso3)| {
        let world_from_scan = world_from_room * Iso3::translation(rooms[*s].scanner[0], rooms[*s].scanner[1], 1.55);
        PreparedScan::new(&xyz[*s], &rgb[*s], &normals[*s], None, &world_from_scan, &rcfg).unwrap()
    };
    let prep_s = min_s(|| prepare(&placed[0]));
    report("PreparedScan::new per scan (1 thread)", prep_s);
    let prepared: Vec<PreparedScan> = placed.par_iter().map(prepare).collect();

    let graph_s = min_s(|| {
        views
            .par_iter()
            .map(|(c, k, xyz)| {
                let depth = db_depth_map(xyz, &(c * scan0_from_world.inverse())).unwrap();
                let view = DbView { intrinsics: *k, camera_from_world: *c, depth: &depth };
                prepared.iter().map(|s| scan_overlap(&view, s, &gcfg).unwrap()).sum::<f64>()
            })
            .sum::<f64>()
    });
    let graph_s = per(graph_s, views.len());
    report(&format!("scan graph per cut-out ({} overlaps)", prepared.len()), graph_s);
    let graph_total = (scans as f64 * prep_s.0 / threads as f64 + db_images as f64 * graph_s.0) / 60.0;
    let graph_idle = (scans as f64 * prep_s.1 + db_images as f64 * graph_s.1) / 60.0 / threads as f64;
    println!(
        "extrapolated scan graph ({scans} scan preparations + {db_images} cut-outs, no I/O): {graph_total:.1} min at \
         this load, {graph_idle:.1} min from CPU time on {threads} idle cores"
    );
}

/// `(wall, cpu)` per item of `n`.
fn per((wall, cpu): (f64, f64), n: usize) -> (f64, f64) {
    (wall / n as f64, cpu / n as f64)
}

fn report(what: &str, (wall, cpu): (f64, f64)) {
    println!("{what}: {:.1} ms wall, {:.1} ms CPU", wall * 1e3, cpu * 1e3);
}
