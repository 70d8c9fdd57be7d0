//! The stages of rightplace as library functions over the store: each reads its inputs from the
//! store (or the dataset folder, for import), runs one pure library (rp-geom, rp-semantics,
//! rp-score, …) per item through the runner, and commits typed records and arrays. The stage
//! binaries are thin fronts of these functions.

pub mod bulk;
pub mod catalog;
pub mod codec;
pub mod eval;
pub mod geometry;
pub mod import;
pub mod import_kapture;
pub mod inspect;
pub mod predict;
pub mod scancache;
pub mod score;
pub mod semantics;
pub mod source;
pub mod trainpv;

use std::path::PathBuf;

use rp_config::PipelineConfig;
use rp_runner::{RunOptions, RunReport, StageSpec};
use rp_store::Store;

/// Stage names as they appear in the store.
pub mod stage {
    pub const IMPORT: &str = "import";
    pub const PREDICT: &str = "predict";
    pub const NORMALS: &str = "normals";
    pub const SEMANTICS: &str = "semantics";
    pub const SCANGRAPH: &str = "scangraph";
    pub const RENDER: &str = "render";
    pub const SCORE: &str = "score";
    pub const TRAINSET: &str = "trainset";
    pub const TRAIN: &str = "train";
    pub const TRAINSCORE: &str = "trainscore";
    pub const EVAL: &str = "eval";
    /// Every stage, in pipeline order.
    pub const ALL: [&str; 11] =
        [IMPORT, PREDICT, NORMALS, SEMANTICS, SCANGRAPH, RENDER, SCORE, TRAINSET, TRAIN, TRAINSCORE, EVAL];
}

/// Everything a stage needs: the open store, the parsed config and how to run.
pub struct Ctx<'a> {
    pub store: &'a Store,
    pub cfg: &'a PipelineConfig,
    pub run: RunOptions,
    /// Where the config was read from (for messages).
    pub config_path: PathBuf,
    /// When set, stages only plan (say what they would compute and why) into this list.
    pub plan: Option<std::sync::Mutex<Vec<rp_runner::PlanEntry>>>,
}

impl<'a> Ctx<'a> {
    pub fn new(store: &'a Store, cfg: &'a PipelineConfig, config_path: PathBuf) -> Self {
        let threads = (cfg.run.threads > 0).then_some(cfg.run.threads);
        Ctx {
            store,
            cfg,
            run: RunOptions { threads, progress: cfg.run.progress, shard: None },
            config_path,
            plan: None,
        }
    }

    /// Whether bad items are recorded skips (else they fail the stage).
    pub fn skip_bad_items(&self) -> bool {
        self.cfg.run.on_bad_item == rp_config::OnBadItem::Skip
    }
}

/// Builds the cache identity of a stage from the current config: what its fingerprints hash.
pub fn stage_spec(cfg: &PipelineConfig, name: &str) -> anyhow::Result<StageSpec> {
    use serde_json::json;
    let spec = match name {
        stage::IMPORT => StageSpec::new(
            name,
            import::CODE_VERSION,
            &json!({ "format": cfg.dataset.format, "copy_into_cache": cfg.dataset.copy_into_cache }),
        ),
        stage::NORMALS => StageSpec::new(name, geometry::NORMALS_CODE_VERSION, &cfg.normals),
        stage::SEMANTICS => StageSpec::new(name, semantics::CODE_VERSION, &cfg.semantics),
        stage::SCANGRAPH => StageSpec::new(name, geometry::SCANGRAPH_CODE_VERSION, &cfg.scangraph),
        stage::RENDER => StageSpec::new(name, geometry::RENDER_CODE_VERSION, &cfg.render),
        stage::SCORE => StageSpec::new(
            name,
            score::CODE_VERSION,
            &json!({
                "features": cfg.features,
                "score": cfg.score,
                "mask_variant": cfg.semantics.mask_variant,
                "psc_level": cfg.semantics.psc_level,
            }),
        ),
        stage::TRAINSET => {
            let t = &cfg.trainpv;
            StageSpec::new(
                name,
                trainpv::TRAINSET_CODE_VERSION,
                &json!({
                    "features": cfg.features,
                    "score": cfg.score,
                    "renderer": cfg.render.renderer,
                    "trainpv": {
                        "enabled": t.enabled,
                        "random_candidates": t.random_candidates,
                        "random_max_translation_m": t.random_max_translation_m,
                        "random_max_rotation_deg": t.random_max_rotation_deg,
                        "random_seed": t.random_seed,
                        "reprojection_points": t.reprojection_points,
                    },
                }),
            )
        }
        stage::TRAIN => StageSpec::new(
            name,
            trainpv::TRAIN_CODE_VERSION,
            &json!({ "enabled": cfg.trainpv.enabled, "train": cfg.trainpv.train }),
        ),
        stage::TRAINSCORE => StageSpec::new(
            name,
            trainpv::TRAINSCORE_CODE_VERSION,
            &json!({ "features": cfg.features, "score": cfg.score, "enabled": cfg.trainpv.enabled }),
        ),
        stage::EVAL => StageSpec::new(name, eval::CODE_VERSION, &cfg.eval),
        stage::PREDICT => StageSpec::new(name, predict::CODE_VERSION, &predict::spec_config(cfg)),
        other => anyhow::bail!("unknown stage '{other}' (stages: {})", stage::ALL.join(", ")),
    }?;
    Ok(spec)
}

