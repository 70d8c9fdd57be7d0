//! Per-pixel ADE20K labels and camera-frame surface normals for photos, from user-supplied ONNX
//! models run by tract (pure Rust, CPU, single-threaded per image).
//!
//! The runtime is the cargo feature `onnx` (tract is about a third of a fresh build, for a stage
//! that is off unless `[predict]` names a model). Without it the configuration, the pre- and
//! postprocessing are all here, and [`Model::load`] fails with one line saying how to build with
//! it ([`ONNX_RUNTIME`] tells which build this is).
//!
//! Three pure steps around the network: [`preprocess`] (resize or letterbox to the model's input
//! size, channel order, `(p / pixel_scale − mean) / std`, NCHW), the model ([`Model::run`]), and
//! the postprocessing ([`labels_from_logits`], [`normals_from_output`]): the output region that
//! holds the photo is resampled bilinearly (half-pixel centres) to the working resolution, then
//! label = 1 + argmax over the 150 channels (ADE20K ids are 1-based, 0 = unlabelled), normals =
//! the configured axis mapping into the OpenCV camera frame (x right, y down, z forward),
//! renormalised (0 where the vector has no length).

mod kind;
#[cfg(feature = "onnx")]
mod model;
#[cfg(not(feature = "onnx"))]
mod no_runtime;
mod resample;

use serde::{Deserialize, Serialize};

pub use kind::{ModelKind, NodeTime};
#[cfg(feature = "onnx")]
pub use model::Model;
#[cfg(not(feature = "onnx"))]
pub use no_runtime::Model;

/// Whether this build has the ONNX runtime (the cargo feature `onnx`).
pub const ONNX_RUNTIME: bool = cfg!(feature = "onnx");

/// The one-line reason a configuration naming models cannot run in a build without the runtime.
pub fn no_runtime_message() -> String {
    "[predict] names an ONNX model, but this build has no ONNX runtime: build with \
     cargo build --release --features onnx (or make demo ONNX=1)"
        .to_string()
}
pub use resample::{OutputView, Placement, labels_from_logits, normals_from_output, placement, preprocess};

/// Number of ADE20K classes a segmentation model must output.
pub const NUM_CLASSES: usize = rp_core::ade20k::NUM_CLASSES as usize;

/// `[predict]`: which photos get predicted maps, and the two models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictConfig {
    /// Run the predict stage at all (off: `rp-predict` does nothing and no stage reads it).
    pub enabled: bool,
    /// Predicted maps replace labels/normals that come with the dataset (else they only fill in
    /// for photos that have none).
    pub replace_dataset: bool,
    /// Also predict labels for database cut-outs (query photos always).
    pub database_images: bool,
    /// The ADE20K segmentation model (`[predict.segmentation]`).
    pub segmentation: ModelConfig,
    /// The surface-normal model (`[predict.normals]`).
    pub normals: ModelConfig,
    /// How the normal model's output maps into the camera frame (`[predict.normals_frame]`).
    pub normals_frame: NormalsFrame,
}

/// Channel order of the model's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChannelOrder {
    Rgb,
    Bgr,
}

/// How a photo is brought to the model's input size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Resize {
    /// Bilinear resize to exactly the input size (aspect ratio not kept).
    Stretch,
    /// Keep the aspect ratio: scale until the photo fits, centre it, pad the rest with zeros
    /// (after normalisation, i.e. the mean colour); the padding is cropped off the output.
    Letterbox,
}

/// One model and its input preprocessing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// The `.onnx` file ("" = no model: nothing is predicted of this kind). A relative path is
    /// relative to the folder of the config file.
    pub model: String,
    /// Model input size in pixels (the model runs at exactly this size).
    pub input_width: usize,
    pub input_height: usize,
    pub channel_order: ChannelOrder,
    /// Pixel values are divided by this before mean/std (255 for models trained on 0..1).
    pub pixel_scale: f64,
    /// Per-channel mean and standard deviation, in input channel order.
    #[serde(deserialize_with = "per_channel")]
    pub mean: [f64; 3],
    #[serde(deserialize_with = "per_channel")]
    pub std: [f64; 3],
    pub resize: Resize,
    /// Whether a photo smaller than the input (in width or height) may be upsampled; when false
    /// such a photo is an error naming it.
    pub allow_upscale: bool,
}

/// Range of the normal model's output channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormalRange {
    /// Components in −1..1.
    Signed,
    /// Components in 0..1, decoded as `2v − 1` (normal maps stored as images).
    Unit,
}

