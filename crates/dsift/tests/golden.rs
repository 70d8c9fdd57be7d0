//! Agreement with VLFeat 0.9.21's C API ([`DsiftReference::CApi`]): compares rp-dsift with
//! golden data written by `tools/make_golden.sh` (VLFeat's vl_imsmooth_f + vl_dsift on the
//! row-major image, with vl_phow's settings). The default, `vl_phow` as MATLAB runs it, is
//! checked in `phow_golden.rs`. The layout and dispatch tests at the end cover both.
//!
//! Run with `--nocapture` to see the agreement figures.

use rp_dsift::{BLOCK_LANES, DESCRIPTOR_LEN, DenseDescriptors, DsiftConfig, DsiftReference, dense_sift};
use std::path::{Path, PathBuf};

/// Minimum fraction of uint8 entries that must equal VLFeat's exactly.
const MIN_EXACT_U8_FRACTION: f64 = 1.0;
/// Largest tolerated relative contrast difference.
const MAX_CONTRAST_REL_DIFF: f32 = 0.0;
/// Largest tolerated float-descriptor difference (descriptor scaled by 512, as vl_phow).
const MAX_FLOAT_ABS_DIFF: f32 = 0.0;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

struct Golden {
    width: usize,
    height: usize,
    input_kind: u32,
    num_x: usize,
    num_y: usize,
    row_stride: usize,
    flat_window: bool,
    first: (f64, f64),
    last: (f64, f64),
    contrast: Vec<f32>,
    descr: Vec<u8>,
    fdescr: Option<Vec<f32>>,
}

struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        a
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take(4).try_into().unwrap())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take(8).try_into().unwrap())
    }
    fn f32s(&mut self, n: usize) -> Vec<f32> {
        self.take(4 * n).chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
    }
}

fn load_golden(name: &str) -> Golden {
    let bytes = std::fs::read(data_dir().join(format!("{name}.golden"))).unwrap();
    let mut r = Reader(&bytes);
    assert_eq!(r.take(8), b"RPDSGLD1");
    let (width, height, input_kind) = (r.u32() as usize, r.u32() as usize, r.u32());
    let (num_x, num_y, row_stride) = (r.u32() as usize, r.u32() as usize, r.u32() as usize);
    let has_float = r.u32() == 1;
    let flat_window = r.u32() == 1;
    let first = (r.f64(), r.f64());
    let last = (r.f64(), r.f64());
    let n = num_x * num_y;
    let contrast = r.f32s(n);
    let kept = n.div_ceil(row_stride);
    let descr = r.take(kept * DESCRIPTOR_LEN).to_vec();
    let fdescr = has_float.then(|| r.f32s(kept * DESCRIPTOR_LEN));
    assert!(r.0.is_empty(), "trailing bytes in {name}");
    Golden { width, height, input_kind, num_x, num_y, row_stride, flat_window, first, last, contrast, descr, fdescr }
}

fn load_pgm(name: &str) -> (Vec<u8>, usize, usize) {
    let bytes = std::fs::read(data_dir().join(name)).unwrap();
    // "P5\n<w> <h>\n255\n" header written by vlfeat_golden.c
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(String::from_utf8(bytes[start..pos].to_vec()).unwrap());
    }
    assert_eq!(fields[0], "P5");
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    (bytes[pos + 1..pos + 1 + w * h].to_vec(), w, h)
}

fn input(pixels: &[u8], kind: u32) -> Vec<f32> {
    match kind {
        0 => pixels.iter().map(|&v| v as f32 / 255.0).collect(),
        1 => pixels.iter().map(|&v| (v as f32 - 120.0) / 50.0).collect(),
        k => panic!("unknown input kind {k}"),
    }
}

fn run(g: &Golden, pgm: &str, quantize_u8: bool) -> DenseDescriptors {
    let (pixels, w, h) = load_pgm(pgm);
    assert_eq!((w, h), (g.width, g.height));
    let cfg = DsiftConfig { fast: g.flat_window, quantize_u8, ..DsiftConfig::c_api() };
    dense_sift(&input(&pixels, g.input_kind), w, h, &cfg)
}

