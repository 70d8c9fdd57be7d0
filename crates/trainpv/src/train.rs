//! Training (Adam on the cross-entropy of paper eq. 11), evaluation, scoring and model (de)serialisation.

use std::collections::HashMap;

#[cfg(feature = "candle-reference")]
use candle_core::{DType, Device, Tensor};
#[cfg(feature = "candle-reference")]
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Backend, SelectionMetric, TrainConfig};
use crate::error::{Result, TrainPvError, shape_err};
use crate::fast::{Adam, FastNet, MapInput, QueryInput};
#[cfg(feature = "candle-reference")]
use crate::loss::cross_entropy_tensor;
use crate::loss::{cross_entropy, target_distribution, top1_correct};
#[cfg(feature = "candle-reference")]
use crate::model::{ScoreNet, maps_to_tensors};
use crate::net::{HostTensor, read_safetensors};
use crate::similarity::SimilarityMap;

/// Layout version of [`TrainedModel::to_safetensors_bytes`]; bump on any change.
pub const MODEL_FORMAT_VERSION: u32 = 1;
/// `format` field of a serialised model's metadata.
pub const MODEL_FORMAT_NAME: &str = "rp-trainpv-scorenet";
/// The single safetensors metadata key of a serialised model.
pub const MODEL_METADATA_KEY: &str = "trainpv";

/// What a serialised model carries besides its tensors (as JSON under [`MODEL_METADATA_KEY`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMetadata {
    pub format: String,
    pub format_version: u32,
    pub config: TrainConfig,
    /// Channels of the network's input (1: TrainPV's cosine map; models written before extra
    /// channels existed have none recorded and read as 1).
    #[serde(default = "one")]
    pub input_channels: usize,
    pub best_epoch: usize,
    pub history: Vec<EpochReport>,
}

fn one() -> usize {
    1
}

/// Salts of the validation-split and shuffle RNG streams, so that they differ
/// from the weight-initialisation stream seeded with the same `seed`.
const SPLIT_SALT: u64 = 0x5EED_0000_5B11_7000;
const SHUFFLE_SALT: u64 = 0x5EED_0000_5AFF_1E00;

/// One candidate pose of a query: its similarity map and its reprojection error `r_i` (pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub map: SimilarityMap,
    pub reprojection_error_px: f64,
}

/// One training query: its candidates (all maps of one query share a size).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QueryExample {
    pub candidates: Vec<Candidate>,
}

/// A set of training (or validation) queries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainSet {
    pub queries: Vec<QueryExample>,
}

/// Numbers reported after each epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochReport {
    /// 1-based epoch number.
    pub epoch: usize,
    /// Mean per-query loss over the epoch's training steps (each measured before its update).
    pub train_loss: f64,
    /// Mean per-query loss on the validation set after the epoch (None without validation).
    pub val_loss: Option<f64>,
    /// Fraction of validation queries whose top-scoring candidate has the minimal `r`.
    pub val_top1: Option<f64>,
    /// Whether this epoch is the best so far by the selection metric.
    pub is_best: bool,
}

/// A trained scorer: the kept (best) network, the config it was trained with and its history.
/// Its input channel count is the maps': [`TrainedModel::input_channels`].
#[derive(Debug)]
pub struct TrainedModel {
    pub config: TrainConfig,
    /// Epoch whose weights are kept (0 = the initial weights, when no epoch ran).
    pub best_epoch: usize,
    pub history: Vec<EpochReport>,
    #[cfg(feature = "candle-reference")]
    net: ScoreNet,
    fast: FastNet,
}

/// A query ready for training: pooled, zero-masked maps (host f32) and, for the candle backend,
/// the same as tensors.
struct Prepared {
    height: usize,
    width: usize,
    values: Vec<Vec<f32>>,
    valid: Vec<Option<Vec<f32>>>,
    target: Vec<f64>,
    reprojection_errors_px: Vec<f64>,
    #[cfg(feature = "candle-reference")]
    candle: Option<CandleQuery>,
}

#[cfg(feature = "candle-reference")]
struct CandleQuery {
    maps: Tensor,
    mask: Option<Tensor>,
    target: Tensor,
}

