//! The library on the ONNX models of tests/models/ (made by tools/make_models.py; no python
//! needed here): known outputs of the tiny models, the SegFormer-architecture model against
//! onnxruntime's logits, and one-line errors naming the file for every bad input.

use std::path::{Path, PathBuf};

use rp_core::Grid;
use rp_predict::{ChannelOrder, Model, ModelConfig, ModelKind, NormalRange, NormalsFrame, PredictError, Resize};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models")
}

fn cfg(model: &Path, w: usize, h: usize) -> ModelConfig {
    ModelConfig {
        model: model.display().to_string(),
        input_width: w,
        input_height: h,
        channel_order: ChannelOrder::Rgb,
        pixel_scale: 255.0,
        mean: [0.5; 3],
        std: [0.5; 3],
        resize: Resize::Stretch,
        allow_upscale: true,
    }
}

/// Colour blocks side by side: (rgb, expected ADE20K id) of seg_tiny's centroids.
const BLOCKS: [([u8; 3], u16); 5] =
    [([255, 255, 255], 1), ([0, 0, 0], 4), ([255, 0, 0], 13), ([0, 0, 255], 6), ([0, 255, 0], 15)];

fn blocks(block_w: usize, h: usize) -> Grid<u8> {
    let w = block_w * BLOCKS.len();
    let mut g = Grid::filled(w, h, 3, 0u8);
    for y in 0..h {
        for x in 0..w {
            g.pixel_mut(x, y).copy_from_slice(&BLOCKS[x / block_w].0);
        }
    }
    g
}

#[test]
fn tiny_segmentation_gives_the_nearest_centroid_class() {
    let path = models().join("seg_tiny.onnx");
    let photo = blocks(12, 30);
    // At the photo's own size, stretched to a smaller input, and letterboxed into a square.
    for (iw, ih, resize) in [(60, 30, Resize::Stretch), (40, 20, Resize::Stretch), (64, 64, Resize::Letterbox)] {
        let mut c = cfg(&path, iw, ih);
        c.resize = resize;
        let m = Model::load(&path, &c, ModelKind::Segmentation).unwrap();
        assert_eq!(m.output_shape(), [1, 150, ih, iw]);
        let l = m.labels(&photo, "blocks").unwrap();
        assert_eq!((l.width, l.height, l.channels), (60, 30, 1));
        for y in 0..30 {
            for x in 0..60 {
                let (bx, id) = (x % 12, BLOCKS[x / 12].1);
                // Block borders blend two colours when the input is resampled.
                if (2..10).contains(&bx) || (iw, resize) == (60, Resize::Stretch) {
                    assert_eq!(l.at(x, y, 0), id, "{iw}x{ih} {resize:?} at ({x}, {y})");
                }
            }
        }
    }
}

#[test]
fn bgr_order_swaps_red_and_blue() {
    let path = models().join("seg_tiny.onnx");
    let mut c = cfg(&path, 60, 30);
    c.channel_order = ChannelOrder::Bgr;
    let m = Model::load(&path, &c, ModelKind::Segmentation).unwrap();
    let l = m.labels(&blocks(12, 30), "blocks").unwrap();
    assert_eq!(l.at(2 * 12 + 5, 10, 0), 6, "red photo pixels reach the model as blue");
    assert_eq!(l.at(3 * 12 + 5, 10, 0), 13);
}

