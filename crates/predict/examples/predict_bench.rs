//! The tract side of the speed bench `tools/speed.py` (which times onnxruntime on the same graph
//! and input in the same run): loads and optimises one segmentation model for a 512×512 input
//! (stretch, ImageNet mean/std, as a SegFormer export is configured) once, then answers commands
//! read one per line from stdin, each with one line on stdout (`profile`: lines up to `end`).
//!
//! ```sh
//! cargo run --release -p rp-predict --example predict_bench -- /tmp/segformer_b0_random.onnx 512 512
//! ```
//!
//! The photo is a fixed 504×378 pattern (InLoc's working size); its preprocessed input is the
//! tensor every `net` command runs on.
//!
//! | command | reply |
//! |---|---|
//! | `input PATH` | writes the input tensor (`1×3×H×W` float32, little-endian) to PATH |
//! | `output PATH` | writes the network's output for it (`1×150×h×w` float32) to PATH |
//! | `net T N` | `net T ms…`: N runs of the network alone (`Model::run_raw`), T threads inside tract |
//! | `labels T N` | `labels T ms…`: N calls of `Model::labels` on the photo (all of rp-predict) |
//! | `stages T N` | `stages T pre ms… net ms… post ms…`: the three parts of `labels` timed apart |
//! | `pair KIND N` | `pair KIND ms`: two threads (tract single-threaded in each), N runs of KIND (`net` or `labels`) each: wall time / 2N |
//! | `profile T N` | per operator: `op NAME calls ms` (the minimum over N runs of the summed node times), then the slowest nodes `node NAME OP ms`, then `end` |
//!
//! T = 1 runs tract as the predict stage does (single-threaded per image); T ≥ 2 gives tract a
//! pool of T threads (tract 0.23 splits its matrix products, element-wise ops, Softmax and the
//! norms and the depthwise Conv over it; its Resize stays on one).

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::Instant;

use rp_predict::{Model, ModelKind, labels_from_logits, preprocess};
use tract_onnx::prelude::multithread::{Executor, multithread_tract_scope};

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn write_f32(path: &str, v: &[f32]) {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{path}: {e}"));
}