fn check(name: &str, pgm: &str) {
    let g = load_golden(name);
    let d = run(&g, pgm, true);
    assert_eq!((d.num_x, d.num_y), (g.num_x, g.num_y), "{name}: grid");
    let n = d.len();
    let (cx, cy) = d.centre(0);
    assert_eq!((cx as f64, cy as f64), g.first, "{name}: first centre");
    let (cx, cy) = d.centre(n - 1);
    assert_eq!((cx as f64, cy as f64), g.last, "{name}: last centre");

    let mut contrast_equal = 0;
    let mut contrast_rel = 0.0f32;
    for (a, b) in d.contrast.iter().zip(&g.contrast) {
        contrast_equal += (a.to_bits() == b.to_bits()) as usize;
        contrast_rel = contrast_rel.max((a - b).abs() / b.abs().max(f32::MIN_POSITIVE));
    }

    let (mut equal, mut total, mut max_diff) = (0usize, 0usize, 0u32);
    for (row, k) in (0..n).step_by(g.row_stride).enumerate() {
        let ours = d.descriptor(k).unwrap();
        let theirs = &g.descr[row * DESCRIPTOR_LEN..(row + 1) * DESCRIPTOR_LEN];
        for (&a, &b) in ours.iter().zip(theirs) {
            let diff = (a as i64 - b as i64).unsigned_abs() as u32;
            assert_eq!(a, a.trunc(), "{name}: quantised value {a} not an integer");
            max_diff = max_diff.max(diff);
            equal += (diff == 0) as usize;
            total += 1;
        }
    }
    let fraction = equal as f64 / total as f64;
    let nonzero = g.descr.iter().filter(|&&v| v != 0).count();
    // Guards against vacuous agreement (e.g. both sides all zero).
    assert!(nonzero * 10 > g.descr.len(), "{name}: golden data mostly zero");
    eprintln!(
        "{name}: {n} descriptors ({}x{}), {total} uint8 entries compared: \
         exact {:.6} ({equal}/{total}), max |diff| {max_diff}, {nonzero} non-zero; \
         contrast bit-equal {contrast_equal}/{n}, max rel diff {contrast_rel:e}",
        g.num_x, g.num_y, fraction
    );

    if let Some(fdescr) = &g.fdescr {
        let f = run(&g, pgm, false);
        let mut max_f = 0.0f32;
        let mut bit_equal = 0usize;
        for (row, k) in (0..n).step_by(g.row_stride).enumerate() {
            let ours = f.descriptor(k).unwrap();
            let theirs = &fdescr[row * DESCRIPTOR_LEN..(row + 1) * DESCRIPTOR_LEN];
            for (a, b) in ours.iter().zip(theirs) {
                max_f = max_f.max((a - b).abs());
                bit_equal += (a.to_bits() == b.to_bits()) as usize;
            }
        }
        eprintln!(
            "{name}: float descriptors (512 x, clamped at 255): max |diff| {max_f:e}, \
             bit-equal {bit_equal}/{total}"
        );
        assert!(max_f <= MAX_FLOAT_ABS_DIFF, "{name}: float drift {max_f}");
    }

    assert!(contrast_rel <= MAX_CONTRAST_REL_DIFF, "{name}: contrast drift {contrast_rel}");
    // Exact agreement: any uint8 difference at all is a drift.
    assert_eq!(max_diff, 0, "{name}: uint8 drift {max_diff}");
    assert!(fraction >= MIN_EXACT_U8_FRACTION, "{name}: only {fraction} of uint8 entries equal");
}

#[test]
fn indoor_504x378_unit_matches_vlfeat() {
    check("indoor_504x378_unit", "indoor_504x378.pgm");
}

#[test]
fn indoor_504x378_zscore_matches_vlfeat() {
    check("indoor_504x378_zscore", "indoor_504x378.pgm");
}

#[test]
fn indoor_131x97_unit_matches_vlfeat() {
    check("indoor_131x97_unit", "indoor_131x97.pgm");
}

#[test]
fn indoor_131x97_zscore_matches_vlfeat() {
    check("indoor_131x97_zscore", "indoor_131x97.pgm");
}

#[test]
fn indoor_131x97_gaussian_window_matches_vlfeat() {
    check("indoor_131x97_unit_gauss", "indoor_131x97.pgm");
}

/// The configurations the layout and dispatch tests run: both references, RootSIFT or uint8,
/// flat or Gaussian window.
fn configs() -> Vec<DsiftConfig> {
    let mut v = Vec::new();
    for reference in [DsiftReference::VlPhow, DsiftReference::CApi] {
        let base = DsiftConfig { reference, ..DsiftConfig::default() };
        v.push(base.clone());
        v.push(DsiftConfig { root_sift: false, ..base.clone() });
        v.push(DsiftConfig { fast: false, ..base });
    }
    v
}