#[test]
fn tiny_normals_are_mapped_to_the_camera_frame_and_unit() {
    let path = models().join("normals_tiny.onnx");
    let c = cfg(&path, 16, 12);
    let m = Model::load(&path, &c, ModelKind::Normals).unwrap();
    let mut photo = Grid::filled(32, 24, 3, 0u8);
    for p in photo.data.chunks_exact_mut(3) {
        p.copy_from_slice(&[255, 0, 128]);
    }
    // The model: out = (x_r, x_g, −2) with x = (p/255 − 0.5)/0.5, so (1, −1, −2).
    let len = 6f32.sqrt();
    for (axes, want) in [
        (["+x", "+y", "+z"], [1.0 / len, -1.0 / len, -2.0 / len]),
        (["+x", "-y", "-z"], [1.0 / len, 1.0 / len, 2.0 / len]),
        (["+z", "+x", "+y"], [-1.0 / len, -2.0 / len, 1.0 / len]),
    ] {
        let frame = NormalsFrame { axes: axes.map(String::from), range: NormalRange::Signed };
        let n = m.normals(&photo, &frame, "flat").unwrap();
        assert_eq!((n.width, n.height, n.channels), (32, 24, 3));
        for px in n.data.chunks_exact(3) {
            for k in 0..3 {
                assert!((px[k] - want[k]).abs() < 1e-5, "{axes:?}: {px:?} vs {want:?}");
            }
        }
    }
    // Unit range: v ↦ 2v − 1 before the mapping: (1, −3, −5)/√35.
    let frame = NormalsFrame { axes: ["+x", "+y", "+z"].map(String::from), range: NormalRange::Unit };
    let n = m.normals(&photo, &frame, "flat").unwrap();
    let l = 35f32.sqrt();
    assert!(
        (n.data[0] - 1.0 / l).abs() < 1e-5 && (n.data[1] + 3.0 / l).abs() < 1e-5 && (n.data[2] + 5.0 / l).abs() < 1e-5
    );
}

fn segformer_bytes() -> Vec<u8> {
    let z = std::fs::read(models().join("segformer_mini.onnx.zst")).unwrap();
    zstd::decode_all(&z[..]).unwrap()
}

/// The input make_models.py's reference_input builds, as a photo.
fn reference_photo(w: usize, h: usize) -> Grid<u8> {
    let mut g = Grid::filled(w, h, 3, 0u8);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                g.pixel_mut(x, y)[c] = ((7 * x + 13 * y + 29 * c) % 256) as u8;
            }
        }
    }
    g
}

#[test]
fn segformer_architecture_matches_onnxruntime() {
    let bytes = segformer_bytes();
    let c = cfg(Path::new("segformer_mini.onnx"), 48, 32);
    let m = Model::from_bytes(&bytes, "segformer_mini.onnx", &c, ModelKind::Segmentation).unwrap();
    assert_eq!(m.output_shape(), [1, 150, 8, 12]);
    let photo = reference_photo(48, 32);
    let (input, _) = rp_predict::preprocess(&photo, &c, "reference").unwrap();
    let got = m.run_raw(input.clone(), "reference").unwrap();
    let want: Vec<f32> = std::fs::read(models().join("segformer_mini.reference.f32"))
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0f32, |a, v| a.max(v.abs()));
    assert!(scale > 0.1, "reference logits are not all ~0 ({scale})");
    // Every logit, the top and left border included: there tract 0.21's Resize (linear,
    // half_pixel) extrapolated a negative source coordinate where onnxruntime clamps it (up to 0.6
    // off on the first 2 rows and 3 columns here, the stages being upsampled by 2, 4 and 6);
    // tract 0.23's matches onnxruntime's.
    let (mut worst, mut at) = (0f32, 0);
    for (i, (a, b)) in got.iter().zip(&want).enumerate() {
        if (a - b).abs() > worst {
            (worst, at) = ((a - b).abs(), i);
        }
    }
    let (k, y, x) = (at / 96, (at / 12) % 8, at % 12);
    assert!(
        worst <= 1e-4 * scale,
        "largest difference {worst} at channel {k}, row {y}, column {x} (logits up to {scale})"
    );
    eprintln!("tract vs onnxruntime: largest difference {worst} (logits up to {scale})");
    // Same bits on a second run and from another thread.
    assert_eq!(m.run_raw(input.clone(), "reference").unwrap(), got);
    let other = std::thread::scope(|s| s.spawn(|| m.run_raw(input, "reference").unwrap()).join().unwrap());
    assert_eq!(other, got);
    // Labels at a working resolution of another size: 1..=150, several classes.
    let l = m.labels(&reference_photo(63, 47), "reference").unwrap();
    assert!(l.data.iter().all(|&v| (1..=150).contains(&v)));
    let mut seen = l.data.clone();
    seen.sort();
    seen.dedup();
    assert!(seen.len() > 1, "one class everywhere: {seen:?}");
}

