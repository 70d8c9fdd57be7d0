//! `pipeline.toml`: the whole configuration of a rightplace pipeline, one section per stage, each
//! section the config struct of the library that stage runs. Parsing is strict
//! (`deny_unknown_fields` everywhere, no field left to a hidden default), and every error names the
//! file, the line and the key.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use rp_dsift::DsiftConfig;
pub use rp_geom::{NormalsConfig, RenderConfig, ScanGraphConfig};
pub use rp_predict::PredictConfig;
pub use rp_score::ScoreConfig;
pub use rp_semantics::SemanticsConfig;
pub use rp_store::StoreOptions;
pub use rp_synth::SynthConfig;
pub use rp_trainpv::TrainConfig;

/// What to do with one bad item (a NaN candidate pose, a scan with no valid point, …).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OnBadItem {
    /// Record a skip for that item and go on (InLoc skips NaN poses the same way).
    Skip,
    /// Fail the stage.
    Fail,
}

/// `[run]`: how stages run. Not part of any fingerprint: it changes speed, never results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Worker threads; 0 = all cores (or `RAYON_NUM_THREADS`).
    pub threads: usize,
    pub on_bad_item: OnBadItem,
    /// Progress bars on a terminal, a progress line a minute in a log.
    pub progress: bool,
    /// Memory for prepared scans shared by a stage's items (scan graph, render, TrainPV), in MiB;
    /// 0 = unbounded. Least recently used scans are dropped first.
    pub scan_cache_mb: usize,
    /// How prepared scans keep points that are exactly a millimetre range image's.
    #[serde(default)]
    pub scan_points: ScanPoints,
}

/// `[run] scan_points`: the memory and speed of prepared scans, never their renders.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScanPoints {
    /// As their ranges (18 bytes a point instead of 26; a render computes them again, about 1.2x
    /// its time), where every point of a scan is a range image's; else as `f32`.
    #[default]
    Compact,
    /// Always three `f32` a point.
    Xyz,
}

/// Where the dataset comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetFormat {
    /// The project's native folder format (what `rp-synth` writes).
    Native,
    /// The InLoc dataset layout.
    Inloc,
    /// The kapture 1.1 text format (RGB-D frames: depth maps as perspective scans).
    Kapture,
}

/// `[dataset]`: the dataset `rp-import` reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    pub format: DatasetFormat,
    /// Folder of the dataset (overridden by `--dataset`), relative to the config file's folder
    /// ([`PipelineConfig::resolve`]).
    pub path: String,
    /// Built-in preset `rp-synth` generates (a table of `[synth]`; overridden by `--preset`).
    pub preset: String,
    /// Copy the points, colours and labels of scans and database images into the cache (true),
    /// or keep one copy: the cache records each entity's dataset folder and content hash, and the
    /// stages read the dataset's files, refusing any whose content changed since the import.
    pub copy_into_cache: bool,
    /// How the InLoc layout is read (`[dataset.inloc]`; used when `format = "inloc"`).
    pub inloc: rp_inloc::InlocOptions,
    /// How a kapture dataset is read (`[dataset.kapture]`; used when `format = "kapture"`).
    pub kapture: rp_kapture::KaptureOptions,
}

/// `[render]`: the candidate rendering stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderStageConfig {
    /// Render the database image's own scan (InLoc's DensePV).
    pub single_scan: bool,
    /// Render every scan linked to the database image in the image-scan graph.
    pub scan_graph: bool,
    /// How points are projected (`[render.renderer]`).
    pub renderer: RenderConfig,
}

/// `[trainpv]`: TrainPV training data and training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainPvConfig {
    /// Train and score TrainPV at all.
    pub enabled: bool,
    /// (random) training set: perturbed ground-truth poses per training query.
    pub random_candidates: usize,
    /// Largest position perturbation of the (random) set, metres.
    pub random_max_translation_m: f64,
    /// Largest rotation perturbation of the (random) set, degrees.
    pub random_max_rotation_deg: f64,
    /// Seed of the perturbations.
    pub random_seed: u64,
    /// Scene points sampled from the query's ground-truth view for the reprojection error.
    pub reprojection_points: usize,
    pub train: TrainConfig,
}

