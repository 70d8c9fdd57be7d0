//! Candidate rendering and normal baking on synthetic panoramic box rooms of 1, 5 and 20 million
//! points at 504×378 (InLoc's iPhone query size), against a plain copy of the same point bytes.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_scan};
use rp_geom::{NormalsConfig, PreparedScan, RenderConfig, bake_scan_normals, points_in_visible_blocks, render};
use std::hint::black_box;
use std::time::Duration;

const SIZES_MPTS: [usize; 3] = [1, 5, 20];
const CANDIDATES: usize = 8;

fn room() -> BoxRoom {
    BoxRoom { min: [0.0, 0.0, 0.0], max: [10.0, 8.0, 3.0], scanner: [4.0, 3.5, 1.5] }
}

/// Equirectangular `rows × 2·rows` grid with about `points` cells.
fn grid_shape(points: usize) -> (usize, usize) {
    let rows = ((points / 2) as f64).sqrt().round() as usize;
    (rows, 2 * rows)
}

fn prepared(points: usize, cfg: &RenderConfig) -> PreparedScan {
    let (rows, cols) = grid_shape(points);
    let r = room();
    let xyz = box_room_scan(&r, rows, cols);
    let normals = box_room_normals(&r, rows, cols);
    let rgb = Grid::filled(cols, rows, 3, 128u8);
    let world_from_scan = Iso3::translation(r.scanner[0], r.scanner[1], r.scanner[2]);
    PreparedScan::new(&xyz, &rgb, &normals, None, &world_from_scan, cfg).unwrap()
}

/// Candidates near the scanner, each looking roughly horizontally at one wall.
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

fn bench_render(c: &mut Criterion) {
    let k = Intrinsics::iphone7(504, 378);
    let cfg = RenderConfig::default();
    // One block per scan: no culling, every point projected (the pass to compare with a copy).
    let unculled = RenderConfig { block_size_cells: u16::MAX as usize, ..cfg.clone() };
    let poses = candidates();
    let mut group = c.benchmark_group("render");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(3));
    for mpts in SIZES_MPTS {
        let scan = prepared(mpts * 1_000_000, &cfg);
        let n = scan.len();
        let touched: usize = poses.iter().map(|p| points_in_visible_blocks(&scan, p, &k, &cfg).unwrap()).sum();
        eprintln!(
            "{mpts} M: {n} points, {} blocks, culling keeps {:.1} % of the points per candidate on average",
            scan.blocks().len(),
            100.0 * touched as f64 / (n * poses.len()) as f64
        );
        group.throughput(Throughput::Elements(n as u64));
        // The same bytes as the three coordinate arrays, in one buffer.
        let points: Vec<f32> = scan.coordinates_world().concat();
        let mut dst = vec![0f32; points.len()];
        group.bench_function(BenchmarkId::new("memcpy_points", mpts), |b| {
            b.iter(|| {
                dst.copy_from_slice(black_box(&points));
                black_box(&dst);
            })
        });
        drop(dst);
        drop(points);
        let full = prepared(mpts * 1_000_000, &unculled);
        group.bench_function(BenchmarkId::new("project_all_points_1thread", mpts), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % poses.len();
                black_box(render(&[&full], &poses[i], &k, &unculled).unwrap())
            })
        });
        drop(full);
        group.bench_function(BenchmarkId::new("candidate_culled_1thread", mpts), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % poses.len();
                black_box(render(&[&scan], &poses[i], &k, &cfg).unwrap())
            })
        });
        // All threads, candidates in parallel: one iteration renders every candidate, so the
        // throughput is points × candidates.
        group.throughput(Throughput::Elements((n * poses.len()) as u64));
        group.bench_function(BenchmarkId::new(format!("{CANDIDATES}_candidates_culled_all_threads"), mpts), |b| {
            b.iter(|| {
                let r: Vec<_> = poses.par_iter().map(|p| render(&[&scan], p, &k, &cfg).unwrap()).collect();
                black_box(r)
            })
        });
    }
    group.finish();
}

fn bench_normals(c: &mut Criterion) {
    let (rows, cols) = grid_shape(5_000_000);
    let xyz = box_room_scan(&room(), rows, cols);
    let cfg = NormalsConfig::default();
    let mut group = c.benchmark_group("normals");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(10));
    group.throughput(Throughput::Elements((rows * cols) as u64));
    group.bench_function(BenchmarkId::new("bake_scan_normals_all_threads", 5), |b| {
        b.iter(|| black_box(bake_scan_normals(&xyz, &cfg).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, bench_render, bench_normals);
criterion_main!(benches);
