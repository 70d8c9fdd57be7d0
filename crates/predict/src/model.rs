//! Loading and running one ONNX model with tract.

use std::path::Path;

use rp_core::Grid;
use tract_onnx::prelude::*;

use crate::kind::{ModelKind, NodeTime};
use crate::resample::{OutputView, labels_from_logits, normals_from_output, preprocess};
use crate::{ModelConfig, NormalsFrame, PredictError};

/// An ONNX model optimised for its configured input size, ready to run on photos.
pub struct Model {
    path: String,
    kind: ModelKind,
    cfg: ModelConfig,
    /// blake3 of the model file's bytes (what fingerprints hash).
    hash: [u8; 32],
    output_shape: [usize; 4],
    plan: Arc<TypedSimplePlan>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("kind", &self.kind)
            .field("output_shape", &self.output_shape)
            .finish_non_exhaustive()
    }
}

/// A tract error on one line.
fn one_line(e: &TractError) -> String {
    let s = format!("{e:#}");
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

impl Model {
    /// Reads, checks and optimises the model at `path` for `cfg`'s input size.
    pub fn load(path: &Path, cfg: &ModelConfig, kind: ModelKind) -> Result<Model, PredictError> {
        let name = path.display().to_string();
        let bytes =
            std::fs::read(path).map_err(|e| PredictError::Read { path: name.clone(), message: e.to_string() })?;
        Self::from_bytes(&bytes, &name, cfg, kind)
    }

    /// [`Model::load`] from the file's bytes; `name` names it in errors.
    pub fn from_bytes(bytes: &[u8], name: &str, cfg: &ModelConfig, kind: ModelKind) -> Result<Model, PredictError> {
        let bad = |message: String| PredictError::BadModel { path: name.to_string(), message };
        let not_onnx = |message: String| PredictError::NotOnnx { path: name.to_string(), message };
        cfg.validate().map_err(bad)?;
        if bytes.is_empty() {
            return Err(not_onnx("the file is empty".into()));
        }
        let hash = *blake3::hash(bytes).as_bytes();
        let mut model = tract_onnx::onnx().model_for_read(&mut &bytes[..]).map_err(|e| not_onnx(one_line(&e)))?;
        let inputs = model.input_outlets().map_err(|e| not_onnx(one_line(&e)))?.len();
        let outputs = model.output_outlets().map_err(|e| not_onnx(one_line(&e)))?.len();
        if inputs != 1 || outputs == 0 {
            return Err(not_onnx(format!(
                "a graph with {inputs} inputs and {outputs} outputs (need one image input and an output)"
            )));
        }
        let (iw, ih) = (cfg.input_width, cfg.input_height);
        model = model
            .with_input_fact(0, f32::fact([1, 3, ih, iw]).into())
            .map_err(|e| bad(format!("input 1x3x{ih}x{iw}: {}", one_line(&e))))?;
        let typed =
            model.into_optimized().map_err(|e| bad(format!("cannot run at input 1x3x{ih}x{iw}: {}", one_line(&e))))?;
        let fact = typed.output_fact(0).map_err(|e| bad(one_line(&e)))?;
        let shape: Option<Vec<usize>> = fact.shape.as_concrete().map(<[usize]>::to_vec);
        let output_shape = match shape.as_deref() {
            Some(&[1, c, h, w]) if h > 0 && w > 0 => [1, c, h, w],
            _ => {
                return Err(bad(format!(
                    "output {:?} at input 1x3x{ih}x{iw} is not 1 x {} x H x W",
                    fact.shape,
                    kind.channels()
                )));
            }
        };
        if output_shape[1] != kind.channels() {
            return Err(bad(format!(
                "output has {} channels, a {} model needs {} ({}): output {}x{}x{}x{}",
                output_shape[1],
                match kind {
                    ModelKind::Segmentation => "segmentation",
                    ModelKind::Normals => "normal",
                },
                kind.channels(),
                kind.what(),
                output_shape[0],
                output_shape[1],
                output_shape[2],
                output_shape[3]
            )));
        }
        let plan = typed.into_runnable().map_err(|e| bad(one_line(&e)))?;
        Ok(Model { path: name.to_string(), kind, cfg: cfg.clone(), hash, output_shape, plan })
    }

    /// blake3 of the model file.
    pub fn content_hash(&self) -> [u8; 32] {
        self.hash
    }

    /// `[1, channels, height, width]` of the output at the configured input size.
    pub fn output_shape(&self) -> [usize; 4] {
        self.output_shape
    }

    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// Checks that a `w × h` photo can be fed to this model (its resize policy); the error names
    /// the photo and the model file.
    pub fn check_photo(&self, w: usize, h: usize, photo: &str) -> Result<(), PredictError> {
        crate::resample::placement(w, h, &self.cfg).map(|_| ()).map_err(|m| PredictError::BadPhoto {
            photo: photo.to_string(),
            message: format!("{m} for model {}", self.path),
        })
    }

    /// The model's raw output for a preprocessed input (`1 × 3 × H × W`); `photo` names it in
    /// errors.
    pub fn run_raw(&self, input: Vec<f32>, photo: &str) -> Result<Vec<f32>, PredictError> {
        self.run_inner(input, photo, None)
    }

    /// [`Model::run_raw`] that also times every node of the optimised graph: one entry per node
    /// in evaluation order (for the speed bench's per-operator profile).
    pub fn run_raw_timed(&self, input: Vec<f32>, photo: &str) -> Result<(Vec<f32>, Vec<NodeTime>), PredictError> {
        let mut times = Vec::new();
        let out = self.run_inner(input, photo, Some(&mut times))?;
        Ok((out, times))
    }

    fn run_inner(
        &self,
        input: Vec<f32>,
        photo: &str,
        times: Option<&mut Vec<NodeTime>>,
    ) -> Result<Vec<f32>, PredictError> {
        let run_err =
            |message: String| PredictError::Run { path: self.path.clone(), photo: photo.to_string(), message };
        let (iw, ih) = (self.cfg.input_width, self.cfg.input_height);
        let t = Tensor::from_shape(&[1, 3, ih, iw], &input).map_err(|e| run_err(one_line(&e)))?;
        let out = match times {
            None => self.plan.run(tvec!(t.into())),
            Some(times) => tract_onnx::tract_core::plan::SimpleState::new(&self.plan).and_then(|mut state| {
                state.run_plan_with_eval(tvec!(t.into()), |ctx, op_state, node, inputs| {
                    let start = std::time::Instant::now();
                    let r = tract_onnx::tract_core::plan::eval(ctx, op_state, node, inputs);
                    times.push(NodeTime {
                        node: node.name.clone(),
                        op: node.op().name().to_string(),
                        time: start.elapsed(),
                    });
                    r
                })
            }),
        }
        .map_err(|e| run_err(one_line(&e)))?;
        let o = out[0].cast_to::<f32>().map_err(|e| run_err(one_line(&e)))?;
        if o.shape() != self.output_shape {
            return Err(run_err(format!("output shape {:?}, expected {:?}", o.shape(), self.output_shape)));
        }
        let plain = o.try_as_plain_ram().map_err(|e| run_err(one_line(&e)))?;
        Ok(plain.as_slice::<f32>().map_err(|e| run_err(one_line(&e)))?.to_vec())
    }

    fn run_view<T>(
        &self,
        rgb: &Grid<u8>,
        photo: &str,
        post: impl FnOnce(&OutputView<'_>, &crate::Placement) -> Result<T, String>,
    ) -> Result<T, PredictError> {
        self.check_photo(rgb.width, rgb.height, photo)?;
        let (input, at) = preprocess(rgb, &self.cfg, photo)?;
        let raw = self.run_raw(input, photo)?;
        let [_, c, h, w] = self.output_shape;
        let view = OutputView { data: &raw, channels: c, height: h, width: w };
        post(&view, &at).map_err(|message| PredictError::Run {
            path: self.path.clone(),
            photo: photo.to_string(),
            message,
        })
    }

    /// ADE20K labels (1..=150) at the photo's resolution (a segmentation model).
    pub fn labels(&self, rgb: &Grid<u8>, photo: &str) -> Result<Grid<u16>, PredictError> {
        self.expect(ModelKind::Segmentation)?;
        self.run_view(rgb, photo, |v, at| labels_from_logits(v, at, rgb.width, rgb.height))
    }

    /// Camera-frame unit normals (0 = none) at the photo's resolution (a normal model).
    pub fn normals(&self, rgb: &Grid<u8>, frame: &NormalsFrame, photo: &str) -> Result<Grid<f32>, PredictError> {
        self.expect(ModelKind::Normals)?;
        let mapping = frame.mapping().map_err(|message| PredictError::BadModel {
            path: self.path.clone(),
            message: format!("normals_frame {message}"),
        })?;
        self.run_view(rgb, photo, |v, at| normals_from_output(v, at, rgb.width, rgb.height, frame.range, mapping))
    }

    fn expect(&self, kind: ModelKind) -> Result<(), PredictError> {
        if self.kind != kind {
            return Err(PredictError::BadModel {
                path: self.path.clone(),
                message: format!("loaded as a {:?} model, used as a {kind:?} model", self.kind),
            });
        }
        Ok(())
    }
}
