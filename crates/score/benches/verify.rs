//! Whole verification of one query (issue #5): 10 candidates, both render modes (own scan;
//! scan graph = own scan + a second scan), dense RootSIFT and every method, on 5 M-point scans
//! at 504×378; on one thread and on all threads (candidates in parallel). Also the scoring
//! alone (the 20 renders made beforehand) and one render's scoring.
//!
//! Before the criterion runs, a summary prints the minimum over a few runs of each per-query
//! figure in ms (minima are the robust statistic on a shared, loaded machine), and each figure as
//! a ratio to an anchor measured in the same run: one streaming pass over the points of every
//! scan a query's renders read (the memory-bound floor of rendering: each point's world
//! coordinates read once and projected with the candidate camera), so figures from machines of
//! different speed compare.
//!
//! `RP_VERIFY_PROFILE=<n>` in the environment skips the summary and criterion and verifies the
//! query `n` times on one thread instead, printing each run's time: the loop to put under a
//! sampling profiler (`perf record`), without the scene's preparation dominating. It first prints
//! a digest of the 20 renders and of every score of them, which an optimisation must leave
//! unchanged. `RP_VERIFY_RANGES=1` moves the scans' points onto their grid's millimetre range-image
//! points first, so they are prepared as ranges (18 bytes a point instead of 26), to compare the
//! two forms.

use criterion::Criterion;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_dsift::DsiftConfig;
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_rgb, box_room_scan};
use rp_geom::{MergeRule, OcclusionTest, PreparedScan, Render, RenderConfig, render};
use rp_score::{QueryView, RenderView, ScoreConfig, rgb_to_gray, score_candidate};
use rp_semantics::{PscLevel, SuperclassTable};
use std::hint::black_box;
use std::time::{Duration, Instant};

const POINTS: usize = 5_000_000;
const CANDIDATES: usize = 10;
const WIDTH: usize = 504;
const HEIGHT: usize = 378;
/// Runs of each per-query figure in the summary.
const SUMMARY_RUNS: usize = 5;

fn scan(scanner: [f64; 3]) -> PreparedScan {
    let room = BoxRoom { min: [0.0, 0.0, 0.0], max: [10.0, 8.0, 3.0], scanner };
    let rows = ((POINTS / 2) as f64).sqrt().round() as usize;
    let cols = 2 * rows;
    let mut xyz = box_room_scan(&room, rows, cols);
    let ranges = std::env::var("RP_VERIFY_RANGES").is_ok_and(|v| v == "1");
    if ranges {
        // The points a scan stored as a millimetre range image reads back as: prepared as ranges.
        rp_geom::synthetic::to_range_grid(&mut xyz);
    }
    let normals = box_room_normals(&room, rows, cols);
    let rgb = box_room_rgb(&room, &xyz);
    let labels = vec![1u16; rows * cols];
    let world_from_scan = Iso3::translation(scanner[0], scanner[1], scanner[2]);
    let s = PreparedScan::new(&xyz, &rgb, &normals, Some(&labels), &world_from_scan, &RenderConfig::default()).unwrap();
    assert_eq!(s.holds_ranges(), ranges, "RP_VERIFY_RANGES=1 prepares the scans as ranges");
    s
}

fn pose(i: usize) -> Iso3 {
    let yaw = i as f64 * std::f64::consts::TAU / CANDIDATES as f64 + 0.3;
    let eye = Point3::new(4.5 + 0.1 * i as f64, 3.8, 1.4);
    rp_core::pose::look_at(&eye, &(eye + Vector3::new(yaw.cos(), yaw.sin(), -0.05)), &-Vector3::z())
}

/// The query side, prepared once per query as the score stage does.
struct Query {
    gray: Vec<f32>,
    normals: Grid<f32>,
    labels: Grid<u16>,
    /// Semantic mask with a person-sized region left out, so the +S methods do their own work.
    keep: Vec<bool>,
    table: SuperclassTable,
}

struct Scene {
    k: Intrinsics,
    cfg: RenderConfig,
    own: PreparedScan,
    other: PreparedScan,
    poses: Vec<Iso3>,
    query: Query,
}

impl Scene {
    fn new() -> Scene {
        let k = Intrinsics::iphone7(WIDTH, HEIGHT);
        let cfg = RenderConfig::default();
        let own = scan([4.0, 3.5, 1.5]);
        let other = scan([7.0, 4.5, 1.5]);
        let truth = render(&[&own, &other], &pose(0), &k, &cfg).unwrap();
        let keep = (0..WIDTH * HEIGHT).map(|i| !((100..180).contains(&(i % WIDTH)) && i / WIDTH >= 120)).collect();
        let query = Query {
            gray: rgb_to_gray(&truth.rgb),
            normals: truth.normals.clone(),
            labels: truth.labels.clone(),
            keep,
            table: SuperclassTable::builtin(),
        };
        Scene { k, cfg, own, other, poses: (0..CANDIDATES).map(pose).collect(), query }
    }

