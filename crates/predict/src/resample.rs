//! The pure steps around the network: the photo into the model's input tensor, the output back
//! to the working resolution.

use rp_core::Grid;

use crate::{ChannelOrder, ModelConfig, NormalRange, PredictError, Resize};

/// Where the photo lies in the model input, in input pixels (the rest is padding).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub x0: usize,
    pub y0: usize,
    pub width: usize,
    pub height: usize,
    /// The model input size.
    pub input_width: usize,
    pub input_height: usize,
}

/// Bilinear taps along one axis: for each destination index, the two source indices and the
/// weight of the second, sampling the source span `[start, start + len)` (continuous, in source
/// pixels) at half-pixel centres, clamped to the source.
fn taps(dst: usize, src_len: usize, start: f64, len: f64) -> Vec<(usize, usize, f32)> {
    let last = src_len.saturating_sub(1) as f64;
    (0..dst)
        .map(|i| {
            let s = (start + (i as f64 + 0.5) * len / dst as f64 - 0.5).clamp(0.0, last);
            let i0 = s.floor() as usize;
            let i1 = (i0 + 1).min(src_len - 1);
            (i0, i1, (s - i0 as f64) as f32)
        })
        .collect()
}

/// Where a `w × h` photo goes in the model input under `cfg`'s resize policy; an error (the
/// reason) when the photo is smaller than the input and `allow_upscale` is off.
pub fn placement(w: usize, h: usize, cfg: &ModelConfig) -> Result<Placement, String> {
    let (iw, ih) = (cfg.input_width, cfg.input_height);
    if w == 0 || h == 0 {
        return Err(format!("empty photo {w}x{h}"));
    }
    let (sx, sy) = (iw as f64 / w as f64, ih as f64 / h as f64);
    let placement = match cfg.resize {
        Resize::Stretch => Placement { x0: 0, y0: 0, width: iw, height: ih, input_width: iw, input_height: ih },
        Resize::Letterbox => {
            let s = sx.min(sy);
            let pw = ((w as f64 * s).round() as usize).clamp(1, iw);
            let ph = ((h as f64 * s).round() as usize).clamp(1, ih);
            Placement { x0: (iw - pw) / 2, y0: (ih - ph) / 2, width: pw, height: ph, input_width: iw, input_height: ih }
        }
    };
    if !cfg.allow_upscale && (placement.width > w || placement.height > h) {
        return Err(format!(
            "photo {w}x{h} is smaller than the model input {iw}x{ih} (it would be upsampled to {}x{}; allow_upscale = false)",
            placement.width, placement.height
        ));
    }
    Ok(placement)
}

/// The photo as the model's input: `1 × 3 × input_height × input_width` (NCHW, row-major), each
/// value `(p / pixel_scale − mean[c]) / std[c]` in the configured channel order, padding 0.
/// `photo` names the photo in errors.
pub fn preprocess(rgb: &Grid<u8>, cfg: &ModelConfig, photo: &str) -> Result<(Vec<f32>, Placement), PredictError> {
    let bad = |message: String| PredictError::BadPhoto { photo: photo.to_string(), message };
    if rgb.channels != 3 {
        return Err(bad(format!("has {} channels, the model needs RGB", rgb.channels)));
    }
    if rgb.width == 0 || rgb.height == 0 || rgb.data.len() != rgb.width * rgb.height * 3 {
        return Err(bad(format!("empty or inconsistent image {}x{}", rgb.width, rgb.height)));
    }
    let (iw, ih, w, h) = (cfg.input_width, cfg.input_height, rgb.width, rgb.height);
    let placement = placement(w, h, cfg).map_err(bad)?;
    let xs = taps(placement.width, w, 0.0, w as f64);
    let ys = taps(placement.height, h, 0.0, h as f64);
    let src_channel = |c: usize| match cfg.channel_order {
        ChannelOrder::Rgb => c,
        ChannelOrder::Bgr => 2 - c,
    };
    let plane = iw * ih;
    let mut out = vec![0f32; 3 * plane];
    for c in 0..3 {
        let sc = src_channel(c);
        let (scale, mean, std) = (cfg.pixel_scale as f32, cfg.mean[c] as f32, cfg.std[c] as f32);
        let px = |x: usize, y: usize| rgb.data[(y * w + x) * 3 + sc] as f32;
        for (j, &(y0, y1, fy)) in ys.iter().enumerate() {
            let row = &mut out[c * plane + (placement.y0 + j) * iw + placement.x0..][..placement.width];
            for (o, &(x0, x1, fx)) in row.iter_mut().zip(&xs) {
                let top = px(x0, y0) + (px(x1, y0) - px(x0, y0)) * fx;
                let bottom = px(x0, y1) + (px(x1, y1) - px(x0, y1)) * fx;
                let v = top + (bottom - top) * fy;
                *o = (v / scale - mean) / std;
            }
        }
    }
    Ok((out, placement))
}

