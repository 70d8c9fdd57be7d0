//! Candidate rendering and normal baking on synthetic panoramic box rooms of 1, 5 and 20 million
//! points at 504×378 (InLoc's iPhone query size), against a plain copy of the same point bytes.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rayon::prelude::*;
use rp_core::Intrinsics;
use rp_geom::synthetic::{bench_candidates, bench_range_scan, bench_room, bench_scan, box_room_scan, equirect_shape};
use rp_geom::{
    NormalsConfig, PreparedScan, Projection, RenderConfig, ScanWindow, bake_scan_normals, bake_scan_normals_in,
    points_in_visible_blocks, render,
};
use std::hint::black_box;
use std::time::Duration;

const SIZES_MPTS: [usize; 3] = [1, 5, 20];
const CANDIDATES: usize = 8;

fn prepared(points: usize, cfg: &RenderConfig) -> PreparedScan {
    bench_scan(points, cfg, [0.0, 0.0]).unwrap()
}

fn bench_render(c: &mut Criterion) {
    let k = Intrinsics::iphone7(504, 378);
    let cfg = RenderConfig::default();
    // One block per scan: no culling, every point projected (the pass to compare with a copy).
    let unculled = RenderConfig { block_size_cells: u16::MAX as usize, ..cfg.clone() };
    let poses = bench_candidates(CANDIDATES);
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
        // Both projections (names with `_f32` for the f32 one).
        for (suffix, projection) in [("", Projection::F64), ("_f32", Projection::F32)] {
            let unculled = RenderConfig { projection, ..unculled.clone() };
            let cfg = RenderConfig { projection, ..cfg.clone() };
            let full = prepared(mpts * 1_000_000, &unculled);
            group.bench_function(BenchmarkId::new(format!("project_all_points_1thread{suffix}"), mpts), |b| {
                let mut i = 0;
                b.iter(|| {
                    i = (i + 1) % poses.len();
                    black_box(render(&[&full], &poses[i], &k, &unculled).unwrap())
                })
            });
            drop(full);
            let scan = prepared(mpts * 1_000_000, &cfg);
            group.bench_function(BenchmarkId::new(format!("candidate_culled_1thread{suffix}"), mpts), |b| {
                let mut i = 0;
                b.iter(|| {
                    i = (i + 1) % poses.len();
                    black_box(render(&[&scan], &poses[i], &k, &cfg).unwrap())
                })
            });
        }
        // The f64 projection from a scan kept as ranges (4 bytes of coordinates a point instead
        // of 12: a panorama stored as millimetre ranges), the same renders bit for bit.
        let ranges = bench_range_scan(mpts * 1_000_000, &cfg, [0.0, 0.0]).unwrap();
        assert!(ranges.holds_ranges());
        group.bench_function(BenchmarkId::new("candidate_culled_1thread_ranges", mpts), |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % poses.len();
                black_box(render(&[&ranges], &poses[i], &k, &cfg).unwrap())
            })
        });
        drop(ranges);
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
    let (rows, cols) = equirect_shape(5_000_000);
    let xyz = box_room_scan(&bench_room(), rows, cols);
    let cfg = NormalsConfig::default();
    let mut group = c.benchmark_group("normals");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(10));
    group.throughput(Throughput::Elements((rows * cols) as u64));
    group.bench_function(BenchmarkId::new("bake_scan_normals_all_threads", 5), |b| {
        b.iter(|| black_box(bake_scan_normals(&xyz, &cfg).unwrap()))
    });
    // A window of 17 cells a side sampled at 9 (the demo at 4x its points; InLoc's density).
    let window = ScanWindow::square(17, rows);
    group.bench_function(BenchmarkId::new("bake_scan_normals_all_threads", "17_sampled_9"), |b| {
        b.iter(|| black_box(bake_scan_normals_in(&xyz, &cfg, &window).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, bench_render, bench_normals);
criterion_main!(benches);