    /// Both renders of candidate `i`.
    fn renders(&self, i: usize) -> [Render; 2] {
        self.renders_with(i, &self.cfg)
    }

    /// Both renders of candidate `i` with `cfg`.
    fn renders_with(&self, i: usize, cfg: &RenderConfig) -> [Render; 2] {
        let p = &self.poses[i];
        [render(&[&self.own], p, &self.k, cfg).unwrap(), render(&[&self.own, &self.other], p, &self.k, cfg).unwrap()]
    }

    /// Every method on one render (grey conversion included, as the score stage does it).
    fn score(&self, r: &Render) -> usize {
        self.scores(r).len()
    }

    /// [`Scene::score`]'s scores.
    fn scores(&self, r: &Render) -> Vec<rp_score::Score> {
        let q = &self.query;
        let gray = rgb_to_gray(&r.rgb);
        let qv = QueryView {
            width: self.k.width,
            height: self.k.height,
            gray: &q.gray,
            normals: Some(&q.normals),
            labels: Some(&q.labels),
            keep: Some(&q.keep),
        };
        let rv = RenderView { gray: &gray, valid: &r.valid.data, normals: &r.normals, labels: &r.labels };
        let dsift = DsiftConfig::default();
        let (scores, _) =
            score_candidate(&qv, &rv, None, &dsift, &ScoreConfig::default(), &q.table, PscLevel::Superclass).unwrap();
        scores
    }

    /// The whole verification of the query: render and score every candidate in both modes,
    /// candidates in parallel on the current rayon pool.
    fn verify(&self) -> usize {
        self.verify_with(&self.cfg)
    }

    /// [`Scene::verify`] with the renders made with `cfg`.
    fn verify_with(&self, cfg: &RenderConfig) -> usize {
        (0..CANDIDATES)
            .into_par_iter()
            .map(|i| self.renders_with(i, cfg).iter().map(|r| self.score(r)).sum::<usize>())
            .sum()
    }

    /// The anchor: for every candidate, one streaming pass over the points of each scan its two
    /// renders read (own scan; own + other), each point projected with the candidate camera and
    /// counted when it lands in the image; candidates in parallel on the current rayon pool.
    fn stream_passes(&self) -> usize {
        (0..CANDIDATES)
            .into_par_iter()
            .map(|i| {
                let p = &self.poses[i];
                [&self.own, &self.own, &self.other].iter().map(|s| stream_pass(s, p, &self.k)).sum::<usize>()
            })
            .sum()
    }

    /// FNV-1a over every render of the query (depth, colour, normals, labels, sources, mask) and
    /// every score of each (value and valid fraction bits).
    fn digest(&self) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
            }
        };
        for i in 0..CANDIDATES {
            for r in self.renders(i) {
                r.depth.data.iter().for_each(|v| eat(&v.to_bits().to_le_bytes()));
                eat(&r.rgb.data);
                r.normals.data.iter().for_each(|v| eat(&v.to_bits().to_le_bytes()));
                r.labels.data.iter().chain(&r.source_scan.data).for_each(|v| eat(&v.to_le_bytes()));
                r.valid.data.iter().for_each(|&v| eat(&[v as u8]));
                for s in self.scores(&r) {
                    eat(&s.value.map_or(u64::MAX, f64::to_bits).to_le_bytes());
                    eat(&s.valid_fraction.to_bits().to_le_bytes());
                }
            }
        }
        h
    }

    /// The scoring alone of the query's 20 renders, in parallel on the current rayon pool.
    fn score_all(&self, renders: &[Render]) -> usize {
        renders.par_iter().map(|r| self.score(r)).sum()
    }
}

/// Points of `scan` in front of the camera `cam_from_world` and inside the image: one pass over
/// the coordinates the scan holds (structure of arrays; scan frame for a scan prepared for the
/// `f64` projection, the camera composed with its pose), f32 arithmetic as the renderer's splat
/// pass.
fn stream_pass(scan: &PreparedScan, cam_from_world: &Iso3, k: &Intrinsics) -> usize {
    let (cam_from_points, [xs, ys, zs]) = match scan.coordinates_scan() {
        Some(c) => (cam_from_world * scan.world_from_scan(), c),
        None => (*cam_from_world, scan.coordinates_world()),
    };
    let (xs, ys, zs) = (&*xs, &*ys, &*zs);
    let m = cam_from_points.to_homogeneous().map(|v| v as f32);
    let (fx, fy, cx, cy) = (k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32);
    let (w, h) = (k.width as f32, k.height as f32);
    let mut n = 0usize;
    for ((&x, &y), &z) in xs.iter().zip(ys).zip(zs) {
        let pz = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)] * z + m[(2, 3)];
        let px = m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)] * z + m[(0, 3)];
        let py = m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)] * z + m[(1, 3)];
        let u = fx * px / pz + cx;
        let v = fy * py / pz + cy;
        n += usize::from(pz > 0.1 && u >= 0.0 && u < w && v >= 0.0 && v < h);
    }
    n
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
}

