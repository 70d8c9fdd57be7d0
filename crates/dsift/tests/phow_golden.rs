//! Agreement with `vl_phow` itself: compares the default configuration with fixtures written by
//! VLFeat 0.9.21's `vl_phow(I, 'sizes', 8, 'step', 4)` under Octave (`tools/make_golden_phow.sh`,
//! driver `tools/phow_golden.m`; no Octave needed here).
//!
//! Mapping checked here: `vl_phow` frame `m` at 1-based `(x, y)` is our frame
//! `k = j * num_x + i` centred at 0-based `(x - 1, y - 1) = (x0 + i step, y0 + j step)`
//! (`vl_phow` lists frames with y varying fastest, `m = i * num_y + j`); its descriptor row
//! `1 + (biny * 4 + binx) * 8 + t` is our entry `(biny * 4 + binx) * 8 + t` (the `vl_dsift` MEX
//! transposes VLFeat's descriptors back to MATLAB's image axes, which are ours); its frame row
//! 3 (the contrast) is our `contrast[k]`.
//!
//! Run with `--nocapture` to see the agreement figures.

use rp_dsift::{DESCRIPTOR_LEN, DenseDescriptors, DsiftConfig, DsiftReference, dense_sift, root_sift};
use std::path::{Path, PathBuf};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

/// One `.phow` fixture (layout in `tools/phow_golden.m`).
struct Fixture {
    width: usize,
    height: usize,
    image: Vec<f32>,
    /// `vl_phow` ran with 'fast', false (the Gaussian window).
    gaussian_window: bool,
    /// `vl_phow` ran with 'floatdescriptors', true.
    float_descriptors: bool,
    /// 0-based `(x, y)` of every frame, in `vl_phow`'s order.
    frames: Vec<(usize, usize)>,
    contrast: Vec<f32>,
    stride: usize,
    /// Descriptors of frames `0, stride, 2 stride, ...` (uint8 values, or floats).
    descr: Vec<f32>,
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        assert!(n <= self.0.len(), "fixture truncated");
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
    fn u32(&mut self) -> usize {
        u32::from_le_bytes(self.take(4).try_into().unwrap()) as usize
    }
    fn u16(&mut self) -> usize {
        u16::from_le_bytes(self.take(2).try_into().unwrap()) as usize
    }
    fn f32s(&mut self, n: usize) -> Vec<f32> {
        self.take(4 * n).chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
    }
}

fn load_pgm(name: &str) -> (Vec<u8>, usize, usize) {
    let bytes = std::fs::read(data_dir().join(name)).unwrap();
    let text = String::from_utf8_lossy(&bytes[..32.min(bytes.len())]).into_owned();
    let fields: Vec<&str> = text.split_ascii_whitespace().take(4).collect();
    assert_eq!(fields[0], "P5");
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    (bytes[bytes.len() - w * h..].to_vec(), w, h)
}

fn load(name: &str, pgm: &str) -> Fixture {
    let bytes = std::fs::read(data_dir().join(format!("{name}.phow"))).unwrap();
    let mut r = Reader(&bytes);
    assert_eq!(r.take(8), b"RPPHOW01");
    let (width, height, kind, options) = (r.u32(), r.u32(), r.u32(), r.u32());
    let (gaussian_window, float_descriptors) = (options & 1 != 0, options & 2 != 0);
    let image = match kind {
        0 | 1 => {
            let (pixels, w, h) = load_pgm(pgm);
            assert_eq!((w, h), (width, height));
            // The same single-precision operations as the driver: single(P) / 255 and
            // (single(P) - 120) / 50, each correctly rounded.
            if kind == 0 {
                pixels.iter().map(|&v| v as f32 / 255.0).collect()
            } else {
                pixels.iter().map(|&v| (v as f32 - 120.0) / 50.0).collect()
            }
        }
        2 => r.f32s(width * height),
        k => panic!("{name}: unknown input kind {k}"),
    };
    let (n, stride) = (r.u32(), r.u32());
    let frames = (0..n).map(|_| (r.u16(), r.u16())).collect();
    let contrast = r.f32s(n);
    let len = n.div_ceil(stride) * DESCRIPTOR_LEN;
    let descr = if float_descriptors { r.f32s(len) } else { r.take(len).iter().map(|&v| v as f32).collect() };
    assert!(r.0.is_empty(), "{name}: trailing bytes");
    Fixture { width, height, image, gaussian_window, float_descriptors, frames, contrast, stride, descr }
}

/// Our frame index for each `vl_phow` frame, checking the geometry on the way.
fn frame_map(name: &str, f: &Fixture, d: &DenseDescriptors) -> Vec<usize> {
    assert_eq!(f.frames.len(), d.len(), "{name}: number of frames");
    f.frames
        .iter()
        .enumerate()
        .map(|(m, &(x, y))| {
            let (i, j) = ((x - d.x0) / d.step, (y - d.y0) / d.step);
            let k = j * d.num_x + i;
            assert_eq!(d.centre(k), (x, y), "{name}: vl_phow frame {m} at ({x}, {y}) is off our grid");
            assert!(i < d.num_x && j < d.num_y, "{name}: frame {m} outside our grid");
            assert_eq!(m, i * d.num_y + j, "{name}: vl_phow frame order");
            k
        })
        .collect()
}

