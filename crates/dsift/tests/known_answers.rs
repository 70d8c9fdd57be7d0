//! Known-answer tests of rp-dsift: geometry, constant and edge images, RootSIFT, errors,
//! configuration parsing.

use rp_dsift::{
    DESCRIPTOR_LEN, DsiftConfig, DsiftError, DsiftReference, NUM_BINS_XY, NUM_ORIENTATIONS, dense_sift,
    descriptor_distance, root_sift, try_dense_sift, zscore_masked,
};

const W: usize = 504;
const H: usize = 378;

fn edge_image(width: usize, height: usize, dark_left: bool) -> Vec<f32> {
    (0..width * height)
        .map(|i| {
            let left = i % width < width / 2;
            if left == dark_left { 0.2 } else { 0.8 }
        })
        .collect()
}

#[test]
fn inloc_geometry_for_504x378() {
    let img = vec![0.5f32; W * H];
    let d = dense_sift(&img, W, H, &DsiftConfig::default());
    assert_eq!((d.num_x, d.num_y), (120, 89));
    assert_eq!(d.len(), 10_680);
    assert_eq!(d.contrast.len(), 10_680);
    assert_eq!(d.descriptors.len(), 10_680 * DESCRIPTOR_LEN);
    assert_eq!((d.x0, d.y0, d.step), (12, 12, 4));
    assert_eq!(d.centre(0), (12, 12));
    assert_eq!(d.centre(1), (16, 12));
    assert_eq!(d.centre(120), (12, 16));
    assert_eq!(d.centre(10_679), (12 + 4 * 119, 12 + 4 * 88));
}

#[test]
fn constant_image_gives_zero_descriptors_and_contrast() {
    let img = vec![0.37f32; 131 * 97];
    for fast in [true, false] {
        let cfg = DsiftConfig { fast, ..DsiftConfig::default() };
        let d = dense_sift(&img, 131, 97, &cfg);
        assert_eq!(d.len(), 27 * 19);
        assert!(d.contrast.iter().all(|&c| c == 0.0));
        assert!(d.descriptors.iter().all(|&v| v == 0.0));
    }
}

/// Sums a descriptor's entries per orientation bin.
fn orientation_energy(desc: &[f32]) -> [f32; NUM_ORIENTATIONS] {
    let mut e = [0.0; NUM_ORIENTATIONS];
    for (b, &v) in desc.iter().enumerate() {
        e[b % NUM_ORIENTATIONS] += v;
    }
    e
}

#[test]
fn vertical_edge_energy_lies_in_the_horizontal_gradient_bins() {
    let (w, h) = (64, 48);
    let cfg = DsiftConfig::vl_phow();
    for (dark_left, bin) in [(true, 0usize), (false, 4usize)] {
        let d = dense_sift(&edge_image(w, h, dark_left), w, h, &cfg);
        // Frame whose centre is on the edge column (x = 32): i = (32 - 12) / 4 = 5.
        let k = d.num_x + 5;
        assert_eq!(d.centre(k).0, 32);
        let desc = d.descriptor(k).unwrap();
        let e = orientation_energy(desc);
        let total: f32 = e.iter().sum();
        assert!(total > 0.0);
        assert!(e[bin] / total > 0.95, "dark_left={dark_left}: energy per orientation {e:?}");
        // The edge runs through the two middle columns of spatial bins only.
        for biny in 0..NUM_BINS_XY {
            for binx in 0..NUM_BINS_XY {
                let v = desc[(biny * NUM_BINS_XY + binx) * NUM_ORIENTATIONS + bin];
                assert_eq!(v > 0.0, binx == 1 || binx == 2, "bin ({binx}, {biny}) = {v}");
            }
        }
        // The leftmost frame only sees the tail of the smoothed edge: low contrast, zeroed.
        assert!(d.descriptor(d.num_x).unwrap().iter().all(|&v| v == 0.0));
        assert!(d.contrast[d.num_x] < cfg.contrast_threshold as f32);
        assert!(d.contrast[k] > cfg.contrast_threshold as f32);
    }
}

#[test]
fn root_sift_descriptors_are_l2_unit_or_zero() {
    let img: Vec<f32> = (0..W * H)
        .map(|i| {
            let (x, y) = ((i % W) as f32, (i / W) as f32);
            0.5 + 0.25 * (x * 0.11).sin() * (y * 0.07).cos() + if x > 200.0 { 0.2 } else { 0.0 }
        })
        .collect();
    let d = dense_sift(&img, W, H, &DsiftConfig::default());
    let mut nonzero = 0;
    for k in 0..d.len() {
        let desc = d.descriptor(k).unwrap();
        let n2: f32 = desc.iter().map(|v| v * v).sum();
        if n2 > 0.0 {
            nonzero += 1;
            assert!((n2 - 1.0).abs() < 1e-4, "descriptor {k}: squared norm {n2}");
        }
    }
    assert!(nonzero > d.len() / 2);
}

#[test]
fn root_sift_of_phow_output_equals_default_output() {
    let img = edge_image(80, 60, true);
    let mut phow = dense_sift(&img, 80, 60, &DsiftConfig::vl_phow());
    let rs = dense_sift(&img, 80, 60, &DsiftConfig::default());
    root_sift(&mut phow.descriptors, 1e-12);
    for (a, b) in phow.descriptors.iter().zip(&rs.descriptors) {
        assert!((a - b).abs() < 1e-6);
    }
    assert_eq!(descriptor_distance(&rs.descriptors[..128], &rs.descriptors[..128]), 0.0);
}

