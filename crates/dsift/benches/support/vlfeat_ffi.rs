//! Minimal FFI to VLFeat 0.9.21 (`libvl`) for the benchmark and the `vlfeat`-feature test: the
//! exported functions plus the dsift filter struct, whose inline setters are mirrored by
//! writing its fields. Two computations on a `width x height` row-major image:
//!
//! - [`phow_mex`]: what `vl_phow(I, 'sizes', 8, 'step', 4)` does in MATLAB/Octave. MATLAB
//!   hands the MEX files its column-major array, i.e. the transposed image, so the caller
//!   passes that buffer (`height x width` row-major, transposed once outside any timing, as
//!   MATLAB has it for free). The MEX `vl_imsmooth` builds its Gaussian (half-width
//!   `ceil(4 sigma)`, taps in float) and runs `vl_imconvcol_vf` twice with transposed output;
//!   the `vl_dsift` MEX runs `vl_dsift_process` on the buffer and rearranges every descriptor
//!   to MATLAB's axes; `vl_phow` converts to uint8 and zeroes low-contrast descriptors.
//! - [`c_api`]: `vl_imsmooth_f` (half-width `ceil(3 sigma)`) then `vl_dsift_process` on the
//!   row-major image, descriptors left in VLFeat's layout.
#![allow(dead_code)]

use std::os::raw::{c_double, c_float, c_int, c_uint};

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

/// `VL_PAD_BY_CONTINUITY | VL_TRANSPOSE`.
const PAD_BY_CONTINUITY_TRANSPOSE: c_uint = 1 | (1 << 2);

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
    pub fn vl_imconvcol_vf(
        dst: *mut c_float,
        dst_stride: usize,
        src: *const c_float,
        src_width: usize,
        src_height: usize,
        src_stride: usize,
        filt: *const c_float,
        filt_begin: isize,
        filt_end: isize,
        step: c_int,
        flags: c_uint,
    );
}

/// Sigma of vl_phow's smoothing for bin size 8 (`size / magnif`).
pub const SIGMA: f64 = 8.0 / 6.0;

/// The MEX `vl_imsmooth` Gaussian for `sigma`, with its float rounding steps.
pub fn mex_gaussian(sigma: f64) -> Vec<f32> {
    let half = (4.0 * sigma).ceil() as usize;
    let mut taps: Vec<f32> = (0..=2 * half)
        .map(|j| {
            let z = ((j as f32 - half as f32) as f64 / (sigma + f32::EPSILON as f64)) as f32;
            (-0.5 * (z * z) as f64).exp() as f32
        })
        .collect();
    let sum = taps.iter().fold(0.0f32, |a, &t| a + t);
    taps.iter_mut().for_each(|t| *t /= sum);
    taps
}

/// Scratch buffers of [`phow_mex`] and [`c_api`].
pub struct Buffers {
    temp: Vec<f32>,
    smoothed: Vec<f32>,
    descr: Vec<f32>,
}

impl Buffers {
    pub fn new(width: usize, height: usize) -> Buffers {
        Buffers { temp: vec![0.0; width * height], smoothed: vec![0.0; width * height], descr: vec![0.0; 128] }
    }
}

/// What VLFeat returns: frames `(x, y)` 0-based in the image's axes, contrast, descriptors.
pub struct Output {
    pub frames: Vec<(f64, f64)>,
    pub contrast: Vec<f32>,
    pub descr: Vec<u8>,
}

/// `vl_phow(I, 'sizes', 8, 'step', 4)` on `column_major` (the image `I(y, x)` of `width`
/// columns and `height` rows, stored column by column). Frames and descriptors in `vl_phow`'s
/// order and layout (frames with y varying fastest).
pub fn phow_mex(column_major: &[f32], width: usize, height: usize, buf: &mut Buffers, out: &mut Output) {
    // The MEX files' view: a row-major buffer `m` wide and `n` high.
    let (m, n) = (height, width);
    assert_eq!(column_major.len(), m * n);
    let taps = mex_gaussian(SIGMA);
    let half = (taps.len() / 2) as isize;
    // SAFETY: every buffer holds m * n floats (descr 128), the filter is created, used and
    // freed here, and VLFeat reads and writes within those sizes.
    unsafe {
        vl_imconvcol_vf(
            buf.temp.as_mut_ptr(),
            n,
            column_major.as_ptr(),
            m,
            n,
            m,
            taps.as_ptr(),
            -half,
            half,
            1,
            PAD_BY_CONTINUITY_TRANSPOSE,
        );
        vl_imconvcol_vf(
            buf.smoothed.as_mut_ptr(),
            m,
            buf.temp.as_ptr(),
            n,
            m,
            n,
            taps.as_ptr(),
            -half,
            half,
            1,
            PAD_BY_CONTINUITY_TRANSPOSE,
        );
        let f = vl_dsift_new_basic(m as c_int, n as c_int, 4, 8);
        (*f).use_flat_window = 1;
        (*f).window_size = 1.5;
        vl_dsift_process(f, buf.smoothed.as_ptr());
        let k = (*f).num_frames as usize;
        let frames = std::slice::from_raw_parts((*f).frames, k);
        let descrs = std::slice::from_raw_parts((*f).descrs, k * 128);
        out.frames.clear();
        out.contrast.clear();
        out.descr.clear();
        for (frame, d) in frames.iter().zip(descrs.chunks_exact(128)) {
            out.frames.push((frame.y, frame.x));
            out.contrast.push(frame.norm as f32);
            // The MEX's rearrangement to MATLAB's axes: spatial bins swapped, orientation
            // t -> (2 - t) mod 8; then vl_phow's uint8 conversion and contrast threshold.
            for by in 0..4 {
                for bx in 0..4 {
                    for t in 0..8 {
                        buf.descr[(bx * 4 + by) * 8 + (10 - t) % 8] = d[(by * 4 + bx) * 8 + t];
                    }
                }
            }
            let keep = frame.norm >= 0.005;
            out.descr.extend(buf.descr.iter().map(|&x| if keep { (512.0f32 * x).min(255.0) as u8 } else { 0 }));
        }
        vl_dsift_delete(f);
    }
}

/// `vl_imsmooth_f` (sigma 8/6) then `vl_dsift` with vl_phow's settings on the row-major image,
/// a fresh filter each call as vl_phow does; returns the first descriptor value.
pub fn c_api(img: &[f32], w: usize, h: usize, buf: &mut Buffers) -> f32 {
    // SAFETY: buffers are w * h floats; the filter is created, used and freed here.
    unsafe {
        vl_imsmooth_f(buf.smoothed.as_mut_ptr(), w, img.as_ptr(), w, h, w, SIGMA, SIGMA);
        let f = vl_dsift_new_basic(w as c_int, h as c_int, 4, 8);
        (*f).use_flat_window = 1;
        (*f).window_size = 1.5;
        vl_dsift_process(f, buf.smoothed.as_ptr());
        let first = *(*f).descrs;
        vl_dsift_delete(f);
        first
    }
}