/// Bit-equal entries of `d` and the fixture's descriptors, the number compared, and the
/// largest difference.
fn equal_entries(f: &Fixture, d: &DenseDescriptors, map: &[usize]) -> (usize, usize, f32) {
    let (mut equal, mut total, mut max) = (0, 0, 0.0f32);
    for (row, m) in (0..f.frames.len()).step_by(f.stride).enumerate() {
        let ours = d.descriptor(map[m]).unwrap();
        let theirs = &f.descr[row * DESCRIPTOR_LEN..(row + 1) * DESCRIPTOR_LEN];
        for (&a, &b) in ours.iter().zip(theirs) {
            if !f.float_descriptors {
                assert_eq!(a, a.trunc(), "quantised value {a} not an integer");
            }
            equal += (a.to_bits() == b.to_bits()) as usize;
            total += 1;
            max = max.max((a - b).abs());
        }
    }
    (equal, total, max)
}

fn check(name: &str, pgm: &str) {
    let f = load(name, pgm);
    assert_eq!(DsiftConfig::vl_phow(), DsiftConfig { root_sift: false, ..DsiftConfig::default() });
    assert_eq!(DsiftConfig::default().reference, DsiftReference::VlPhow);
    let cfg = DsiftConfig { fast: !f.gaussian_window, quantize_u8: !f.float_descriptors, ..DsiftConfig::vl_phow() };
    let d = dense_sift(&f.image, f.width, f.height, &cfg);
    let map = frame_map(name, &f, &d);

    // Contrast: vl_phow's frame norm, a float stored in a double.
    let (mut contrast_equal, mut contrast_rel) = (0, 0.0f32);
    for (m, &theirs) in f.contrast.iter().enumerate() {
        let ours = d.contrast[map[m]];
        contrast_equal += (ours.to_bits() == theirs.to_bits()) as usize;
        contrast_rel = contrast_rel.max((ours - theirs).abs() / theirs.abs().max(f32::MIN_POSITIVE));
    }

    let (equal, total, _) = equal_entries(&f, &d, &map);
    let nonzero = f.descr.iter().filter(|&&v| v != 0.0).count();
    // Guards against vacuous agreement (e.g. both sides all zero).
    assert!(nonzero * 10 > f.descr.len(), "{name}: fixture mostly zero");
    let zeroed = f.contrast.iter().filter(|&&c| (c as f64) < cfg.contrast_threshold).count();

    // The C-API computation on the same image, for contrast: the fixtures tell the two apart.
    let c_api = dense_sift(&f.image, f.width, f.height, &DsiftConfig { reference: DsiftReference::CApi, ..cfg });
    let (c_equal, _, c_max) = equal_entries(&f, &c_api, &map);

    eprintln!(
        "{name}: {} x {}, {} frames (frames equal), {} descriptors compared: entries equal \
         {equal}/{total} ({nonzero} non-zero, {zeroed} frames below the contrast threshold){}; \
         contrast bit-equal {contrast_equal}/{}, max rel diff {contrast_rel:e}; \
         the C-API computation differs in {} entries (max {c_max})",
        f.width,
        f.height,
        d.len(),
        total / DESCRIPTOR_LEN,
        match (f.gaussian_window, f.float_descriptors) {
            (true, _) => " [Gaussian window]",
            (_, true) => " [float descriptors, bit-equal]",
            _ => "",
        },
        d.len(),
        total - c_equal
    );
    assert_eq!(equal, total, "{name}: {} descriptor entries differ from vl_phow", total - equal);
    assert_eq!(contrast_equal, d.len(), "{name}: contrast differs (max rel {contrast_rel:e})");
    assert!(c_equal < total, "{name}: the fixture does not tell vl_phow from the C API");

    if cfg != DsiftConfig::vl_phow() {
        return;
    }
    // The default configuration is these descriptors followed by RootSIFT (which divides by
    // a reciprocal product rather than `root_sift`'s quotient: a last-bit difference at most).
    let mut want = d.descriptors.clone();
    root_sift(&mut want, DsiftConfig::default().root_sift_eps);
    let got = dense_sift(&f.image, f.width, f.height, &DsiftConfig::default());
    assert_eq!(got.contrast, d.contrast);
    assert_eq!(got.descriptors.len(), want.len());
    assert!(got.descriptors.iter().zip(&want).all(|(a, b)| (a - b).abs() <= 1e-6), "{name}: RootSIFT");
}

#[test]
fn indoor_504x378_unit_matches_vl_phow() {
    check("indoor_504x378_unit", "indoor_504x378.pgm");
}

#[test]
fn indoor_504x378_affine_matches_vl_phow() {
    check("indoor_504x378_affine", "indoor_504x378.pgm");
}

#[test]
fn indoor_131x97_unit_matches_vl_phow() {
    check("indoor_131x97_unit", "indoor_131x97.pgm");
}

#[test]
fn indoor_131x97_masked_normalisation_matches_vl_phow() {
    let f = load("indoor_131x97_masked", "indoor_131x97.pgm");
    // InLoc's normalisation: negative values, and exact zeros outside the mask.
    assert!(f.image.iter().any(|&v| v < -1.0));
    let zeros = f.image.iter().filter(|&&v| v == 0.0).count();
    assert!(zeros * 10 > f.image.len() && zeros * 2 < f.image.len(), "{zeros} zero pixels");
    check("indoor_131x97_masked", "indoor_131x97.pgm");
}

#[test]
fn indoor_131x97_gaussian_window_matches_vl_phow() {
    check("indoor_131x97_unit_gauss", "indoor_131x97.pgm");
}

#[test]
fn indoor_131x97_masked_float_descriptors_match_vl_phow() {
    check("indoor_131x97_masked_float", "indoor_131x97.pgm");
}