/// A `channels × oh × ow` output (batch 1, row-major) and where the photo lies in it.
#[derive(Clone, Copy, Debug)]
pub struct OutputView<'a> {
    pub data: &'a [f32],
    pub channels: usize,
    pub height: usize,
    pub width: usize,
}

/// Resamples each output channel's photo region to `width × height` and hands the planes to
/// `each(channel, plane)`, channel by channel.
fn resample_planes(
    out: &OutputView<'_>,
    at: &Placement,
    width: usize,
    height: usize,
    mut each: impl FnMut(usize, &[f32]) -> Result<(), String>,
) -> Result<(), String> {
    if out.data.len() != out.channels * out.height * out.width || out.height == 0 || out.width == 0 {
        return Err(format!(
            "output of {} values is not {}x{}x{}",
            out.data.len(),
            out.channels,
            out.height,
            out.width
        ));
    }
    // The photo region in output pixels: the output covers the input at its own resolution.
    let (kx, ky) = (out.width as f64 / at.input_width as f64, out.height as f64 / at.input_height as f64);
    let xs = taps(width, out.width, at.x0 as f64 * kx, at.width as f64 * kx);
    let ys = taps(height, out.height, at.y0 as f64 * ky, at.height as f64 * ky);
    let mut plane = vec![0f32; width * height];
    let stride = out.height * out.width;
    for c in 0..out.channels {
        let src = &out.data[c * stride..(c + 1) * stride];
        if let Some(v) = src.iter().find(|v| !v.is_finite()) {
            return Err(format!("output channel {c} holds {v}"));
        }
        for (j, &(y0, y1, fy)) in ys.iter().enumerate() {
            let (r0, r1) = (&src[y0 * out.width..][..out.width], &src[y1 * out.width..][..out.width]);
            for (o, &(x0, x1, fx)) in plane[j * width..(j + 1) * width].iter_mut().zip(&xs) {
                let top = r0[x0] + (r0[x1] - r0[x0]) * fx;
                let bottom = r1[x0] + (r1[x1] - r1[x0]) * fx;
                *o = top + (bottom - top) * fy;
            }
        }
        each(c, &plane)?;
    }
    Ok(())
}

/// ADE20K labels at `width × height` from class scores (logits or probabilities): the scores
/// resampled bilinearly, then 1 + the first channel of the largest score.
pub fn labels_from_logits(
    out: &OutputView<'_>,
    at: &Placement,
    width: usize,
    height: usize,
) -> Result<Grid<u16>, String> {
    let mut best = vec![f32::NEG_INFINITY; width * height];
    let mut label = vec![0u16; width * height];
    resample_planes(out, at, width, height, |c, plane| {
        for ((b, l), &v) in best.iter_mut().zip(label.iter_mut()).zip(plane) {
            if v > *b {
                *b = v;
                *l = c as u16 + 1;
            }
        }
        Ok(())
    })?;
    Grid::from_vec(width, height, 1, label).map_err(|e| e.to_string())
}

/// Camera-frame unit normals at `width × height` from a 3-channel output: resampled bilinearly,
/// decoded (`range`), channel `c` put on camera axis `mapping[c].0` times `mapping[c].1`,
/// renormalised; a vector shorter than 1e-6 becomes 0 (no normal).
pub fn normals_from_output(
    out: &OutputView<'_>,
    at: &Placement,
    width: usize,
    height: usize,
    range: NormalRange,
    mapping: [(usize, f32); 3],
) -> Result<Grid<f32>, String> {
    let mut n = vec![0f32; width * height * 3];
    resample_planes(out, at, width, height, |c, plane| {
        let (axis, sign) = mapping[c];
        for (p, &v) in plane.iter().enumerate() {
            let v = match range {
                NormalRange::Signed => v,
                NormalRange::Unit => 2.0 * v - 1.0,
            };
            n[p * 3 + axis] = sign * v;
        }
        Ok(())
    })?;
    for px in n.chunks_exact_mut(3) {
        let len = (px[0] * px[0] + px[1] * px[1] + px[2] * px[2]).sqrt();
        if len > 1e-6 {
            px.iter_mut().for_each(|v| *v /= len);
        } else {
            px.fill(0.0);
        }
    }
    Grid::from_vec(width, height, 3, n).map_err(|e| e.to_string())
}