/// `[eval]`: the evaluation table and curves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// `(metres, degrees)` pairs of the table's columns.
    pub thresholds: Vec<(f64, f64)>,
    /// Methods (as `Method@mode`) whose top-1 poses the oracle chooses from.
    pub oracle: Vec<String>,
    /// Rotation bound of the accuracy curves (Figure 3), degrees.
    pub curve_max_rotation_deg: f64,
    /// Largest distance threshold of the curves, metres.
    pub curve_max_distance_m: f64,
    /// Method written to the benchmark submission file.
    pub submission_method: String,
    /// Method written instead (with a warning) when `submission_method` has no pose for any
    /// query (an input it needs is missing); empty: fail instead. Never an empty file.
    pub submission_fallback: String,
}

/// The whole `pipeline.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    pub store: StoreOptions,
    pub run: RunConfig,
    pub dataset: DatasetConfig,
    /// Presets of the built-in generator, by name.
    pub synth: BTreeMap<String, SynthConfig>,
    pub normals: NormalsConfig,
    pub semantics: SemanticsConfig,
    pub scangraph: ScanGraphConfig,
    pub render: RenderStageConfig,
    pub features: DsiftConfig,
    pub score: ScoreConfig,
    pub trainpv: TrainPvConfig,
    pub eval: EvalConfig,
    /// Folder of the config file the relative paths of its fields are resolved against
    /// ([`PipelineConfig::resolve`]); not a field of the file, never fingerprinted.
    #[serde(skip)]
    pub config_dir: PathBuf,
    /// `[predict]`: labels and normals predicted for photos by ONNX models (`rp-predict`).
    pub predict: PredictConfig,
}

/// A path written in a config file, as the program opens it: a relative path is relative to
/// `config_dir` (the folder of the config file), an absolute one is kept. Paths given on a
/// command line stay relative to the working directory and do not go through this.
pub fn resolve_path(config_dir: &Path, written: impl AsRef<Path>) -> PathBuf {
    let p = written.as_ref();
    if p.is_absolute() { p.to_path_buf() } else { config_dir.join(p) }
}

/// A config file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}:{line}:{column}: {section}{message}")]
    Parse { path: PathBuf, line: usize, column: usize, section: String, message: String },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// Which optional runtimes a build has (cargo features of rp-predict and rp-trainpv).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BuildFeatures {
    /// The ONNX runtime of `[predict]` (feature `onnx`).
    pub onnx: bool,
    /// The candle reference of `[trainpv] backend = "candle"` (feature `candle-reference`).
    pub candle_reference: bool,
}

impl BuildFeatures {
    /// The features this binary was built with.
    pub const THIS_BUILD: BuildFeatures =
        BuildFeatures { onnx: rp_predict::ONNX_RUNTIME, candle_reference: rp_trainpv::CANDLE_REFERENCE };
}

impl PipelineConfig {
    /// A path field of this config as the program opens it ([`resolve_path`] against the
    /// config file's folder). The field keeps the text as written, which is what fingerprints
    /// hash, so moving a checkout with its config changes no fingerprint.
    pub fn resolve(&self, written: impl AsRef<Path>) -> PathBuf {
        resolve_path(&self.config_dir, written)
    }

    /// Reads and checks a `pipeline.toml`.
    pub fn load(path: &Path) -> Result<PipelineConfig, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Parses config text; `path` is used in messages.
    /// Relative path fields are resolved against `path`'s folder.
    pub fn parse(text: &str, path: &Path) -> Result<PipelineConfig, ConfigError> {
        let mut cfg: PipelineConfig = toml::from_str(text).map_err(|e| parse_error(text, path, &e))?;
        cfg.config_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        // Parsed once more with spans, to place the errors below at their line and column.
        let doc = toml::de::DeTable::parse(text).map_err(|e| parse_error(text, path, &e))?;
        check_finite(text, path, doc.get_ref(), &mut Vec::new())?;
        cfg.check().map_err(|bad| locate(text, path, doc.get_ref(), bad))?;
        Ok(cfg)
    }

    /// Refuses, in one line saying how to build with it, a config that needs what this build
    /// leaves out (`build`: [`BuildFeatures::THIS_BUILD`]): `[predict]` naming a model without
    /// the ONNX runtime, `[trainpv] backend = "candle"` without the candle reference. Stage
    /// binaries call it before any work; inspection tools do not need it.
    pub fn check_build(&self, build: BuildFeatures) -> Result<(), String> {
        if self.predict.names_models() && !build.onnx {
            return Err(rp_predict::no_runtime_message());
        }
        if self.trainpv.enabled && self.trainpv.train.backend == rp_trainpv::Backend::Candle && !build.candle_reference
        {
            return Err(format!("[trainpv.train] {}", rp_trainpv::config::candle_not_built()));
        }
        Ok(())
    }

