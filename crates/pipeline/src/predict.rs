//! `predict`: ADE20K labels and camera-frame normals for query photos (and, when configured,
//! database cut-outs) from the ONNX models of `[predict]`, one item per photo (`query/<name>`,
//! `db/<name>`, the import keys), artifacts `labels` (u16, H × W) and `normals` (f32, H × W × 3,
//! 0 = none) as import writes them. Each item's fingerprint holds the model files' content hashes
//! (`extra`), the preprocessing settings (the stage config, model paths left out) and the import
//! item of the photo, so it reruns only when a model, a setting or the photo changes.
//!
//! Which stage the downstream stages read labels and normals from is decided here
//! ([`query_labels_stage`], [`query_normals_stage`], [`db_labels_stage`]): the dataset's own maps
//! win unless `replace_dataset`.

use anyhow::Context;
use rp_config::PipelineConfig;
use rp_core::Grid;
use rp_predict::{Model, ModelConfig, ModelKind};
use rp_runner::{Outcome, Output, WorkItem};
use rp_store::records::{DbImageRow, QueryRow};

use crate::catalog::Catalog;
use crate::codec::load_grid;
use crate::source::{db_key, query_key};
use crate::{Ctx, stage, stage_spec};

pub const CODE_VERSION: u32 = 1;

/// Whether the predict stage makes labels (a segmentation model is configured and enabled).
pub fn predicts_labels(cfg: &PipelineConfig) -> bool {
    cfg.predict.enabled && cfg.predict.segmentation.configured()
}

/// Whether the predict stage makes normals.
pub fn predicts_normals(cfg: &PipelineConfig) -> bool {
    cfg.predict.enabled && cfg.predict.normals.configured()
}

/// Whether any stage reads the predict stage with this config.
pub fn in_use(cfg: &PipelineConfig) -> bool {
    predicts_labels(cfg) || predicts_normals(cfg)
}

fn pick(predicted: bool, replace: bool, has: bool) -> Option<&'static str> {
    if predicted && (replace || !has) {
        Some(stage::PREDICT)
    } else if has {
        Some(stage::IMPORT)
    } else {
        None
    }
}

/// The stage whose `query/<name>` item holds the query's `labels`, if any does.
pub fn query_labels_stage(cfg: &PipelineConfig, row: &QueryRow) -> Option<&'static str> {
    pick(predicts_labels(cfg), cfg.predict.replace_dataset, row.has_labels == 1)
}

/// The stage whose `query/<name>` item holds the query's `normals`, if any does.
pub fn query_normals_stage(cfg: &PipelineConfig, row: &QueryRow) -> Option<&'static str> {
    pick(predicts_normals(cfg), cfg.predict.replace_dataset, row.has_normals == 1)
}

/// The stage whose `db/<name>` item holds the database image's `labels`, if any does.
pub fn db_labels_stage(cfg: &PipelineConfig, row: &DbImageRow) -> Option<&'static str> {
    pick(predicts_labels(cfg) && cfg.predict.database_images, cfg.predict.replace_dataset, row.has_labels == 1)
}

/// What the stage's fingerprints hash of the config: the settings of each model in use with the
/// blake3 of its file in place of its path (so moving a model recomputes nothing, and pointing
/// the config at another model makes the predictions out of date for every stage reading them,
/// even while rp-predict fails on the new model). A model file that cannot be read enters as
/// `unreadable (…)`, which no run of the stage can have recorded.
pub fn spec_config(cfg: &PipelineConfig) -> serde_json::Value {
    let settings = |on: bool, m: &ModelConfig| -> serde_json::Value {
        if !on {
            return serde_json::Value::Null;
        }
        let mut v = serde_json::to_value(m).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("model");
            let hash = match crate::source::hash_file(&cfg.resolve(&m.model)) {
                Ok(h) => blake3::Hash::from(h).to_hex().to_string(),
                Err(e) => format!("unreadable ({e:#})"),
            };
            o.insert("model_blake3".into(), hash.into());
        }
        v
    };
    serde_json::json!({
        "segmentation": settings(predicts_labels(cfg), &cfg.predict.segmentation),
        "normals": settings(predicts_normals(cfg), &cfg.predict.normals),
        "normals_frame": if predicts_normals(cfg) {
            serde_json::to_value(&cfg.predict.normals_frame).unwrap_or_default()
        } else {
            serde_json::Value::Null
        },
    })
}

/// Fails when the predict stage is in use but was last run with other settings or code (or never
/// ran), so `downstream` does not read stale predictions. Nothing to check when it is not in use.
pub fn check_fresh(ctx: &Ctx<'_>, downstream: &str) -> anyhow::Result<()> {
    if ctx.plan.is_some() || !in_use(ctx.cfg) {
        return Ok(());
    }
    let spec = stage_spec(ctx.cfg, stage::PREDICT)?;
    rp_runner::check_upstream(ctx.store, &spec, downstream)?;
    Ok(())
}

