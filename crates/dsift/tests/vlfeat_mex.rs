//! With `--features vlfeat` (links VLFeat 0.9.21's libvl): the default reference
//! (`DsiftReference::VlPhow`) checked against VLFeat's own C code doing what `vl_phow` does in
//! MATLAB (the MEX smoothing and `vl_dsift` on the column-major buffer, descriptors
//! rearranged to MATLAB's axes; `benches/support/vlfeat_ffi.rs`) on images the fixtures do not
//! cover (other sizes, odd and even, portrait and landscape, negative values), frame by frame
//! and bit for bit.
#![cfg(feature = "vlfeat")]

#[path = "../benches/support/vlfeat_ffi.rs"]
mod vlfeat;

use rp_dsift::{DESCRIPTOR_LEN, DsiftConfig, dense_sift};

/// A deterministic test image: stripes, a ramp and hash noise, `offset + scale * (0 .. ~0.8)`.
fn image(w: usize, h: usize, seed: u32, offset: f32, scale: f32) -> Vec<f32> {
    (0..w * h)
        .map(|k| {
            let (x, y) = ((k % w) as u32, (k / w) as u32);
            let mut v = x.wrapping_mul(0x9e37_79b9) ^ y.wrapping_mul(0x85eb_ca6b) ^ seed.wrapping_mul(0xc2b2_ae35);
            v ^= v >> 15;
            v = v.wrapping_mul(0x2c1b_3c6d);
            v ^= v >> 12;
            let noise = (v % 1000) as f32 / 1000.0;
            let edge = if (x * 3 + y * 2) % 37 < 18 { 0.6 } else { 0.1 };
            let ramp = x as f32 / w as f32 * 0.3;
            offset + scale * (0.5 * edge + ramp + 0.2 * noise)
        })
        .collect()
}

#[test]
fn vl_phow_reference_matches_vlfeat_mex_computation() {
    for (w, h, seed, offset, scale) in
        [(64, 48, 1, 0.0, 1.0), (131, 97, 2, -0.7, 2.5), (77, 120, 3, 0.0, 1.0), (200, 61, 4, -1.5, 3.0)]
    {
        let img = image(w, h, seed, offset, scale);
        let column_major: Vec<f32> = (0..w * h).map(|k| img[(k % h) * w + k / h]).collect();
        let mut buf = vlfeat::Buffers::new(w, h);
        let mut out = vlfeat::Output { frames: Vec::new(), contrast: Vec::new(), descr: Vec::new() };
        vlfeat::phow_mex(&column_major, w, h, &mut buf, &mut out);
        let d = dense_sift(&img, w, h, &DsiftConfig::vl_phow());
        assert_eq!(out.frames.len(), d.len(), "{w}x{h}: frames");
        let mut equal = 0;
        for (m, &(x, y)) in out.frames.iter().enumerate() {
            let (i, j) = (m / d.num_y, m % d.num_y);
            let k = j * d.num_x + i;
            assert_eq!((x, y), (d.centre(k).0 as f64, d.centre(k).1 as f64), "{w}x{h}: frame {m}");
            assert_eq!(out.contrast[m].to_bits(), d.contrast[k].to_bits(), "{w}x{h}: contrast of frame {m}");
            let theirs = &out.descr[m * DESCRIPTOR_LEN..(m + 1) * DESCRIPTOR_LEN];
            let ours = d.descriptor(k).unwrap();
            equal += ours.iter().zip(theirs).filter(|(a, b)| **a == **b as f32).count();
        }
        let total = d.len() * DESCRIPTOR_LEN;
        let nonzero = out.descr.iter().filter(|&&v| v != 0).count();
        eprintln!("{w}x{h}: uint8 entries equal {equal}/{total} ({nonzero} non-zero)");
        assert!(nonzero * 10 > total, "{w}x{h}: mostly zero");
        assert_eq!(equal, total, "{w}x{h}");
    }
}
