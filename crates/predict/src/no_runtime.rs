//! [`Model`] in a build without the ONNX runtime (the cargo feature `onnx` off): no model can be
//! loaded, and loading one says how to build with the runtime. The type has no values, so every
//! other method is unreachable by construction.

use std::path::Path;

use rp_core::Grid;

use crate::kind::ModelKind;
use crate::{ModelConfig, NormalsFrame, PredictError};

/// An ONNX model; this build cannot load one (see [`Model::load`]).
#[derive(Debug)]
pub enum Model {}

impl Model {
    /// Always an error naming the model and the build that can load it.
    pub fn load(path: &Path, cfg: &ModelConfig, kind: ModelKind) -> Result<Model, PredictError> {
        Self::from_bytes(&[], &path.display().to_string(), cfg, kind)
    }

    /// Always an error naming the model and the build that can load it.
    pub fn from_bytes(_bytes: &[u8], name: &str, _cfg: &ModelConfig, _kind: ModelKind) -> Result<Model, PredictError> {
        Err(PredictError::NoRuntime { path: name.to_string() })
    }

    pub fn content_hash(&self) -> [u8; 32] {
        match *self {}
    }

    pub fn output_shape(&self) -> [usize; 4] {
        match *self {}
    }

    pub fn kind(&self) -> ModelKind {
        match *self {}
    }

    pub fn check_photo(&self, _w: usize, _h: usize, _photo: &str) -> Result<(), PredictError> {
        match *self {}
    }

    pub fn labels(&self, _rgb: &Grid<u8>, _photo: &str) -> Result<Grid<u16>, PredictError> {
        match *self {}
    }

    pub fn normals(&self, _rgb: &Grid<u8>, _frame: &NormalsFrame, _photo: &str) -> Result<Grid<f32>, PredictError> {
        match *self {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ChannelOrder, Resize};

    #[test]
    fn loading_a_model_without_the_runtime_names_it_and_the_build() {
        let cfg = ModelConfig {
            model: "models/seg.onnx".into(),
            input_width: 512,
            input_height: 512,
            channel_order: ChannelOrder::Rgb,
            pixel_scale: 255.0,
            mean: [0.5; 3],
            std: [0.5; 3],
            resize: Resize::Stretch,
            allow_upscale: true,
        };
        let e = Model::load(Path::new("models/seg.onnx"), &cfg, ModelKind::Segmentation).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("models/seg.onnx: ") && msg.contains("--features onnx"), "{msg}");
        assert!(!msg.contains('\n'));
    }
}