impl Prepared {
    fn inputs(&self) -> Vec<MapInput<'_>> {
        self.values
            .iter()
            .zip(&self.valid)
            .map(|(v, m)| MapInput { height: self.height, width: self.width, values: v, valid: m.as_deref() })
            .collect()
    }
}

/// The network input of one map: pooled by `cfg.map_pool`, invalid pixels zeroed, mask as 0/1.
fn network_input(map: &SimilarityMap, cfg: &TrainConfig) -> Result<SimilarityMap> {
    map.avg_pooled(cfg.map_pool)
}

/// Input channels of a set's maps (those of its first candidate; `None` for an empty set).
fn set_channels(set: &TrainSet) -> Option<usize> {
    set.queries.iter().flat_map(|q| q.candidates.first()).map(|c| c.map.channels()).next()
}

fn prepare(set: &TrainSet, cfg: &TrainConfig, channels: usize, what: &str) -> Result<Vec<Prepared>> {
    set.queries
        .iter()
        .enumerate()
        .map(|(qi, q)| {
            if q.candidates.is_empty() {
                return Err(TrainPvError::Invalid(format!("{what} query {qi} has no candidates")));
            }
            let ctx = |e: TrainPvError| TrainPvError::Invalid(format!("{what} query {qi}: {e}"));
            let maps =
                q.candidates.iter().map(|c| network_input(&c.map, cfg)).collect::<Result<Vec<_>>>().map_err(ctx)?;
            if let Some((i, m)) = maps.iter().enumerate().find(|(_, m)| m.channels() != channels) {
                return Err(ctx(shape_err(
                    &format!("similarity map {i} channels (every map of a set has the model's)"),
                    channels,
                    m.channels(),
                )));
            }
            let (height, width) = (maps[0].height, maps[0].width);
            if let Some((i, m)) = maps.iter().enumerate().find(|(_, m)| (m.height, m.width) != (height, width)) {
                return Err(ctx(shape_err(
                    &format!("similarity map {i} (maps of one query share a size)"),
                    format!("{height}x{width}"),
                    format!("{}x{}", m.height, m.width),
                )));
            }
            let r: Vec<f64> = q.candidates.iter().map(|c| c.reprojection_error_px).collect();
            let p = target_distribution(&r, cfg.min_reprojection_error_px).map_err(ctx)?;
            #[cfg(feature = "candle-reference")]
            let candle = match cfg.backend {
                Backend::Fast => None,
                Backend::Candle => {
                    let refs: Vec<&SimilarityMap> = maps.iter().collect();
                    let (maps, mask) = maps_to_tensors(&refs, DType::F32).map_err(ctx)?;
                    let target = Tensor::from_vec(p.clone(), r.len(), &Device::Cpu)?.to_dtype(DType::F32)?;
                    Some(CandleQuery { maps, mask, target })
                }
            };
            Ok(Prepared {
                height,
                width,
                values: maps.iter().map(|m| m.masked_input()).collect(),
                valid: maps
                    .iter()
                    .map(|m| m.valid.as_ref().map(|v| v.iter().map(|&b| if b { 1f32 } else { 0f32 }).collect()))
                    .collect(),
                target: p,
                reprojection_errors_px: r,
                #[cfg(feature = "candle-reference")]
                candle,
            })
        })
        .collect()
}

#[cfg(feature = "candle-reference")]
fn candle_query(q: &Prepared) -> Result<&CandleQuery> {
    q.candle.as_ref().ok_or_else(|| TrainPvError::Invalid("query was prepared for the fast backend".into()))
}

/// The network being trained, with its optimiser.
enum Learner {
    #[cfg(feature = "candle-reference")]
    Candle {
        net: ScoreNet,
        opt: AdamW,
    },
    Fast {
        net: FastNet,
        opt: Adam,
    },
}

/// Scores of one prepared query's candidates with the fast network.
fn fast_scores(net: &FastNet, q: &Prepared) -> Result<Vec<f32>> {
    q.inputs().par_iter().map(|m| net.score(m)).collect()
}