#[test]
fn uint8_descriptors_are_integers_in_range() {
    let img = edge_image(80, 60, false);
    let d = dense_sift(&img, 80, 60, &DsiftConfig::vl_phow());
    assert!(d.descriptors.iter().all(|&v| v == v.trunc() && (0.0..=255.0).contains(&v)));
}

#[test]
fn small_or_malformed_input_is_an_error_not_a_panic() {
    let cfg = DsiftConfig::default();
    // The frame is 3 * 8 + 1 = 25 pixels: 24 is too small, 25 gives one descriptor.
    let err = try_dense_sift(&[0.0; 24 * 30], 24, 30, &cfg).unwrap_err();
    assert_eq!(err, DsiftError::TooSmall { width: 24, height: 30, frame: 25 });
    assert!(dense_sift(&[0.0; 24 * 30], 24, 30, &cfg).is_empty());
    assert_eq!(dense_sift(&[0.0; 25 * 25], 25, 25, &cfg).len(), 1);
    assert!(dense_sift(&[], 0, 0, &cfg).is_empty());
    assert!(matches!(try_dense_sift(&[0.0; 10], 25, 25, &cfg), Err(DsiftError::BufferSize { .. })));
    let bad = DsiftConfig { step: 0, ..DsiftConfig::default() };
    assert!(matches!(try_dense_sift(&[0.0; 625], 25, 25, &bad), Err(DsiftError::InvalidConfig(_))));
}

#[test]
fn config_defaults_are_inlocs_and_unknown_fields_are_rejected() {
    let cfg = DsiftConfig::default();
    assert_eq!((cfg.bin_size, cfg.step), (8, 4));
    assert_eq!((cfg.magnif, cfg.window_size, cfg.contrast_threshold), (6.0, 1.5, 0.005));
    assert!(cfg.fast && cfg.smoothing && cfg.quantize_u8 && cfg.root_sift);
    let json = serde_json::to_string(&cfg).unwrap();
    assert_eq!(serde_json::from_str::<DsiftConfig>(&json).unwrap(), cfg);
    let partial: DsiftConfig = serde_json::from_str(r#"{"step": 2}"#).unwrap();
    assert_eq!(partial.step, 2);
    assert_eq!(partial.bin_size, 8);
    assert!(serde_json::from_str::<DsiftConfig>(r#"{"stpe": 2}"#).is_err());
    // The reference: vl_phow as MATLAB runs it by default, spelled in snake case.
    assert_eq!(cfg.reference, DsiftReference::VlPhow);
    assert!(json.contains(r#""reference":"vl_phow""#), "{json}");
    let c_api: DsiftConfig = serde_json::from_str(r#"{"reference": "c_api"}"#).unwrap();
    assert_eq!(c_api, DsiftConfig { root_sift: true, ..DsiftConfig::c_api() });
    assert!(serde_json::from_str::<DsiftConfig>(r#"{"reference": "matlab"}"#).is_err());
}

#[test]
fn both_references_give_the_same_geometry_and_nearly_the_same_descriptors() {
    // A textured image: the two computations round differently, so a few uint8 entries
    // differ by one or two (here 881 of 32,256 by one), and the frames are the same.
    let (w, h) = (96, 80);
    let img: Vec<f32> =
        (0..w * h).map(|i| (((i % w) * 7 + (i / w) * 13) % 23) as f32 / 23.0 + ((i % w) as f32 * 0.05).sin()).collect();
    let a = dense_sift(&img, w, h, &DsiftConfig::vl_phow());
    let b = dense_sift(&img, w, h, &DsiftConfig::c_api());
    assert_eq!((a.num_x, a.num_y, a.x0, a.y0, a.step), (b.num_x, b.num_y, b.x0, b.y0, b.step));
    let diffs: Vec<f32> = a.descriptors.iter().zip(&b.descriptors).map(|(x, y)| (x - y).abs()).collect();
    let differing = diffs.iter().filter(|&&d| d > 0.0).count();
    let max = diffs.iter().fold(0.0f32, |m, &d| m.max(d));
    assert!(differing > 0, "the references should not coincide");
    assert!(differing * 20 < diffs.len(), "{differing} of {} entries differ", diffs.len());
    eprintln!("{differing} of {} entries differ, max {max}", diffs.len());
    assert!(max <= 2.0, "max difference {max}");
}

#[test]
fn zscore_then_dsift_is_invariant_to_affine_intensity_changes() {
    let (w, h) = (64, 48);
    let base = edge_image(w, h, true);
    let mask = vec![true; w * h];
    let a = zscore_masked(&base, &mask);
    let brighter: Vec<f32> = base.iter().map(|v| 0.1 + 0.5 * v).collect();
    let b = zscore_masked(&brighter, &mask);
    let cfg = DsiftConfig::default();
    let (da, db) = (dense_sift(&a, w, h, &cfg), dense_sift(&b, w, h, &cfg));
    for k in 0..da.len() {
        let dist = descriptor_distance(da.descriptor(k).unwrap(), db.descriptor(k).unwrap());
        assert!(dist < 0.05, "descriptor {k}: distance {dist}");
    }
}