/// The camera frame of a normal model's output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalsFrame {
    /// For each output channel, the OpenCV camera axis it is along and its sign ("+x", "-y",
    /// …); a model in the OpenGL convention (x right, y up, z backwards) is ["+x", "-y", "-z"].
    pub axes: [String; 3],
    pub range: NormalRange,
}

impl NormalsFrame {
    /// `(camera axis, sign)` of each output channel; every axis exactly once.
    pub fn mapping(&self) -> Result<[(usize, f32); 3], String> {
        let mut out = [(0, 1.0); 3];
        let mut seen = [false; 3];
        for (c, a) in self.axes.iter().enumerate() {
            let (sign, axis) = match a.as_bytes() {
                [b'+', ax] => (1.0, *ax),
                [b'-', ax] => (-1.0, *ax),
                _ => return Err(format!("axes: \"{a}\" is not one of +x, -x, +y, -y, +z, -z")),
            };
            let i = match axis {
                b'x' => 0,
                b'y' => 1,
                b'z' => 2,
                _ => return Err(format!("axes: \"{a}\" is not one of +x, -x, +y, -y, +z, -z")),
            };
            if seen[i] {
                return Err(format!("axes: {:?} names an axis twice", self.axes));
            }
            seen[i] = true;
            out[c] = (i, sign);
        }
        Ok(out)
    }
}

/// `mean` and `std`: exactly one value per input channel (3), whatever the array's length.
fn per_channel<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let v: Vec<f64> = Deserialize::deserialize(d)?;
    <[f64; 3]>::try_from(v.as_slice()).map_err(|_| {
        let n = v.len();
        let s = if n == 1 { "" } else { "s" };
        serde::de::Error::custom(format!("{n} value{s}, expected 3 (one per input channel, in channel_order)"))
    })
}

impl ModelConfig {
    /// Whether a model file is configured.
    pub fn configured(&self) -> bool {
        !self.model.is_empty()
    }

    /// Range checks; the message starts with the key.
    pub fn validate(&self) -> Result<(), String> {
        for (key, v) in [("input_width", self.input_width), ("input_height", self.input_height)] {
            if v == 0 {
                return Err(format!("{key}: the input size must be positive"));
            }
            if v > 8192 {
                return Err(format!("{key}: the input size must be at most 8192, got {v}"));
            }
        }
        if !(self.pixel_scale.is_finite() && self.pixel_scale > 0.0) {
            return Err(format!("pixel_scale: must be positive, got {}", self.pixel_scale));
        }
        if let Some(s) = self.std.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(format!("std: must be positive, got {s}"));
        }
        // The input as `preprocess` computes it (in f32), at the darkest and brightest pixel
        // (it is monotonic in the pixel value): every value must be finite.
        let scale = self.pixel_scale as f32;
        for c in 0..3 {
            let (mean, std) = (self.mean[c] as f32, self.std[c] as f32);
            for p in [0.0f32, 255.0] {
                let centred = p / scale - mean;
                if !centred.is_finite() {
                    return Err(format!(
                        "pixel_scale: {:?} makes pixel value {p} / pixel_scale not finite in float32",
                        self.pixel_scale
                    ));
                }
                if !(centred / std).is_finite() {
                    return Err(format!(
                        "std: {:?} (channel {c}) makes the normalised input (pixel / pixel_scale - mean) / std \
                         not finite in float32 for pixel value {p}",
                        self.std[c]
                    ));
                }
            }
        }
        Ok(())
    }
}

impl PredictConfig {
    /// Whether the stage is on and names at least one model (so it has work and needs the
    /// runtime).
    pub fn names_models(&self) -> bool {
        self.enabled && (self.segmentation.configured() || self.normals.configured())
    }

    /// Range checks of both models and the normal frame.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        self.segmentation.validate().map_err(|e| ("predict.segmentation", e))?;
        self.normals.validate().map_err(|e| ("predict.normals", e))?;
        self.normals_frame.mapping().map_err(|e| ("predict.normals_frame", e))?;
        Ok(())
    }
}

/// Why a model or a photo could not be used; every message names the model file or the photo.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    #[error("{path}: cannot read the model: {message}")]
    Read { path: String, message: String },
    #[error("{path}: not an ONNX model: {message}")]
    NotOnnx { path: String, message: String },
    #[error("{path}: {message}")]
    BadModel { path: String, message: String },
    #[error("{path}: the model failed on {photo}: {message}")]
    Run { path: String, photo: String, message: String },
    #[error("{photo}: {message}")]
    BadPhoto { photo: String, message: String },
    #[error("{path}: cannot load the model: {}", no_runtime_message())]
    NoRuntime { path: String },
}
