//! `pipeline.toml`: the whole configuration of a rightplace pipeline, one section per stage, each
//! section the config struct of the library that stage runs. Parsing is strict
//! (`deny_unknown_fields` everywhere, no field left to a hidden default), and every error names the
//! file, the line and the key.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use rp_dsift::DsiftConfig;
pub use rp_geom::{NormalsConfig, RenderConfig, ScanGraphConfig};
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
    /// Progress bars on a terminal.
    pub progress: bool,
}

/// Where the dataset comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetFormat {
    /// The project's native folder format (what `rp-synth` writes).
    Native,
    /// The InLoc dataset layout.
    Inloc,
}

/// `[dataset]`: the dataset `rp-import` reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    pub format: DatasetFormat,
    /// Folder of the dataset (overridden by `--dataset`).
    pub path: String,
    /// Built-in preset `rp-synth` generates (a table of `[synth]`; overridden by `--preset`).
    pub preset: String,
    /// How the InLoc layout is read (`[dataset.inloc]`; used when `format = "inloc"`).
    pub inloc: rp_inloc::InlocOptions,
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

impl PipelineConfig {
    /// Reads and checks a `pipeline.toml`.
    pub fn load(path: &Path) -> Result<PipelineConfig, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Parses config text; `path` is used in messages.
    pub fn parse(text: &str, path: &Path) -> Result<PipelineConfig, ConfigError> {
        let cfg: PipelineConfig = toml::from_str(text).map_err(|e| parse_error(text, path, &e))?;
        cfg.validate().map_err(|message| ConfigError::Invalid { path: path.to_path_buf(), message })?;
        Ok(cfg)
    }

    /// Cross-field checks the types cannot express.
    pub fn validate(&self) -> Result<(), String> {
        if !self.synth.contains_key(&self.dataset.preset) {
            return Err(format!(
                "[dataset] preset = \"{}\" names no [synth.{}] table (have: {})",
                self.dataset.preset,
                self.dataset.preset,
                self.synth.keys().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
        if !self.render.single_scan && !self.render.scan_graph {
            return Err("[render] enables neither single_scan nor scan_graph".into());
        }
        if self.eval.thresholds.is_empty() {
            return Err("[eval] thresholds is empty".into());
        }
        if let Some((m, d)) =
            self.eval.thresholds.iter().find(|(m, d)| !(m.is_finite() && d.is_finite() && *m > 0.0 && *d > 0.0))
        {
            return Err(format!("[eval] threshold ({m}, {d}) must be positive"));
        }
        self.features.validate().map_err(|e| format!("[features] {e}"))?;
        self.normals.validate().map_err(|e| format!("[normals] {e}"))?;
        self.render.renderer.validate().map_err(|e| format!("[render] {e}"))?;
        self.scangraph.validate().map_err(|e| format!("[scangraph] {e}"))?;
        self.trainpv.train.validate().map_err(|e| format!("[trainpv.train] {e}"))?;
        Ok(())
    }

    /// The synth preset by name.
    pub fn preset(&self, name: &str) -> Result<&SynthConfig, String> {
        self.synth.get(name).ok_or_else(|| {
            format!("no preset '{name}' (have: {})", self.synth.keys().cloned().collect::<Vec<_>>().join(", "))
        })
    }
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
    let section = e
        .span()
        .and_then(|span| {
            text[..span.start.min(text.len())]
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