/// Scores of one prepared query's candidates with the candle network.
#[cfg(feature = "candle-reference")]
fn candle_scores(net: &ScoreNet, q: &Prepared) -> Result<Vec<f32>> {
    let cq = candle_query(q)?;
    Ok(net.forward_masked(&cq.maps, cq.mask.as_ref())?.detach().to_vec1()?)
}

impl Learner {
    fn new(cfg: &TrainConfig, channels: usize) -> Result<Self> {
        let spec = cfg.net_spec().with_input_channels(channels);
        Ok(match cfg.backend {
            #[cfg(feature = "candle-reference")]
            Backend::Candle => {
                let net = ScoreNet::new_seeded(spec, cfg.seed, DType::F32)?;
                let opt = AdamW::new(
                    net.vars(),
                    ParamsAdamW {
                        lr: cfg.learning_rate,
                        beta1: cfg.adam_beta1,
                        beta2: cfg.adam_beta2,
                        eps: cfg.adam_eps,
                        weight_decay: cfg.weight_decay,
                    },
                )?;
                Self::Candle { net, opt }
            }
            Backend::Fast => {
                let net = FastNet::new_seeded(spec, cfg.seed)?;
                let opt = Adam::new(
                    net.num_params(),
                    cfg.learning_rate,
                    cfg.adam_beta1,
                    cfg.adam_beta2,
                    cfg.adam_eps,
                    cfg.weight_decay,
                );
                Self::Fast { net, opt }
            }
            #[cfg(not(feature = "candle-reference"))]
            Backend::Candle => return Err(crate::config::candle_not_built()),
        })
    }

    fn scores(&self, q: &Prepared) -> Result<Vec<f32>> {
        match self {
            #[cfg(feature = "candle-reference")]
            Self::Candle { net, .. } => candle_scores(net, q),
            Self::Fast { net, .. } => fast_scores(net, q),
        }
    }

    /// One optimiser step on the mean loss of `batch`; returns that mean loss.
    fn step(&mut self, batch: &[&Prepared]) -> Result<f64> {
        match self {
            #[cfg(feature = "candle-reference")]
            Self::Candle { net, opt } => {
                let mut total: Option<Tensor> = None;
                for q in batch {
                    let cq = candle_query(q)?;
                    let scores = net.forward_masked(&cq.maps, cq.mask.as_ref())?;
                    let loss = cross_entropy_tensor(&scores, &cq.target)?;
                    total = Some(match total {
                        None => loss,
                        Some(t) => (t + loss)?,
                    });
                }
                let Some(total) = total else { return Ok(0.0) };
                let mean = (total / batch.len() as f64)?;
                let value = f64::from(mean.to_scalar::<f32>()?);
                opt.backward_step(&mean)?;
                Ok(value)
            }
            Self::Fast { net, opt } => {
                let inputs: Vec<Vec<MapInput>> = batch.iter().map(|q| q.inputs()).collect();
                let queries: Vec<QueryInput> =
                    inputs.iter().zip(batch).map(|(maps, q)| QueryInput { maps, target: &q.target }).collect();
                let (losses, grad) = net.loss_and_grad(&queries)?;
                let mut params = net.params_flat();
                opt.step(&mut params, &grad)?;
                net.set_params_flat(&params)?;
                Ok(losses.iter().sum::<f64>() / losses.len().max(1) as f64)
            }
        }
    }

    /// The current weights (f32).
    fn snapshot(&self) -> Result<Vec<(String, HostTensor)>> {
        match self {
            #[cfg(feature = "candle-reference")]
            Self::Candle { net, .. } => Ok(FastNet::from_score_net(net)?.named_tensors()),
            Self::Fast { net, .. } => Ok(net.named_tensors()),
        }
    }

    /// The trained weights (those of `keep` when given) as the fast network.
    fn into_fast(self, keep: Option<&[(String, HostTensor)]>) -> Result<FastNet> {
        let net = match self {
            #[cfg(feature = "candle-reference")]
            Self::Candle { net, .. } => FastNet::from_score_net(&net)?,
            Self::Fast { net, .. } => net,
        };
        match keep {
            Some(w) => FastNet::from_tensors(net.spec(), &w.iter().cloned().collect(), "snapshot"),
            None => Ok(net),
        }
    }
}