fn min_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}

fn summary(scene: &Scene, renders: &[Render], one: &rayon::ThreadPool, all: &rayon::ThreadPool) {
    let n = all.current_num_threads();
    println!(
        "verify_query_5M summary, min of {SUMMARY_RUNS} runs ({CANDIDATES} candidates x 2 modes, {WIDTH}x{HEIGHT}):"
    );
    let q1 = min_ms(SUMMARY_RUNS, || {
        one.install(|| black_box(scene.verify()));
    });
    let qn = min_ms(SUMMARY_RUNS, || {
        all.install(|| black_box(scene.verify()));
    });
    let s1 = min_ms(SUMMARY_RUNS, || {
        one.install(|| black_box(scene.score_all(renders)));
    });
    let sn = min_ms(SUMMARY_RUNS, || {
        all.install(|| black_box(scene.score_all(renders)));
    });
    let one_render = min_ms(4 * SUMMARY_RUNS, || {
        black_box(scene.score(&renders[3]));
    });
    // The merge before issue 21 (nearest point of any scan, holes left open), in the same run.
    let before = RenderConfig { merge: MergeRule::Nearest, fill_holes: OcclusionTest::Never, ..scene.cfg.clone() };
    let b1 = min_ms(SUMMARY_RUNS, || {
        one.install(|| black_box(scene.verify_with(&before)));
    });
    let bn = min_ms(SUMMARY_RUNS, || {
        all.install(|| black_box(scene.verify_with(&before)));
    });
    let a1 = min_ms(SUMMARY_RUNS, || {
        one.install(|| black_box(scene.stream_passes()));
    });
    let an = min_ms(SUMMARY_RUNS, || {
        all.install(|| black_box(scene.stream_passes()));
    });
    println!(
        "  anchor: one streaming pass over the points of each scan the 20 renders read ({} points), 1 thread: \
         {a1:.1} ms, {n} threads: {an:.1} ms",
        CANDIDATES * (2 * scene.own.len() + scene.other.len())
    );
    println!("  whole query (render + score), 1 thread:       {q1:8.1} ms per query  ({:.1}x the anchor)", q1 / a1);
    println!("  whole query (render + score), {n} threads:      {qn:8.1} ms per query  ({:.1}x the anchor)", qn / an);
    println!(
        "  the same with the merge before issue 21 (nearest, no hole filling): {b1:.1} ms on 1 thread, {bn:.1} ms on \
         {n} (default / before: {:.2}x, {:.2}x)",
        q1 / b1,
        qn / bn
    );
    println!("  scoring only (20 renders given), 1 thread:    {s1:8.1} ms per query  ({:.1}x the anchor)", s1 / a1);
    println!("  scoring only (20 renders given), {n} threads:   {sn:8.1} ms per query  ({:.1}x the anchor)", sn / an);
    println!(
        "  rendering (whole query - scoring), 1 thread:  {:8.1} ms per query  ({:.1}x the anchor)",
        q1 - s1,
        (q1 - s1) / a1
    );
    println!("  score_candidate of one render, 1 thread:      {one_render:8.1} ms");
}

fn main() {
    let scene = Scene::new();
    if let Some(n) = std::env::var("RP_VERIFY_PROFILE").ok().and_then(|v| v.parse::<usize>().ok()) {
        println!("verify_query_5M digest of the renders and scores: {:016x}", scene.digest());
        let one = pool(1);
        for _ in 0..n {
            let ms = min_ms(1, || {
                one.install(|| black_box(scene.verify()));
            });
            println!("verify_query_5M, 1 thread: {ms:.1} ms");
        }
        return;
    }
    let renders: Vec<Render> = (0..CANDIDATES).flat_map(|i| scene.renders(i)).collect();
    let one = pool(1);
    let all = pool(rayon::current_num_threads());
    summary(&scene, &renders, &one, &all);

    let mut c = Criterion::default().configure_from_args();
    let mut g = c.benchmark_group("verify_query_5M");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("query: 10 candidates x 2 modes, all methods, 1 thread", |b| {
        b.iter(|| one.install(|| black_box(scene.verify())))
    });
    g.bench_function("query: 10 candidates x 2 modes, all methods, all threads", |b| {
        b.iter(|| all.install(|| black_box(scene.verify())))
    });
    g.bench_function("scoring only: 20 renders, all methods, all threads", |b| {
        b.iter(|| all.install(|| black_box(scene.score_all(&renders))))
    });
    g.bench_function("score one render (all methods, 1 thread)", |b| b.iter(|| black_box(scene.score(&renders[3]))));
    g.finish();
    c.final_summary();
}