    /// Cross-field and range checks the types cannot express; the message starts with the
    /// section (`[normals] window_size: …`).
    pub fn validate(&self) -> Result<(), String> {
        self.check().map_err(|b| match &b.key {
            Some(k) => format!("[{}] {k}: {}", b.section, b.message),
            None => format!("[{}] {}", b.section, b.message),
        })
    }

    fn check(&self) -> Result<(), BadValue> {
        let bad = |section: &str, key: &str, message: String| BadValue {
            section: section.to_string(),
            key: (!key.is_empty()).then(|| key.to_string()),
            message,
        };
        if !self.synth.contains_key(&self.dataset.preset) {
            return Err(bad(
                "dataset",
                "preset",
                format!(
                    "\"{}\" names no [synth.{}] table (have: {})",
                    self.dataset.preset,
                    self.dataset.preset,
                    self.synth.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        if !self.render.single_scan && !self.render.scan_graph {
            return Err(bad("render", "scan_graph", "neither single_scan nor scan_graph is enabled".into()));
        }
        if self.eval.thresholds.is_empty() {
            return Err(bad("eval", "thresholds", "is empty".into()));
        }
        if let Some((m, d)) =
            self.eval.thresholds.iter().find(|(m, d)| !(m.is_finite() && d.is_finite() && *m > 0.0 && *d > 0.0))
        {
            return Err(bad("eval", "thresholds", format!("({m}, {d}) must be positive")));
        }
        for (key, v) in [
            ("curve_max_rotation_deg", self.eval.curve_max_rotation_deg),
            ("curve_max_distance_m", self.eval.curve_max_distance_m),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(bad("eval", key, format!("must be positive, got {v}")));
            }
        }
        let methods = table_methods(self.render.single_scan, self.render.scan_graph, self.trainpv.enabled);
        for m in &self.eval.oracle {
            if !methods.contains(m) {
                return Err(bad(
                    "eval",
                    "oracle",
                    format!("\"{m}\" is not a method of the table (methods: {})", methods.join(", ")),
                ));
            }
        }
        if self.eval.oracle.is_empty() {
            return Err(bad("eval", "oracle", "is empty".into()));
        }
        if !methods.contains(&self.eval.submission_method) && self.eval.submission_method != "Oracle" {
            return Err(bad(
                "eval",
                "submission_method",
                format!(
                    "\"{}\" is not a method of the table (methods: {})",
                    self.eval.submission_method,
                    methods.join(", ")
                ),
            ));
        }
        if !self.eval.submission_fallback.is_empty() && !methods.contains(&self.eval.submission_fallback) {
            return Err(bad(
                "eval",
                "submission_fallback",
                format!(
                    "\"{}\" is not a method of the table (methods: {}; or \"\" for none)",
                    self.eval.submission_fallback,
                    methods.join(", ")
                ),
            ));
        }
        for (key, v) in [
            ("random_max_translation_m", self.trainpv.random_max_translation_m),
            ("random_max_rotation_deg", self.trainpv.random_max_rotation_deg),
        ] {
            if v.is_nan() || v < 0.0 {
                return Err(bad("trainpv", key, format!("must be non-negative, got {v}")));
            }
        }
        if self.dataset.kapture.max_depth_m.is_nan() || self.dataset.kapture.max_depth_m < 0.0 {
            let v = self.dataset.kapture.max_depth_m;
            return Err(bad("dataset.kapture", "max_depth_m", format!("must be 0 (no limit) or positive, got {v}")));
        }
        if self.trainpv.train.epochs == 0 {
            return Err(bad("trainpv.train", "epochs", "must be at least 1".into()));
        }
        if self.normals.window_size > MAX_NORMALS_WINDOW {
            return Err(bad(
                "normals",
                "window_size",
                format!(
                    "must be at most {MAX_NORMALS_WINDOW} (the plane fit costs window_size² per point), got {}",
                    self.normals.window_size
                ),
            ));
        }
        if self.score.min_descriptor_distance.is_nan() || self.score.min_descriptor_distance <= 0.0 {
            return Err(bad("score", "min_descriptor_distance", "must be positive".into()));
        }
        if !(0.0..=1.0).contains(&self.score.pnv_weight_without_normals) {
            return Err(bad("score", "pnv_weight_without_normals", "must be in [0, 1]".into()));
        }
        let from_lib = |section: &str, e: String| {
            let mut b = bad(section, "", e);
            b.key = None;
            b
        };
        self.features.validate().map_err(|e| from_lib("features", e.to_string()))?;
        self.normals.validate().map_err(|e| from_lib("normals", e.to_string()))?;
        self.render.renderer.validate().map_err(|e| from_lib("render.renderer", e.to_string()))?;
        self.scangraph.validate().map_err(|e| from_lib("scangraph", e.to_string()))?;
        self.trainpv.train.validate().map_err(|e| from_lib("trainpv.train", e.to_string()))?;
        self.predict.validate().map_err(|(section, e)| from_lib(section, e))?;
        Ok(())
    }

    /// The synth preset by name.
    pub fn preset(&self, name: &str) -> Result<&SynthConfig, String> {
        self.synth.get(name).ok_or_else(|| {
            format!("no preset '{name}' (have: {})", self.synth.keys().cloned().collect::<Vec<_>>().join(", "))
        })
    }
}

/// Largest `[normals] window_size`: the plane fit costs window_size² per scan point (1001 ran
/// for minutes on the tiny preset); the paper uses 5. A window sized in rendered pixels is capped
/// at the same number of scan cells.
pub const MAX_NORMALS_WINDOW: usize = rp_geom::MAX_WINDOW;

/// The hand-crafted verification methods of Table 1 (each in single and graph mode).
pub const HAND_METHODS: [&str; 7] = ["DensePV", "PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"];
/// The localiser's own ranking.
pub const DENSE_PE: &str = "DensePE";
/// The trained methods (single-scan renders only).
/// TrainPNV+S (not in the paper): TrainPV's network with normal agreement and the semantic masks
/// as extra input channels.
pub const TRAINED_METHODS: [&str; 4] = ["TrainPV (random)", "TrainPV (DPE)", "TrainPNV+S (random)", "TrainPNV+S (DPE)"];

/// Method ids (`Method@mode`, and `DensePE`) of the table with these render modes.
pub fn table_methods(single: bool, graph: bool, trained: bool) -> Vec<String> {
    let mut out = vec![DENSE_PE.to_string()];
    for (on, mode) in [(single, "single"), (graph, "graph")] {
        if on {
            out.extend(HAND_METHODS.iter().map(|m| format!("{m}@{mode}")));
        }
    }
    if trained && single {
        out.extend(TRAINED_METHODS.iter().map(|m| format!("{m}@single")));
    }
    out
}

/// A value out of range: its section (dotted table path), key if known, and why.
#[derive(Debug)]
struct BadValue {
    section: String,
    key: Option<String>,
    message: String,
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Rejects NaN and ±inf anywhere (they canonicalise to `null` in fingerprints, and no field has
/// a use for them), naming the line and column of the value.
fn check_finite(
    text: &str,
    path: &Path,
    table: &toml::de::DeTable<'_>,
    at: &mut Vec<String>,
) -> Result<(), ConfigError> {
    fn value(
        text: &str,
        path: &Path,
        v: &toml::Spanned<toml::de::DeValue<'_>>,
        at: &mut Vec<String>,
    ) -> Result<(), ConfigError> {
        match v.get_ref() {
            toml::de::DeValue::Float(f) => {
                let x: f64 = f.as_str().replace('_', "").parse().unwrap_or(f64::NAN);
                if !x.is_finite() {
                    let (line, column) = line_col(text, v.span().start);
                    let key = at.last().cloned().unwrap_or_default();
                    let section =
                        if at.len() > 1 { format!("[{}] ", at[..at.len() - 1].join(".")) } else { String::new() };
                    return Err(ConfigError::Parse {
                        path: path.to_path_buf(),
                        line,
                        column,
                        section,
                        message: format!(
                            "{key}: {} is not a finite number (NaN and infinities are not allowed)",
                            f.as_str()
                        ),
                    });
                }
            }
            toml::de::DeValue::Array(a) => {
                for x in a.iter() {
                    value(text, path, x, at)?;
                }
            }
            toml::de::DeValue::Table(t) => check_finite(text, path, t, at)?,
            _ => {}
        }
        Ok(())
    }
    for (k, v) in table.iter() {
        at.push(k.get_ref().to_string());
        value(text, path, v, at)?;
        at.pop();
    }
    Ok(())
}

/// Places a range error at its key's value (or its section's header, or the file), and removes
/// the section and key the library's message repeats.
fn locate(text: &str, path: &Path, doc: &toml::de::DeTable<'_>, bad: BadValue) -> ConfigError {
    let parts: Vec<&str> = bad.section.split('.').collect();
    let mut table = Some(doc);
    let mut header_span = None;
    for p in &parts {
        let Some(t) = table else { break };
        match t.get(*p) {
            Some(v) => {
                header_span = Some(v.span());
                table = v.get_ref().as_table();
            }
            None => table = None,
        }
    }
    let mut key = bad.key.clone();
    let mut message = bad.message.clone();
    if key.is_none() {
        // A library's message: find the first key of the section it names.
        if let Some(t) = table {
            let mut best: Option<(usize, String)> = None;
            for (k, _) in t.iter() {
                let k = k.get_ref().to_string();
                if let Some(i) = find_word(&message, &k)
                    && best.as_ref().is_none_or(|(j, bk)| i < *j || (i == *j && k.len() > bk.len()))
                {
                    best = Some((i, k));
                }
            }
            if let Some((i, k)) = best {
                message = message[i + k.len()..].trim_start_matches([':', ' ']).to_string();
                key = Some(k);
            }
        }
    }
    let span = key.as_ref().and_then(|k| table.and_then(|t| t.get(k.as_str())).map(|v| v.span())).or(header_span);
    let section = format!("[{}] ", bad.section);
    let message = match &key {
        Some(k) => format!("{k}: {message}"),
        None => strip_prefixes(&message),
    };
    match span {
        Some(span) => {
            let (line, column) = line_col(text, span.start);
            ConfigError::Parse { path: path.to_path_buf(), line, column, section, message }
        }
        None => ConfigError::Invalid { path: path.to_path_buf(), message: format!("{section}{message}") },
    }
}

/// Position of `word` in `s` as a whole word (not inside a longer identifier).
fn find_word(s: &str, word: &str) -> Option<usize> {
    let is_ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    let mut from = 0;
    while let Some(i) = s[from..].find(word).map(|i| i + from) {
        let before = s[..i].chars().next_back();
        let after = s[i + word.len()..].chars().next();
        if !before.is_some_and(is_ident) && !after.is_some_and(is_ident) {
            return Some(i);
        }
        from = i + word.len();
    }
    None
}

/// Drops the `bad configuration: normals: `-style prefixes of a library message.
fn strip_prefixes(m: &str) -> String {
    m.rsplit(": ").next().unwrap_or(m).to_string()
}

/// Turns a toml error into `file:line:col: [section] message`, one line.
fn parse_error(text: &str, path: &Path, e: &toml::de::Error) -> ConfigError {
    let (line, column) = match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            (line, column)
        }
        None => (0, 0),
    };
    // The section is the last table header before the error, or none when the error is in a
    // header itself (an unknown table belongs to the table above it in the file only by
    // position: it is blamed on itself).
    let section = e
        .span()
        .and_then(|span| {
            let start = span.start.min(text.len());
            let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
            let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
            if text[line_start..line_end].trim_start().starts_with('[') {
                return Some(String::new());
            }
            text[..start]
                .lines()
                .rev()
                .map(str::trim)
                .find(|l| l.starts_with('[') && l.ends_with(']'))
                .map(|l| format!("{l} "))
        })
        .unwrap_or_default();
    let mut message = e.message().lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ");
    // For a bad value, the span is the value: name the key written before it on its line.
    if let Some(span) = e.span() {
        let start = span.start.min(text.len());
        let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
        if let Some(eq) = text[line_start..start].find('=') {
            let key = text[line_start..line_start + eq].trim();
            if !key.is_empty() && !message.contains(key) {
                message = format!("{key}: {message}");
            }
        }
    }
    ConfigError::Parse { path: path.to_path_buf(), line, column, section, message }
}

#[cfg(test)]
mod tests;