/// Mean loss and top-1 accuracy from per-query scores (None when `set` is empty).
fn evaluate_with(set: &[Prepared], scores: &dyn Fn(&Prepared) -> Result<Vec<f32>>) -> Result<Option<(f64, f64)>> {
    if set.is_empty() {
        return Ok(None);
    }
    let (mut loss_sum, mut hits) = (0.0, 0usize);
    for q in set {
        let s = scores(q)?;
        let s64: Vec<f64> = s.iter().map(|&v| f64::from(v)).collect();
        loss_sum += cross_entropy(&s64, &q.target)?;
        hits += usize::from(top1_correct(&s, &q.reprojection_errors_px));
    }
    let n = set.len() as f64;
    Ok(Some((loss_sum / n, hits as f64 / n)))
}

/// `true` when `(loss, top1)` beats `best` under `metric`.
fn improves(metric: SelectionMetric, cand: (f64, f64), best: Option<(f64, f64)>) -> bool {
    let Some(best) = best else { return true };
    match metric {
        SelectionMetric::ValLoss => cand.0 < best.0,
        SelectionMetric::ValTop1 => cand.1 > best.1 || (cand.1 == best.1 && cand.0 < best.0),
    }
}

/// Trains the score network with Adam on the TrainPV cross-entropy, with
/// `cfg.backend` (the fast path by default; candle is the reference).
///
/// Each optimiser step takes `cfg.batch_queries` queries; its loss is the mean
/// of their per-query losses `-Σ_i p_i log softmax(s)_i`. Maps are first
/// average-pooled by `cfg.map_pool`. Validation: `val`
/// if it has queries; else, when `cfg.validation_fraction > 0`, a seeded
/// random subset of `data` (at least one query, leaving at least one for
/// training); else none. With validation the weights of the best epoch by
/// `cfg.selection_metric` are kept (ties: the earlier epoch); without, those of
/// the last epoch. `progress` is called after every epoch. Validation losses
/// are computed on the host in f64 from the f32 scores.
///
/// Deterministic: the same inputs and config give bit-identical weights on
/// any thread count (see the crate README).
pub fn train(
    data: &TrainSet,
    val: &TrainSet,
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(EpochReport),
) -> Result<TrainedModel> {
    cfg.validate()?;
    if data.queries.is_empty() {
        return Err(TrainPvError::Invalid("training set has no queries".into()));
    }
    let channels = set_channels(data).ok_or_else(|| TrainPvError::Invalid("training set has no candidates".into()))?;
    let (train_set, val_set) = if !val.queries.is_empty() || cfg.validation_fraction == 0.0 {
        (prepare(data, cfg, channels, "training")?, prepare(val, cfg, channels, "validation")?)
    } else {
        let n = data.queries.len();
        if n < 2 {
            return Err(TrainPvError::Invalid("validation_fraction needs at least 2 training queries".into()));
        }
        let n_val = ((n as f64 * cfg.validation_fraction).round() as usize).clamp(1, n - 1);
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(&mut ChaCha8Rng::seed_from_u64(cfg.seed ^ SPLIT_SALT));
        let (vi, ti) = idx.split_at(n_val);
        let (mut vi, mut ti) = (vi.to_vec(), ti.to_vec());
        vi.sort_unstable();
        ti.sort_unstable();
        let pick = |ids: &[usize]| TrainSet { queries: ids.iter().map(|&i| data.queries[i].clone()).collect() };
        (prepare(&pick(&ti), cfg, channels, "training")?, prepare(&pick(&vi), cfg, channels, "validation")?)
    };

    let mut learner = Learner::new(cfg, channels)?;
    let mut history = Vec::with_capacity(cfg.epochs);
    let mut best: Option<(f64, f64)> = None;
    let mut best_epoch = 0;
    let mut best_weights: Option<Vec<(String, HostTensor)>> = None;
    for epoch in 1..=cfg.epochs {
        let mut order: Vec<usize> = (0..train_set.len()).collect();
        if cfg.shuffle {
            let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ SHUFFLE_SALT);
            rng.set_stream(epoch as u64);
            order.shuffle(&mut rng);
        }
        let mut loss_sum = 0.0;
        for batch in order.chunks(cfg.batch_queries) {
            let qs: Vec<&Prepared> = batch.iter().map(|&qi| &train_set[qi]).collect();
            loss_sum += learner.step(&qs)? * batch.len() as f64;
        }
        let train_loss = loss_sum / train_set.len() as f64;
        let eval = evaluate_with(&val_set, &|q| learner.scores(q))?;
        let is_best = match eval {
            Some(m) => improves(cfg.selection_metric, m, best),
            None => true,
        };
        if is_best {
            best = eval;
            best_epoch = epoch;
            best_weights = Some(learner.snapshot()?);
        }
        let report =
            EpochReport { epoch, train_loss, val_loss: eval.map(|m| m.0), val_top1: eval.map(|m| m.1), is_best };
        progress(report.clone());
        history.push(report);
    }
    let fast = learner.into_fast(best_weights.as_deref())?;
    TrainedModel::from_parts(cfg.clone(), best_epoch, history, fast)
}

