//! Prints the minimum wall time of dense SIFT over many runs (robust on a loaded machine).
use rp_dsift::{DsiftConfig, dense_sift};
use std::time::Instant;

fn main() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/indoor_504x378.pgm");
    let bytes = std::fs::read(path).expect("test image");
    let (w, h) = (504, 378);
    let img: Vec<f32> = bytes[bytes.len() - w * h..].iter().map(|&v| v as f32 / 255.0).collect();
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    for (name, cfg) in [
        ("rootsift (default)", DsiftConfig::default()),
        ("vl_phow u8", DsiftConfig::vl_phow()),
        ("c_api u8", DsiftConfig::c_api()),
        ("no smoothing", DsiftConfig { smoothing: false, ..DsiftConfig::vl_phow() }),
    ] {
        let mut best = f64::INFINITY;
        for _ in 0..runs {
            let t = Instant::now();
            let d = dense_sift(&img, w, h, &cfg);
            std::hint::black_box(&d);
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!("{name:>20}: min {:.3} ms over {runs} runs", best * 1e3);
    }
}
