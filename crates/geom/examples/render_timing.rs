//! Min-of-N timings of the candidate renderer on the benchmark's synthetic box-room scans (1, 5
//! and 20 M points at 504×378): ms per candidate culled and unculled, single thread and all
//! threads, against a plain copy of the point bytes. Quicker and steadier than the criterion bench
//! on a loaded machine. `cargo run --release -p rp-geom --example render_timing [-- SIZES...]`.

use nalgebra::Point3;
use rayon::prelude::*;
use rp_core::{Intrinsics, Iso3};
use rp_geom::synthetic::{bench_candidates, bench_scan};
use rp_geom::{PreparedScan, RenderConfig, points_in_visible_blocks, render};
use std::hint::black_box;
use std::time::Instant;

const CANDIDATES: usize = 8;
const REPEATS: usize = 7;

fn prepared(points: usize, cfg: &RenderConfig) -> PreparedScan {
    prepared_at(points, cfg, [0.0, 0.0])
}

/// The benchmark's room scan with the room shifted by `offset` (x, y metres).
fn prepared_at(points: usize, cfg: &RenderConfig, offset: [f64; 2]) -> PreparedScan {
    bench_scan(points, cfg, offset).unwrap()
}

/// On-CPU time of the calling thread so far, milliseconds (NaN without /proc).
fn thread_cpu_ms() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()))
        .map_or(f64::NAN, |ns| ns / 1e6)
}

/// Least wall time of `REPEATS` runs of `f`, milliseconds.
fn min_ms(f: impl FnMut()) -> f64 {
    min_ms_cpu(f).0
}

/// Least wall time and least on-CPU time of this thread over `REPEATS` runs of `f`, milliseconds.
/// For single-threaded work the CPU time is the steadier figure on a shared machine.
fn min_ms_cpu(mut f: impl FnMut()) -> (f64, f64) {
    f();
    (0..REPEATS)
        .map(|_| {
            let (t, c) = (Instant::now(), thread_cpu_ms());
            f();
            (t.elapsed().as_secs_f64() * 1e3, thread_cpu_ms() - c)
        })
        .fold((f64::INFINITY, f64::INFINITY), |a, b| (a.0.min(b.0), a.1.min(b.1)))
}

/// Fraction of the scan's points that land in the image of `pose` (f64, no culling): what a
/// perfect culling would keep.
fn landing_fraction(scan: &PreparedScan, pose: &Iso3, k: &Intrinsics) -> f64 {
    let landed = scan
        .points_world()
        .filter(|p| {
            let q = pose.transform_point(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            k.project(&q).is_some_and(|uv| {
                uv.x + 0.5 > 0.0 && uv.x + 0.5 < k.width as f64 && uv.y + 0.5 > 0.0 && uv.y + 0.5 < k.height as f64
            })
        })
        .count();
    landed as f64 / scan.len() as f64
}

fn main() {
    let sizes: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().expect("sizes in millions")).collect();
    let sizes = if sizes.is_empty() { vec![1, 5, 20] } else { sizes };
    let k = Intrinsics::iphone7(504, 378);
    let cfg = RenderConfig::default();
    let unculled = RenderConfig { block_size_cells: u16::MAX as usize, ..cfg.clone() };
    let poses = bench_candidates(CANDIDATES);
    let threads = rayon::current_num_threads();
    println!("threads: {threads}");
    for mpts in sizes {
        let scan = prepared(mpts * 1_000_000, &cfg);
        let n = scan.len();
        if let Ok(what) = std::env::var("RP_PROFILE") {
            // Only single-thread renders of one kind (`culled`, `full` or `graph`), for a profiler.
            let (s, c) = if what == "full" { (prepared(mpts * 1_000_000, &unculled), &unculled) } else { (scan, &cfg) };
            let mut scans = vec![&s];
            let neighbours = [[10.2, 0.0], [0.0, 8.2]].map(|o| prepared_at(mpts * 1_000_000, &cfg, o));
            if what == "graph" {
                scans.extend(&neighbours);
            }
            for _ in 0..if what == "graph" { 5 } else { 100 } {
                for p in &poses {
                    black_box(render(&scans, p, &k, c).unwrap());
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
        let (all, all_cpu) = min_ms_cpu(|| {
            for p in &poses {
                black_box(render(&[&full], p, &k, &unculled).unwrap());
            }
        });
        let (all, all_cpu) = (all / poses.len() as f64, all_cpu / poses.len() as f64);
        drop(full);
        let (one, one_cpu) = min_ms_cpu(|| {
            for p in &poses {
                black_box(render(&[&scan], p, &k, &cfg).unwrap());
            }
        });
        let (one, one_cpu) = (one / poses.len() as f64, one_cpu / poses.len() as f64);
        let ideal = poses.iter().map(|p| landing_fraction(&scan, p, &k)).sum::<f64>() / poses.len() as f64;
        let par = min_ms(|| {
            let r: Vec<_> = poses.par_iter().map(|p| render(&[&scan], p, &k, &cfg).unwrap()).collect();
            black_box(r);
        }) / poses.len() as f64;
        println!(
            "{mpts:>2} M ({n} pts, {} blocks): copy {copy:.2} ms; full pass {all:.2} ms ({all_cpu:.2} CPU) = {:.0} \
             Mpts/s = {:.2}x copy; culled keeps {:.1} % (landing {:.1} %): {one:.2} ms/candidate ({one_cpu:.2} CPU) 1 \
             thread = {:.0} Mpts/s scan-equivalent, {par:.2} ms/candidate {threads} threads",
            scan.blocks().len(),
            n as f64 / all / 1e3,
            all / copy,
            100.0 * touched as f64 / (n * poses.len()) as f64,
            100.0 * ideal,
            n as f64 / one / 1e3,
        );
        if std::env::var("RP_GRAPH").is_ok() {
            // The scan-graph merge: this scan and two neighbouring rooms' (back faces, occlusion).
            let east = prepared_at(mpts * 1_000_000, &cfg, [10.2, 0.0]);
            let north = prepared_at(mpts * 1_000_000, &cfg, [0.0, 8.2]);
            let (g, g_cpu) = min_ms_cpu(|| {
                for p in &poses {
                    black_box(render(&[&scan, &east, &north], p, &k, &cfg).unwrap());
                }
            });
            let no_occ = RenderConfig { occlusion: rp_geom::OcclusionTest::Never, ..cfg.clone() };
            let (_, g0_cpu) = min_ms_cpu(|| {
                for p in &poses {
                    black_box(render(&[&scan, &east, &north], p, &k, &no_occ).unwrap());
                }
            });
            println!(
                "   graph merge of 3 scans: {:.2} ms/candidate ({:.2} CPU, {:.2} CPU without the occlusion test) 1 thread",
                g / poses.len() as f64,
                g_cpu / poses.len() as f64,
                g0_cpu / poses.len() as f64
            );
        }
    }
}