fn err_of(path: &Path, kind: ModelKind) -> String {
    let c = cfg(path, 16, 16);
    match Model::load(path, &c, kind) {
        Ok(_) => panic!("{} loaded", path.display()),
        Err(e) => e.to_string(),
    }
}

fn one_line_naming(msg: &str, file: &str) {
    assert!(!msg.contains('\n'), "one line: {msg}");
    assert!(msg.starts_with(file), "names {file} first: {msg}");
}

#[test]
fn wrong_channel_counts_are_one_line_errors_naming_the_file() {
    let p = models().join("seg_wrong_classes.onnx");
    let m = err_of(&p, ModelKind::Segmentation);
    one_line_naming(&m, &p.display().to_string());
    assert!(m.contains("10 channels") && m.contains("150"), "{m}");
    let p = models().join("normals_wrong_channels.onnx");
    let m = err_of(&p, ModelKind::Normals);
    one_line_naming(&m, &p.display().to_string());
    assert!(m.contains("4 channels") && m.contains("needs 3"), "{m}");
    // A segmentation model given as the normal model.
    let p = models().join("seg_tiny.onnx");
    let m = err_of(&p, ModelKind::Normals);
    assert!(m.contains("150 channels") && m.contains("needs 3"), "{m}");
}

#[test]
fn missing_and_non_onnx_files_are_one_line_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.onnx");
    let m = err_of(&missing, ModelKind::Segmentation);
    one_line_naming(&m, &missing.display().to_string());
    assert!(m.contains("cannot read"), "{m}");
    for (name, bytes) in [
        ("text.onnx", &b"this is not a model\nat all\n"[..]),
        ("empty.onnx", &b""[..]),
        ("png.onnx", &b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR\0\0\0\x01"[..]),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let m = err_of(&p, ModelKind::Segmentation);
        one_line_naming(&m, &p.display().to_string());
        assert!(m.contains("not an ONNX model"), "{name}: {m}");
    }
}

#[test]
fn a_photo_smaller_than_the_input_is_an_error_without_allow_upscale() {
    let path = models().join("seg_tiny.onnx");
    let mut c = cfg(&path, 64, 48);
    c.allow_upscale = false;
    let m = Model::load(&path, &c, ModelKind::Segmentation).unwrap();
    let e = m.labels(&blocks(10, 40), "queries/q1.png").unwrap_err();
    assert!(matches!(e, PredictError::BadPhoto { .. }));
    let msg = e.to_string();
    one_line_naming(&msg, "queries/q1.png");
    assert!(msg.contains("50x40") && msg.contains("64x48") && msg.contains("allow_upscale"), "{msg}");
    // Large enough (or letterboxed into a smaller input): fine.
    assert!(m.labels(&blocks(14, 48), "big").is_ok());
    c.resize = Resize::Letterbox;
    c.input_height = 40;
    let m = Model::load(&path, &c, ModelKind::Segmentation).unwrap();
    assert!(m.labels(&blocks(14, 50), "q").is_ok());
}

#[test]
fn bad_settings_and_frames_are_refused() {
    let path = models().join("seg_tiny.onnx");
    let mut c = cfg(&path, 0, 16);
    assert!(Model::load(&path, &c, ModelKind::Segmentation).unwrap_err().to_string().contains("input_width"));
    c.input_width = 16;
    c.std = [0.5, 0.0, 0.5];
    assert!(Model::load(&path, &c, ModelKind::Segmentation).unwrap_err().to_string().contains("std"));
    for axes in [["+x", "+x", "+z"], ["x", "+y", "+z"], ["+x", "+y", "+w"]] {
        let f = NormalsFrame { axes: axes.map(String::from), range: NormalRange::Signed };
        assert!(f.mapping().is_err(), "{axes:?}");
    }
}