#[test]
fn simd_dispatch_is_bit_identical_to_the_baseline_path() {
    let (pixels, w, h) = load_pgm("indoor_504x378.pgm");
    for cfg in configs() {
        let img = input(&pixels, 0);
        let a = dense_sift(&img, w, h, &cfg);
        let b = rp_dsift::try_dense_sift_baseline(&img, w, h, &cfg).unwrap();
        assert_eq!(a.contrast, b.contrast);
        assert!(a.descriptors.iter().zip(&b.descriptors).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}

#[test]
fn blocked_layout_holds_the_same_bits() {
    for pgm in ["indoor_504x378.pgm", "indoor_131x97.pgm"] {
        let (pixels, w, h) = load_pgm(pgm);
        for cfg in configs() {
            let img = input(&pixels, 1);
            let a = dense_sift(&img, w, h, &cfg);
            for b in [
                rp_dsift::try_dense_sift_blocked(&img, w, h, &cfg).unwrap(),
                rp_dsift::try_dense_sift_blocked_baseline(&img, w, h, &cfg).unwrap(),
            ] {
                assert_eq!(b.num_blocks() * BLOCK_LANES * DESCRIPTOR_LEN, b.blocks.len());
                let d = b.to_dense();
                assert_eq!((d.num_x, d.num_y, d.x0, d.y0, d.step), (a.num_x, a.num_y, a.x0, a.y0, a.step));
                assert!(d.contrast.iter().zip(&a.contrast).all(|(x, y)| x.to_bits() == y.to_bits()));
                assert_eq!(d.descriptors.len(), a.descriptors.len());
                assert!(d.descriptors.iter().zip(&a.descriptors).all(|(x, y)| x.to_bits() == y.to_bits()));
            }
        }
    }
}

#[test]
fn block_comparison_is_bit_identical_to_pairwise_comparison() {
    let (pixels, w, h) = load_pgm("indoor_131x97.pgm");
    let cfg = DsiftConfig::default();
    let img = input(&pixels, 1);
    let a = rp_dsift::try_dense_sift_blocked(&img, w, h, &cfg).unwrap();
    // The other side: the same image shifted by a few pixels.
    let shifted: Vec<f32> = (0..w * h).map(|i| img[(i + 3) % (w * h)]).collect();
    let b = rp_dsift::try_dense_sift_blocked(&shifted, w, h, &cfg).unwrap();
    let (da, db) = (a.to_dense(), b.to_dense());
    assert!(!a.len().is_multiple_of(BLOCK_LANES), "the test wants a partial last block");
    for blk in 0..a.num_blocks() {
        let (dist, dot) = rp_dsift::block_distances_and_dots(a.block(blk).unwrap(), b.block(blk).unwrap());
        for l in 0..BLOCK_LANES.min(a.len() - blk * BLOCK_LANES) {
            let k = blk * BLOCK_LANES + l;
            let (x, y) = (da.descriptor(k).unwrap(), db.descriptor(k).unwrap());
            assert_eq!(dist[l].to_bits(), rp_dsift::descriptor_distance(x, y).to_bits());
            assert_eq!(dot[l].to_bits(), rp_dsift::descriptor_dot(x, y).to_bits());
        }
    }
}

#[test]
fn streamed_blocks_hold_the_same_bits() {
    for pgm in ["indoor_504x378.pgm", "indoor_131x97.pgm"] {
        let (pixels, w, h) = load_pgm(pgm);
        for cfg in configs() {
            let (a, b) = (input(&pixels, 0), input(&pixels, 1));
            let (wa, wb) = (
                rp_dsift::try_dense_sift_blocked(&a, w, h, &cfg).unwrap(),
                rp_dsift::try_dense_sift_blocked(&b, w, h, &cfg).unwrap(),
            );
            let same = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
            // Padding lanes are unspecified: compare the lanes of real frames only.
            let lanes = |blk: usize| BLOCK_LANES.min(wa.len() - blk * BLOCK_LANES);
            let real = |v: &[f32], blk: usize| -> Vec<f32> {
                v.chunks_exact(BLOCK_LANES).flat_map(|row| row[..lanes(blk)].to_vec()).collect()
            };
            let mut seen = 0;
            let grid = rp_dsift::try_dense_sift_pair_blocks(&a, &b, w, h, &cfg, |blk, x, y| {
                assert_eq!(blk, seen);
                seen += 1;
                assert!(same(&real(x, blk), &real(wa.block(blk).unwrap(), blk)));
                assert!(same(&real(y, blk), &real(wb.block(blk).unwrap(), blk)));
            })
            .unwrap();
            assert_eq!(seen, wa.num_blocks());
            assert_eq!(
                (grid.num_x, grid.num_y, grid.x0, grid.y0, grid.step),
                (wa.num_x, wa.num_y, wa.x0, wa.y0, wa.step)
            );
            let mut seen = 0;
            rp_dsift::try_dense_sift_blocks(&b, w, h, &cfg, |blk, y| {
                seen += 1;
                assert!(same(&real(y, blk), &real(wb.block(blk).unwrap(), blk)));
            })
            .unwrap();
            assert_eq!(seen, wb.num_blocks());
        }
    }
}