/// Scores of `maps`, one per map; see [`TrainedModel::score`].
pub fn score(model: &TrainedModel, maps: &[SimilarityMap]) -> Result<Vec<f32>> {
    model.score(maps)
}

impl TrainedModel {
    /// A model with freshly initialised (untrained) weights from `cfg.seed`, for 1-channel maps.
    pub fn untrained(cfg: &TrainConfig) -> Result<Self> {
        Self::untrained_with_channels(cfg, 1)
    }

    /// A model with freshly initialised (untrained) weights from `cfg.seed`, for maps of
    /// `channels` input channels.
    pub fn untrained_with_channels(cfg: &TrainConfig, channels: usize) -> Result<Self> {
        cfg.validate()?;
        let fast = FastNet::new_seeded(cfg.net_spec().with_input_channels(channels), cfg.seed)?;
        Self::from_parts(cfg.clone(), 0, Vec::new(), fast)
    }

    /// The model of `fast`'s weights (and, with the candle reference, the same as a `ScoreNet`).
    fn from_parts(config: TrainConfig, best_epoch: usize, history: Vec<EpochReport>, fast: FastNet) -> Result<Self> {
        Ok(Self {
            config,
            best_epoch,
            history,
            #[cfg(feature = "candle-reference")]
            net: fast.to_score_net()?,
            fast,
        })
    }

    /// Channels of the maps this model scores ([`SimilarityMap::channels`]).
    pub fn input_channels(&self) -> usize {
        self.fast.input_channels()
    }

    /// The network as a candle [`ScoreNet`] (the reference implementation).
    #[cfg(feature = "candle-reference")]
    pub fn net(&self) -> &ScoreNet {
        &self.net
    }

    /// The same weights as a [`FastNet`].
    pub fn fast_net(&self) -> &FastNet {
        &self.fast
    }

    /// This model with `backend` for scoring and evaluation (weights unchanged).
    pub fn with_backend(mut self, backend: Backend) -> Self {
        self.config.backend = backend;
        self
    }

    /// Scores of `maps` (higher = more likely the right pose), one per map, with
    /// `config.backend`, after pooling by `config.map_pool`.
    /// Each map is scored on its own, so a score does not depend on the
    /// other maps passed along; invalid pixels are handled per `config.invalid_pixels`.
    /// The fast backend scores the maps in parallel (results in input order, bit-identical on any
    /// thread count).
    pub fn score(&self, maps: &[SimilarityMap]) -> Result<Vec<f32>> {
        if let Some((i, m)) = maps.iter().enumerate().find(|(_, m)| m.channels() != self.input_channels()) {
            return Err(shape_err(
                &format!("similarity map {i} channels (the model's input)"),
                self.input_channels(),
                m.channels(),
            ));
        }
        match self.config.backend {
            Backend::Fast => maps
                .par_iter()
                .map(|m| {
                    let m = network_input(m, &self.config)?;
                    let valid: Option<Vec<f32>> =
                        m.valid.as_ref().map(|v| v.iter().map(|&b| if b { 1f32 } else { 0f32 }).collect());
                    let values = m.masked_input();
                    self.fast.score(&MapInput {
                        height: m.height,
                        width: m.width,
                        values: &values,
                        valid: valid.as_deref(),
                    })
                })
                .collect(),
            #[cfg(feature = "candle-reference")]
            Backend::Candle => maps
                .iter()
                .map(|m| {
                    let m = network_input(m, &self.config)?;
                    let (t, mask) = maps_to_tensors(&[&m], DType::F32)?;
                    let s = self.net.forward_masked(&t, mask.as_ref())?.detach();
                    Ok(s.to_dtype(DType::F32)?.to_vec1::<f32>()?[0])
                })
                .collect(),
            #[cfg(not(feature = "candle-reference"))]
            Backend::Candle => Err(crate::config::candle_not_built()),
        }
    }