/// The loaded models of `[predict]` (none when disabled).
pub struct Models {
    pub segmentation: Option<Model>,
    pub normals: Option<Model>,
}

/// Loads and checks the configured models (a missing file, a file that is not ONNX or a wrong
/// output is a one-line error naming the file). Reads nothing from the store, so a binary can
/// call it before it opens the cache.
/// Model paths are resolved as every path of the config ([`PipelineConfig::resolve`]: relative
/// to the config file's folder).
pub fn load_models(cfg: &PipelineConfig) -> anyhow::Result<Models> {
    let load = |on: bool, m: &ModelConfig, kind| -> anyhow::Result<Option<Model>> {
        if !on {
            return Ok(None);
        }
        Ok(Some(Model::load(&cfg.resolve(&m.model), m, kind)?))
    };
    Ok(Models {
        segmentation: load(predicts_labels(cfg), &cfg.predict.segmentation, ModelKind::Segmentation)?,
        normals: load(predicts_normals(cfg), &cfg.predict.normals, ModelKind::Normals)?,
    })
}

/// What one item predicts.
struct Want {
    labels: bool,
    normals: bool,
}

/// Runs the predict stage (loading the models first).
pub fn run(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    let models = load_models(ctx.cfg)?;
    run_with(ctx, &models)
}

/// Runs the predict stage with models [`load_models`] loaded. Every photo's size is checked
/// against the models' resize policy before anything is computed, so a photo the policy refuses
/// fails the stage with nothing written.
pub fn run_with(ctx: &Ctx<'_>, models: &Models) -> anyhow::Result<rp_runner::RunReport> {
    if !in_use(ctx.cfg) {
        return Ok(rp_runner::RunReport { stage: stage::PREDICT.to_string(), ..Default::default() });
    }
    let spec = stage_spec(ctx.cfg, stage::PREDICT)?;
    let cat = Catalog::load(ctx.store)?;
    let hash = |m: &Option<Model>| m.as_ref().map(|m| m.content_hash().to_vec());
    let (seg_hash, nrm_hash) = (hash(&models.segmentation), hash(&models.normals));
    let mut items = Vec::new();
    let mut sizes = Vec::new();
    let mut push = |key: String, want: Want, w: i64, h: i64| {
        if !want.labels && !want.normals {
            return;
        }
        let mut item = WorkItem::new(key.clone(), Want { labels: want.labels, normals: want.normals })
            .input(stage::IMPORT, key.clone());
        if let (true, Some(hsh)) = (want.labels, &seg_hash) {
            item = item.extra("segmentation model", hsh.clone());
        }
        if let (true, Some(hsh)) = (want.normals, &nrm_hash) {
            item = item.extra("normals model", hsh.clone());
        }
        sizes.push((key, w, h, want));
        items.push(item);
    };
    for (q, info) in &cat.queries {
        let want = Want {
            labels: query_labels_stage(ctx.cfg, &info.row) == Some(stage::PREDICT),
            normals: query_normals_stage(ctx.cfg, &info.row) == Some(stage::PREDICT),
        };
        push(query_key(q), want, info.row.width, info.row.height);
    }
    for (d, info) in &cat.dbs {
        let want = Want { labels: db_labels_stage(ctx.cfg, &info.row) == Some(stage::PREDICT), normals: false };
        push(db_key(d), want, info.row.width, info.row.height);
    }
    for (key, w, h, want) in &sizes {
        let (w, h) = (*w as usize, *h as usize);
        if let (true, Some(m)) = (want.labels, &models.segmentation) {
            m.check_photo(w, h, key)?;
        }
        if let (true, Some(m)) = (want.normals, &models.normals) {
            m.check_photo(w, h, key)?;
        }
    }
    let frame = &ctx.cfg.predict.normals_frame;
    let r = crate::exec(ctx, &spec, &items, |want, ictx| {
        let key = ictx.key;
        // database images' colours may be in the dataset only (one copy: crate::bulk)
        let rgb: Grid<u8> = match key.strip_prefix("db/") {
            Some(name) => crate::bulk::db_rgb(&ctx.cfg.dataset, ictx, name)?,
            None => load_grid(ictx, stage::IMPORT, key, "rgb")?,
        };
        let mut out = Output::new();
        if want.labels {
            let m = models.segmentation.as_ref().context("no segmentation model loaded")?;
            out = out.grid("labels", &m.labels(&rgb, key)?);
        }
        if want.normals {
            let m = models.normals.as_ref().context("no normal model loaded")?;
            out = out.grid("normals", &m.normals(&rgb, frame, key)?);
        }
        Ok(Outcome::Done(out))
    })?;
    Ok(r)
}
