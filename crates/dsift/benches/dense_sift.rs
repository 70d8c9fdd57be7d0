//! Criterion benchmark of dense RootSIFT on a 504 x 378 image (InLoc's DensePV size),
//! single-threaded; with `--features vlfeat`, VLFeat's `vl_imsmooth_f + vl_dsift` on the
//! same image in the same run, so the ratio can be read off.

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
mod vlfeat {
    //! Minimal FFI to VLFeat 0.9.21 (`libvl`): the exported functions plus the filter
    //! struct, whose inline setters are mirrored by writing its fields.
    use std::os::raw::{c_double, c_float, c_int};

    #[repr(C)]
    pub struct Keypoint {
        pub x: c_double,
        pub y: c_double,
        pub s: c_double,
        pub norm: c_double,
    }

    #[repr(C)]
    pub struct Filter {
        pub im_width: c_int,
        pub im_height: c_int,
        pub step_x: c_int,
        pub step_y: c_int,
        pub bound_min_x: c_int,
        pub bound_min_y: c_int,
        pub bound_max_x: c_int,
        pub bound_max_y: c_int,
        pub geom: [c_int; 5],
        pub use_flat_window: c_int,
        pub window_size: c_double,
        pub num_frames: c_int,
        pub descr_size: c_int,
        pub frames: *mut Keypoint,
        pub descrs: *mut c_float,
        pub num_bin_alloc: c_int,
        pub num_frame_alloc: c_int,
        pub num_grad_alloc: c_int,
        pub grads: *mut *mut c_float,
        pub conv_tmp1: *mut c_float,
        pub conv_tmp2: *mut c_float,
    }

    #[link(name = "vl")]
    unsafe extern "C" {
        pub fn vl_dsift_new_basic(w: c_int, h: c_int, step: c_int, bin: c_int) -> *mut Filter;
        pub fn vl_dsift_delete(f: *mut Filter);
        pub fn vl_dsift_process(f: *mut Filter, im: *const c_float);
        pub fn vl_imsmooth_f(
            smoothed: *mut c_float,
            smoothed_stride: usize,
            image: *const c_float,
            width: usize,
            height: usize,
            stride: usize,
            sigmax: c_double,
            sigmay: c_double,
        );
    }

    /// `vl_imsmooth_f` (sigma 8/6) then `vl_dsift` with vl_phow's settings, a fresh filter
    /// each call as vl_phow does; returns the first descriptor value to keep the work alive.
    pub fn phow(img: &[f32], w: usize, h: usize, smoothed: &mut [f32]) -> f32 {
        // SAFETY: buffers are w * h floats; the filter is created, used and freed here.
        unsafe {
            vl_imsmooth_f(smoothed.as_mut_ptr(), w, img.as_ptr(), w, h, w, 8.0 / 6.0, 8.0 / 6.0);
            let f = vl_dsift_new_basic(w as c_int, h as c_int, 4, 8);
            (*f).use_flat_window = 1;
            (*f).window_size = 1.5;
            vl_dsift_process(f, smoothed.as_ptr());
            let first = *(*f).descrs;
            vl_dsift_delete(f);
            first
        }
    }
}

fn bench(c: &mut Criterion) {
    let (img, w, h) = load_image();
    let mut group = c.benchmark_group("dense_sift_504x378");
    let rootsift = DsiftConfig::default();
    group.bench_function("rp_dsift_rootsift", |b| b.iter(|| dense_sift(black_box(&img), w, h, &rootsift)));
    let phow = DsiftConfig::vl_phow();
    group.bench_function("rp_dsift_phow_u8", |b| b.iter(|| dense_sift(black_box(&img), w, h, &phow)));
    #[cfg(feature = "vlfeat")]
    {
        let mut smoothed = vec![0.0f32; w * h];
        group
            .bench_function("vlfeat_imsmooth_dsift", |b| b.iter(|| vlfeat::phow(black_box(&img), w, h, &mut smoothed)));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
