//! Prints the minimum wall time of dense SIFT at 504 x 378 over many runs, the configurations
//! interleaved run by run so that a busy machine slows them alike (robust on a loaded machine).
//! With `--features vlfeat`, VLFeat doing what `vl_phow` costs in MATLAB and VLFeat's C API are
//! timed in the same rounds, and the ratios printed.
//!
//!     cargo run --release -p rp-dsift --example timing [--features vlfeat] -- [runs] [name filter]
use rp_dsift::{DsiftConfig, dense_sift};
use std::time::Instant;

#[cfg(feature = "vlfeat")]
#[path = "../benches/support/vlfeat_ffi.rs"]
mod vlfeat;

/// A named computation to time.
type Case = (&'static str, Box<dyn FnMut()>);

fn main() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/indoor_504x378.pgm");
    let bytes = std::fs::read(path).expect("test image");
    let (w, h) = (504, 378);
    let img: Vec<f32> = bytes[bytes.len() - w * h..].iter().map(|&v| v as f32 / 255.0).collect();
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    let filter = std::env::args().nth(2).unwrap_or_default();

    let mut cases: Vec<Case> = Vec::new();
    for (name, cfg) in [
        ("rootsift (default)", DsiftConfig::default()),
        ("vl_phow u8", DsiftConfig::vl_phow()),
        ("c_api u8", DsiftConfig::c_api()),
        ("vl_phow u8, no smoothing", DsiftConfig { smoothing: false, ..DsiftConfig::vl_phow() }),
    ] {
        let img = img.clone();
        cases.push((name, Box::new(move || drop(std::hint::black_box(dense_sift(&img, w, h, &cfg))))));
    }
    #[cfg(feature = "vlfeat")]
    {
        let column_major: Vec<f32> = (0..w * h).map(|k| img[(k % h) * w + k / h]).collect();
        let mut buf = vlfeat::Buffers::new(w, h);
        let mut out = vlfeat::Output { frames: Vec::new(), contrast: Vec::new(), descr: Vec::new() };
        cases.push((
            "VLFeat as vl_phow (MEX)",
            Box::new(move || {
                vlfeat::phow_mex(&column_major, w, h, &mut buf, &mut out);
                std::hint::black_box(&out);
            }),
        ));
        let mut buf = vlfeat::Buffers::new(w, h);
        let img = img.clone();
        cases.push((
            "VLFeat C API",
            Box::new(move || {
                std::hint::black_box(vlfeat::c_api(&img, w, h, &mut buf));
            }),
        ));
    }
    cases.retain(|(name, _)| name.contains(filter.as_str()));

    let mut best = vec![f64::INFINITY; cases.len()];
    for _ in 0..runs {
        for ((_, run), best) in cases.iter_mut().zip(&mut best) {
            let t = Instant::now();
            run();
            *best = best.min(t.elapsed().as_secs_f64());
        }
    }
    for ((name, _), best) in cases.iter().zip(&best) {
        println!("{name:>26}: min {:.3} ms over {runs} runs", best * 1e3);
    }
    let find = |n: &str| cases.iter().position(|(name, _)| *name == n).map(|i| best[i]);
    if let (Some(v), Some(a), Some(b)) =
        (find("VLFeat as vl_phow (MEX)"), find("rootsift (default)"), find("vl_phow u8"))
    {
        println!("VLFeat as vl_phow / rp-dsift: {:.1}x (default, RootSIFT), {:.1}x (uint8)", v / a, v / b);
    }
    if let (Some(v), Some(a)) = (find("VLFeat C API"), find("c_api u8")) {
        println!("VLFeat C API / rp-dsift c_api: {:.1}x", v / a);
    }
}