    /// Mean loss and top-1 accuracy on `set` (None when `set` is empty), with `config.backend`.
    pub fn evaluate(&self, set: &TrainSet) -> Result<Option<(f64, f64)>> {
        let prepared = prepare(set, &self.config, self.input_channels(), "evaluation")?;
        match self.config.backend {
            Backend::Fast => evaluate_with(&prepared, &|q| fast_scores(&self.fast, q)),
            #[cfg(feature = "candle-reference")]
            Backend::Candle => evaluate_with(&prepared, &|q| candle_scores(&self.net, q)),
            #[cfg(not(feature = "candle-reference"))]
            Backend::Candle => Err(crate::config::candle_not_built()),
        }
    }

    /// Serialises the weights (f32) as safetensors. The safetensors metadata
    /// holds one entry, [`MODEL_METADATA_KEY`], whose value is the JSON of
    /// [`ModelMetadata`] (format name and version, the `TrainConfig`, the kept
    /// epoch and the history). One entry, because safetensors writes a
    /// metadata map in hash order: several keys would make the bytes differ
    /// from run to run.
    pub fn to_safetensors_bytes(&self) -> Result<Vec<u8>> {
        let tensors = self.fast.named_tensors();
        let meta = ModelMetadata {
            format: MODEL_FORMAT_NAME.to_string(),
            format_version: MODEL_FORMAT_VERSION,
            config: self.config.clone(),
            input_channels: self.input_channels(),
            best_epoch: self.best_epoch,
            history: self.history.clone(),
        };
        let meta = HashMap::from([(MODEL_METADATA_KEY.to_string(), serde_json::to_string(&meta)?)]);
        safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), Some(meta))
            .map_err(|e| TrainPvError::SafeTensors(e.to_string()))
    }

    /// Reads bytes written by [`TrainedModel::to_safetensors_bytes`].
    pub fn from_safetensors_bytes(bytes: &[u8]) -> Result<Self> {
        let (_, header) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| TrainPvError::SafeTensors(e.to_string()))?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(MODEL_METADATA_KEY))
            .ok_or_else(|| TrainPvError::Format(format!("metadata lacks `{MODEL_METADATA_KEY}`")))?;
        let meta: serde_json::Value = serde_json::from_str(json)?;
        if meta.get("format").and_then(|v| v.as_str()) != Some(MODEL_FORMAT_NAME) {
            return Err(TrainPvError::Format(format!("format is not `{MODEL_FORMAT_NAME}`")));
        }
        let version = meta.get("format_version").and_then(|v| v.as_u64());
        if version != Some(u64::from(MODEL_FORMAT_VERSION)) {
            return Err(TrainPvError::Format(format!(
                "format_version {version:?}, this code reads {MODEL_FORMAT_VERSION}"
            )));
        }
        let ModelMetadata { config, input_channels, best_epoch, history, .. } = serde_json::from_value(meta)?;
        config.validate()?;
        let tensors = read_safetensors(bytes, "serialized model")?;
        let spec = config.net_spec().with_input_channels(input_channels);
        let fast = FastNet::from_tensors(spec, &tensors, "serialized model")?;
        Self::from_parts(config, best_epoch, history, fast)
    }
}
