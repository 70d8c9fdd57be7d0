//! Whole verification of one query: 10 candidates, both render modes (own scan; scan graph =
//! own scan + a second scan), dense RootSIFT and every method, on 5 M-point scans at 504×378,
//! candidates in parallel on all threads. Also the scoring part alone per candidate.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_dsift::DsiftConfig;
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_rgb, box_room_scan};
use rp_geom::{PreparedScan, Render, RenderConfig, render};
use rp_score::{QueryView, RenderView, ScoreConfig, rgb_to_gray, score_candidate};
use rp_semantics::{PscLevel, SuperclassTable};
use std::hint::black_box;
use std::time::Duration;

const POINTS: usize = 5_000_000;
const CANDIDATES: usize = 10;

fn scan(scanner: [f64; 3]) -> PreparedScan {
    let room = BoxRoom { min: [0.0, 0.0, 0.0], max: [10.0, 8.0, 3.0], scanner };
    let rows = ((POINTS / 2) as f64).sqrt().round() as usize;
    let cols = 2 * rows;
    let xyz = box_room_scan(&room, rows, cols);
    let normals = box_room_normals(&room, rows, cols);
    let rgb = box_room_rgb(&room, &xyz);
    let labels = vec![1u16; rows * cols];
    let world_from_scan = Iso3::translation(scanner[0], scanner[1], scanner[2]);
    PreparedScan::new(&xyz, &rgb, &normals, Some(&labels), &world_from_scan, &RenderConfig::default()).unwrap()
}

fn pose(i: usize) -> Iso3 {
    let yaw = i as f64 * std::f64::consts::TAU / CANDIDATES as f64 + 0.3;
    let eye = Point3::new(4.5 + 0.1 * i as f64, 3.8, 1.4);
    rp_core::pose::look_at(&eye, &(eye + Vector3::new(yaw.cos(), yaw.sin(), -0.05)), &-Vector3::z())
}

struct Query {
    gray: Vec<f32>,
    normals: Grid<f32>,
    labels: Grid<u16>,
}

fn score_render(q: &Query, k: &Intrinsics, r: &Render) -> usize {
    let gray = rgb_to_gray(&r.rgb);
    let valid: Vec<bool> = r.valid.data.clone();
    let keep = vec![true; k.width * k.height];
    let qv = QueryView {
        width: k.width,
        height: k.height,
        gray: &q.gray,
        normals: Some(&q.normals),
        labels: Some(&q.labels),
        keep: Some(&keep),
    };
    let rv = RenderView { gray: &gray, valid: &valid, normals: &r.normals, labels: &r.labels };
    let table = SuperclassTable::builtin();
    let (scores, _) =
        score_candidate(&qv, &rv, None, &DsiftConfig::default(), &ScoreConfig::default(), &table, PscLevel::Superclass)
            .unwrap();
    scores.len()
}

fn bench(c: &mut Criterion) {
    let k = Intrinsics::iphone7(504, 378);
    let cfg = RenderConfig::default();
    let own = scan([4.0, 3.5, 1.5]);
    let other = scan([7.0, 4.5, 1.5]);
    let truth = render(&[&own, &other], &pose(0), &k, &cfg).unwrap();
    let q = Query { gray: rgb_to_gray(&truth.rgb), normals: truth.normals.clone(), labels: truth.labels.clone() };
    let poses: Vec<Iso3> = (0..CANDIDATES).map(pose).collect();

    let mut g = c.benchmark_group("verify_query_5M");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("10 candidates x 2 modes, all methods, all threads", |b| {
        b.iter(|| {
            let n: usize = poses
                .par_iter()
                .map(|p| {
                    let single = render(&[&own], p, &k, &cfg).unwrap();
                    let graph = render(&[&own, &other], p, &k, &cfg).unwrap();
                    score_render(&q, &k, &single) + score_render(&q, &k, &graph)
                })
                .sum();
            black_box(n)
        })
    });
    let r = render(&[&own, &other], &poses[1], &k, &cfg).unwrap();
    g.bench_function("score one render (all methods, 1 thread)", |b| b.iter(|| black_box(score_render(&q, &k, &r))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