/// Whether a stage's items are independent, so that its runs can be sharded (`--shard I/N`).
/// Import reads the dataset as one, train's one item per variant reads every training set,
/// eval's one item reads every score.
pub fn shardable(name: &str) -> bool {
    matches!(
        name,
        stage::PREDICT
            | stage::NORMALS
            | stage::SEMANTICS
            | stage::SCANGRAPH
            | stage::RENDER
            | stage::SCORE
            | stage::TRAINSET
            | stage::TRAINSCORE
    )
}

/// Every stage's current identity (code version and config), which merged shard items must have.
pub fn stage_identities(
    cfg: &PipelineConfig,
) -> anyhow::Result<std::collections::BTreeMap<String, rp_store::StageIdentity>> {
    let mut out = std::collections::BTreeMap::new();
    for s in stage::ALL {
        let spec = stage_spec(cfg, s)?;
        out.insert(
            s.to_string(),
            rp_store::StageIdentity {
                code_version: spec.code_version,
                config_hash: spec.config_hash,
                config_json: spec.config_json,
            },
        );
    }
    Ok(out)
}

/// The stages a stage reads from directly.
pub fn upstream_of(name: &str) -> &'static [&'static str] {
    match name {
        stage::NORMALS => &[stage::IMPORT],
        stage::PREDICT => &[stage::IMPORT],
        stage::SEMANTICS => &[stage::IMPORT],
        stage::SCANGRAPH => &[stage::IMPORT, stage::NORMALS],
        stage::RENDER => &[stage::IMPORT, stage::NORMALS, stage::SEMANTICS, stage::SCANGRAPH],
        stage::SCORE => &[stage::IMPORT, stage::SEMANTICS, stage::RENDER],
        stage::TRAINSET => &[stage::IMPORT, stage::NORMALS, stage::SEMANTICS, stage::RENDER],
        stage::TRAIN => &[stage::TRAINSET],
        stage::TRAINSCORE => &[stage::IMPORT, stage::RENDER, stage::TRAIN],
        // trainscore too when it has run (eval checks it then; see eval::run).
        stage::EVAL => &[stage::IMPORT, stage::SCORE],
        _ => &[],
    }
}

/// Fails unless every stage upstream of `name` (transitively, except import whose freshness is
/// decided by the dataset files) was last run with the current config and code.
pub fn check_upstream(ctx: &Ctx<'_>, name: &str) -> anyhow::Result<()> {
    if ctx.plan.is_some() {
        // Planning reports staleness per item instead of refusing.
        return Ok(());
    }
    let mut todo: Vec<&str> = upstream_of(name).to_vec();
    let mut seen = std::collections::BTreeSet::new();
    while let Some(up) = todo.pop() {
        if !seen.insert(up) {
            continue;
        }
        let spec = stage_spec(ctx.cfg, up)?;
        rp_runner::check_upstream(ctx.store, &spec, name)?;
        todo.extend(upstream_of(up));
    }
    // Semantics (and so everything after it) reads the predict stage when it is in use.
    if name == stage::SEMANTICS || seen.contains(stage::SEMANTICS) {
        predict::check_fresh(ctx, name)?;
    }
    Ok(())
}

/// Prints a run report the same way for every stage.
pub fn report(r: &RunReport) {
    eprintln!("{}", r.summary());
    for (item, why) in r.skipped.iter().take(5) {
        eprintln!("  skipped {item}: {why}");
    }
    if r.skipped.len() > 5 {
        eprintln!("  … and {} more skipped (see `rp-inspect runs`)", r.skipped.len() - 5);
    }
}

/// Runs (or, in plan mode, plans) a stage's items through the runner.
pub fn exec<T, F>(
    ctx: &Ctx<'_>,
    spec: &StageSpec,
    items: &[rp_runner::WorkItem<T>],
    compute: F,
) -> anyhow::Result<RunReport>
where
    T: Sync,
    F: Fn(&T, &rp_runner::ItemCtx<'_>) -> anyhow::Result<rp_runner::Outcome> + Sync,
{
    if let Some(plan) = &ctx.plan {
        let entries = rp_runner::plan(ctx.store, spec, items)?;
        plan.lock().unwrap().extend(entries);
        return Ok(RunReport { stage: spec.name.clone(), ..Default::default() });
    }
    Ok(rp_runner::run(ctx.store, spec, items, &ctx.run, compute)?)
}

/// Runs one stage by name (import reads the dataset named by the config).
pub fn run_stage(ctx: &Ctx<'_>, name: &str) -> anyhow::Result<RunReport> {
    match name {
        stage::IMPORT => {
            let source = source::open_source(ctx, None)?;
            import::run(ctx, source.as_ref())
        }
        stage::NORMALS => geometry::normals(ctx),
        stage::SEMANTICS => semantics::run(ctx),
        stage::SCANGRAPH => geometry::scangraph(ctx),
        stage::RENDER => geometry::render(ctx),
        stage::SCORE => score::run(ctx),
        stage::TRAINSET => trainpv::trainset(ctx),
        stage::TRAIN => trainpv::train(ctx),
        stage::TRAINSCORE => trainpv::trainscore(ctx),
        stage::EVAL => eval::run(ctx),
        stage::PREDICT => predict::run(ctx),
        other => anyhow::bail!("unknown stage '{other}' (stages: {})", stage::ALL.join(", ")),
    }
}