fn join(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" ")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = PathBuf::from(args.first().expect("usage: predict_bench MODEL.onnx [WIDTH HEIGHT]"));
    let num = |i: usize, d: usize| args.get(i).map_or(d, |s| s.parse().expect("a number"));
    let (iw, ih) = (num(1, 512), num(2, 512));
    let cfg = common::segformer_config(path.display().to_string(), iw, ih);
    let t = Instant::now();
    let model = Model::load(&path, &cfg, ModelKind::Segmentation).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("{}: loaded and optimised for {iw}x{ih} in {:.2} s", path.display(), t.elapsed().as_secs_f64());
    let photo = common::test_photo();
    let (input, at) = preprocess(&photo, &cfg, "photo").unwrap();
    let [_, c, h, w] = model.output_shape();
    // One pool per thread count, made once (a pool's start-up is not part of an image's time).
    let mut pools: BTreeMap<usize, Executor> = BTreeMap::new();
    let mut pool = |n: usize| {
        if n <= 1 { Executor::SingleThread } else { pools.entry(n).or_insert_with(|| Executor::multithread(n)).clone() }
    };
    let net = || model.run_raw(input.clone(), "photo").unwrap_or_else(|e| panic!("{e}"));
    let labels = || model.labels(&photo, "photo").unwrap_or_else(|e| panic!("{e}"));
    // One run of `net` (the network alone) or, for any other kind, `labels`; the result dropped.
    let once = |kind: &str| if kind == "net" { drop(net()) } else { drop(labels()) };
    let stdout = std::io::stdout();
    for line in std::io::stdin().lock().lines() {
        let line = line.unwrap();
        let words: Vec<&str> = line.split_whitespace().collect();
        let n = |i: usize| words.get(i).and_then(|s| s.parse::<usize>().ok()).unwrap_or(1);
        let reply = match words.as_slice() {
            [] => continue,
            ["input", p] => {
                write_f32(p, &input);
                "ok".to_string()
            }
            ["output", p] => {
                write_f32(p, &net());
                "ok".to_string()
            }
            [kind @ ("net" | "labels"), ..] => {
                let (threads, reps) = (n(1), n(2));
                let times: Vec<f64> = multithread_tract_scope(pool(threads), || {
                    once(kind); // warm-up
                    (0..reps)
                        .map(|_| {
                            let t = Instant::now();
                            once(kind);
                            ms(t)
                        })
                        .collect()
                });
                format!("{kind} {threads} {}", join(&times))
            }
            ["stages", ..] => {
                let (threads, reps) = (n(1), n(2));
                let (mut pre, mut mid, mut post) = (vec![], vec![], vec![]);
                multithread_tract_scope(pool(threads), || {
                    labels();
                    for _ in 0..reps {
                        let t = Instant::now();
                        let (x, _) = preprocess(&photo, &cfg, "photo").unwrap();
                        pre.push(ms(t));
                        let t = Instant::now();
                        let raw = model.run_raw(x, "photo").unwrap();
                        mid.push(ms(t));
                        let t = Instant::now();
                        let view = rp_predict::OutputView { data: &raw, channels: c, height: h, width: w };
                        drop(labels_from_logits(&view, &at, photo.width, photo.height).unwrap());
                        post.push(ms(t));
                    }
                });
                format!("stages {threads} pre {} net {} post {}", join(&pre), join(&mid), join(&post))
            }
            ["pair", kind, ..] => {
                let reps = n(2);
                let t = Instant::now();
                std::thread::scope(|s| {
                    let hs: Vec<_> = (0..2).map(|_| s.spawn(|| (0..reps).for_each(|_| once(kind)))).collect();
                    hs.into_iter().for_each(|h| h.join().unwrap());
                });
                format!("pair {kind} {:.2}", ms(t) / (2 * reps) as f64)
            }
            ["profile", ..] => {
                let (threads, reps) = (n(1), n(2));
                let runs: Vec<Vec<rp_predict::NodeTime>> = multithread_tract_scope(pool(threads), || {
                    (0..reps).map(|_| model.run_raw_timed(input.clone(), "photo").unwrap().1).collect()
                });
                let mut by_op: BTreeMap<String, (usize, f64)> = BTreeMap::new();
                for (i, run) in runs.iter().enumerate() {
                    let mut sums: BTreeMap<&str, (usize, f64)> = BTreeMap::new();
                    for nt in run {
                        let e = sums.entry(&nt.op).or_default();
                        e.0 += 1;
                        e.1 += nt.time.as_secs_f64() * 1e3;
                    }
                    for (op, (calls, t)) in sums {
                        let e = by_op.entry(op.to_string()).or_insert((calls, t));
                        if i > 0 {
                            e.1 = e.1.min(t);
                        }
                    }
                }
                let mut out = String::new();
                let mut ops: Vec<_> = by_op.into_iter().collect();
                ops.sort_by(|a, b| b.1.1.total_cmp(&a.1.1));
                for (op, (calls, t)) in ops {
                    out += &format!("op {op} {calls} {t:.2}\n");
                }
                // Each node's minimum over the runs, the 25 slowest.
                let mut nodes: Vec<(String, String, f64)> = runs[0]
                    .iter()
                    .enumerate()
                    .map(|(k, nt)| {
                        let t = runs.iter().map(|r| r[k].time.as_secs_f64() * 1e3).fold(f64::INFINITY, f64::min);
                        (nt.node.replace(' ', "_"), nt.op.clone(), t)
                    })
                    .collect();
                nodes.sort_by(|a, b| b.2.total_cmp(&a.2));
                for (node, op, t) in nodes.iter().take(25) {
                    out += &format!("node {node} {op} {t:.2}\n");
                }
                out + "end"
            }
            _ => format!("error: unknown command {line:?}"),
        };
        let mut o = stdout.lock();
        writeln!(o, "{reply}").unwrap();
        o.flush().unwrap();
    }
}
