//! Criterion benchmark of dense RootSIFT on a 504 x 378 image (InLoc's DensePV size),
//! single-threaded; with `--features vlfeat`, VLFeat on the same image in the same run, so the
//! ratio can be read off: `vlfeat_phow_mex` does what `vl_phow(I, 'sizes', 8, 'step', 4)`
//! costs in MATLAB/Octave (the MEX smoothing, half-width ceil(4 sigma), and vl_dsift on the
//! column-major buffer, descriptors rearranged and converted to uint8), the counterpart of
//! the default configuration; `vlfeat_c_api` is `vl_imsmooth_f + vl_dsift` on the row-major
//! image, the counterpart of `DsiftReference::CApi`.

use criterion::{Criterion, criterion_group, criterion_main};
use rp_dsift::{DsiftConfig, dense_sift};
use std::hint::black_box;

/// Loads the binary PGM test image the golden data uses, as im2single values.
fn load_image() -> (Vec<f32>, usize, usize) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/indoor_504x378.pgm");
    let bytes = std::fs::read(path).expect("test image (run tools/make_golden.sh)");
    let (w, h) = (504, 378);
    let pixels = &bytes[bytes.len() - w * h..];
    (pixels.iter().map(|&v| v as f32 / 255.0).collect(), w, h)
}

#[cfg(feature = "vlfeat")]
#[path = "support/vlfeat_ffi.rs"]
mod vlfeat;

fn bench(c: &mut Criterion) {
    let (img, w, h) = load_image();
    let mut group = c.benchmark_group("dense_sift_504x378");
    let rootsift = DsiftConfig::default();
    group.bench_function("rp_dsift_rootsift", |b| b.iter(|| dense_sift(black_box(&img), w, h, &rootsift)));
    let phow = DsiftConfig::vl_phow();
    group.bench_function("rp_dsift_phow_u8", |b| b.iter(|| dense_sift(black_box(&img), w, h, &phow)));
    let c_api = DsiftConfig::c_api();
    group.bench_function("rp_dsift_c_api_u8", |b| b.iter(|| dense_sift(black_box(&img), w, h, &c_api)));
    #[cfg(feature = "vlfeat")]
    {
        let mut buf = vlfeat::Buffers::new(w, h);
        // MATLAB holds the image column by column: the transposed buffer, made once.
        let column_major: Vec<f32> = (0..w * h).map(|k| img[(k % h) * w + k / h]).collect();
        let mut out = vlfeat::Output { frames: Vec::new(), contrast: Vec::new(), descr: Vec::new() };
        group.bench_function("vlfeat_phow_mex", |b| {
            b.iter(|| vlfeat::phow_mex(black_box(&column_major), w, h, &mut buf, &mut out))
        });
        group.bench_function("vlfeat_c_api", |b| b.iter(|| vlfeat::c_api(black_box(&img), w, h, &mut buf)));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
