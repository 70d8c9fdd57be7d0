//! Min-of-N timings of the candidate renderer on the benchmark's synthetic box-room scans (1, 5
//! and 20 M points at 504×378): ms per candidate culled and unculled, single thread and all
//! threads, against a plain copy of the point bytes. Quicker and steadier than the criterion bench
//! on a loaded machine. `cargo run --release -p rp-geom --example render_timing [-- SIZES...]`.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_scan};
use rp_geom::{PreparedScan, RenderConfig, points_in_visible_blocks, render};
use std::hint::black_box;
use std::time::Instant;

const CANDIDATES: usize = 8;
const REPEATS: usize = 7;

fn room() -> BoxRoom {
    BoxRoom { min: [0.0, 0.0, 0.0], max: [10.0, 8.0, 3.0], scanner: [4.0, 3.5, 1.5] }
}

fn prepared(points: usize, cfg: &RenderConfig) -> PreparedScan {
    let rows = ((points / 2) as f64).sqrt().round() as usize;
    let cols = 2 * rows;
    let r = room();
    let xyz = box_room_scan(&r, rows, cols);
    let normals = box_room_normals(&r, rows, cols);
    let rgb = Grid::filled(cols, rows, 3, 128u8);
    let world_from_scan = Iso3::translation(r.scanner[0], r.scanner[1], r.scanner[2]);
    PreparedScan::new(&xyz, &rgb, &normals, None, &world_from_scan, cfg).unwrap()
}

fn candidates() -> Vec<Iso3> {
    (0..CANDIDATES)
        .map(|i| {
            let yaw = i as f64 * std::f64::consts::TAU / CANDIDATES as f64 + 0.3;
            let eye = Point3::new(4.3 + 0.2 * (i % 3) as f64, 3.2 + 0.1 * (i % 2) as f64, 1.4);
            let target = eye + Vector3::new(yaw.cos(), yaw.sin(), -0.1);
            rp_core::pose::look_at(&eye, &target, &-Vector3::z())
        })
        .collect()
}

/// Least wall time of `REPEATS` runs of `f`, milliseconds.
fn min_ms(mut f: impl FnMut()) -> f64 {
    f();
    (0..REPEATS)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let sizes: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("sizes in millions")).collect();
    let sizes = if sizes.is_empty() { vec![1, 5, 20] } else { sizes };
    let k = Intrinsics::iphone7(504, 378);
    let cfg = RenderConfig::default();
    let unculled = RenderConfig { block_size_cells: u16::MAX as usize, ..cfg.clone() };
    let poses = candidates();
    let threads = rayon::current_num_threads();
    println!("threads: {threads}");
    for mpts in sizes {
        let scan = prepared(mpts * 1_000_000, &cfg);
        let n = scan.len();
        if let Ok(what) = std::env::var("RP_PROFILE") {
            // Only single-thread renders of one kind (`culled` or `full`), 100 rounds, for a profiler.
            let (s, c) = if what == "full" { (prepared(mpts * 1_000_000, &unculled), &unculled) } else { (scan, &cfg) };
            for _ in 0..100 {
                for p in &poses {
                    black_box(render(&[&s], p, &k, c).unwrap());
                }
            }
            continue;
        }
        let touched: usize = poses.iter().map(|p| points_in_visible_blocks(&scan, p, &k, &cfg).unwrap()).sum();
        // The same bytes as the three coordinate arrays, in one buffer.
        let points: Vec<f32> = scan.coordinates_world().concat();
        let mut dst = vec![0f32; points.len()];
        let copy = min_ms(|| {
            dst.copy_from_slice(black_box(&points));
            black_box(&dst);
        });
        drop((dst, points));
        let full = prepared(mpts * 1_000_000, &unculled);
        let all = min_ms(|| {
            for p in &poses {
                black_box(render(&[&full], p, &k, &unculled).unwrap());
            }
        }) / poses.len() as f64;
        drop(full);
        let one = min_ms(|| {
            for p in &poses {
                black_box(render(&[&scan], p, &k, &cfg).unwrap());
            }
        }) / poses.len() as f64;
        let par = min_ms(|| {
            let r: Vec<_> = poses.par_iter().map(|p| render(&[&scan], p, &k, &cfg).unwrap()).collect();
            black_box(r);
        }) / poses.len() as f64;
        println!(
            "{mpts:>2} M ({n} pts, {} blocks): copy {copy:.2} ms; full pass {all:.2} ms = {:.0} Mpts/s = {:.2}x copy; \
             culled keeps {:.1} %: {one:.2} ms/candidate 1 thread, {par:.2} ms/candidate {threads} threads \
             ({:.0} Mpts/s scan-equivalent 1 thread)",
            scan.blocks().len(),
            n as f64 / all / 1e3,
            all / copy,
            100.0 * touched as f64 / (n * poses.len()) as f64,
            n as f64 / one / 1e3,
        );
    }
}
