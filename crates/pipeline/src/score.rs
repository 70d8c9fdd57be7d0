//! `score`: every verification method on every candidate render of a query, one item per query,
//! scores committed to the `scores` table (DensePE, the localiser's own score, included so that
//! every method ranks from the same table).

use rayon::prelude::*;
use rp_core::Grid;
use rp_runner::{ItemCtx, Outcome, Output, WorkItem};
use rp_score::{QueryDescriptors, QueryView, RenderView};
use rp_store::records::{QueryRow, ScoreRow};

use crate::catalog::Catalog;
use crate::codec::{decode_normals_u8, load_grid, mask_bools};
use crate::geometry::{MODE_GRAPH, MODE_SINGLE, render_key};
use crate::predict::{query_labels_stage, query_normals_stage};
use crate::semantics::mask_name;
use crate::source::{candidates_key, query_key};
use crate::{Ctx, check_upstream, stage, stage_spec};

/// 2: InLoc's normalisation (photo and render with the render's mask, outside pixels 0, N − 1
/// std), MATLAB's rgb2gray constants, no minimum frame count. 3: DensePNV has no score without
/// query normals; `[score] tie_break` rows.
pub const CODE_VERSION: u32 = 3;

/// Suffix of the method name of the rows holding a method's tie-break statistic
/// (`[score] tie_break`): `DensePV (tie-break)` orders candidates whose `DensePV` is equal.
pub const TIE_BREAK_SUFFIX: &str = " (tie-break)";

/// One candidate's score rows and its kept maps (named by artifact prefix).
type CandidateScores = (Vec<ScoreRow>, Vec<(String, rp_score::SimilarityMaps)>);

/// Name of the localiser's own ranking.
pub const DENSE_PE: &str = "DensePE";

/// A query's photo and what the methods compare besides it (labels, normals, semantic mask),
/// from the stages the config takes them from. Shared by `score` and TrainPV's stages.
pub(crate) struct QueryData {
    pub width: usize,
    pub height: usize,
    pub gray: Vec<f32>,
    pub labels: Option<Grid<u16>>,
    pub normals: Option<Grid<f32>>,
    /// The semantic mask (`[semantics] mask_variant`): false = a pixel of an ignored superclass.
    pub keep: Option<Vec<bool>>,
}

impl QueryData {
    /// Declares the inputs [`QueryData::load`] reads: the imported query, its semantic mask when
    /// it has labels, its predicted maps when they come from rp-predict.
    pub fn declare<T>(w: WorkItem<T>, cfg: &rp_config::PipelineConfig, row: &QueryRow, q: &str) -> WorkItem<T> {
        let mut w = w.input(stage::IMPORT, query_key(q));
        let labels_from = query_labels_stage(cfg, row);
        if labels_from.is_some() {
            w = w.input(stage::SEMANTICS, query_key(q));
        }
        if labels_from == Some(stage::PREDICT) || query_normals_stage(cfg, row) == Some(stage::PREDICT) {
            w = w.input(stage::PREDICT, query_key(q));
        }
        w
    }

    /// Loads the query's grey photo, labels, normals and semantic mask.
    pub fn load(ictx: &ItemCtx<'_>, cfg: &rp_config::PipelineConfig, row: &QueryRow, q: &str) -> anyhow::Result<Self> {
        let qk = query_key(q);
        let rgb: Grid<u8> = load_grid(ictx, stage::IMPORT, &qk, "rgb")?;
        let labels_from = query_labels_stage(cfg, row);
        let labels: Option<Grid<u16>> = labels_from.map(|from| load_grid(ictx, from, &qk, "labels")).transpose()?;
        let normals: Option<Grid<f32>> =
            query_normals_stage(cfg, row).map(|from| load_grid(ictx, from, &qk, "normals")).transpose()?;
        let variant = cfg.semantics.mask_variant;
        let keep: Option<Vec<bool>> = labels_from
            .is_some()
            .then(|| load_grid::<u8>(ictx, stage::SEMANTICS, &qk, mask_name(variant)).map(|m| mask_bools(&m)))
            .transpose()?;
        Ok(Self { width: rgb.width, height: rgb.height, gray: rp_score::rgb_to_gray(&rgb), labels, normals, keep })
    }

    /// The view the scores take.
    pub fn view(&self) -> QueryView<'_> {
        QueryView {
            width: self.width,
            height: self.height,
            gray: &self.gray,
            normals: self.normals.as_ref(),
            labels: self.labels.as_ref(),
            keep: self.keep.as_deref(),
        }
    }
}

/// Runs the scoring stage.
pub fn run(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    check_upstream(ctx, stage::SCORE)?;
    let spec = stage_spec(ctx.cfg, stage::SCORE)?;
    let cat = Catalog::load(ctx.store)?;
    let (table, _) = crate::semantics::table(ctx)?;
    let mut items = Vec::new();
    for (q, cands) in &cat.candidates {
        let info = cat.queries.get(q).ok_or_else(|| anyhow::anyhow!("candidates name unknown query {q}"))?;
        let w = WorkItem::new(q.clone(), q.clone()).input(stage::IMPORT, candidates_key(q));
        let mut w = QueryData::declare(w, ctx.cfg, &info.row, q);
        for c in cands {
            w = w.input(stage::RENDER, render_key(q, c.row.rank));
        }
        items.push(w);
    }
    let modes: Vec<&str> = [(ctx.cfg.render.single_scan, MODE_SINGLE), (ctx.cfg.render.scan_graph, MODE_GRAPH)]
        .into_iter()
        .filter_map(|(on, m)| on.then_some(m))
        .collect();
    let dsift = &ctx.cfg.features;
    let scfg = &ctx.cfg.score;
    let level = ctx.cfg.semantics.psc_level;
    let r = crate::exec(ctx, &spec, &items, |q, ictx| {
        let qd = QueryData::load(ictx, ctx.cfg, &cat.queries[q].row, q)?;
        let qv = qd.view();
        let once = if scfg.query_descriptors == QueryDescriptors::PerQuery {
            rp_score::query_descriptors_once(&qv, dsift)?
        } else {
            None
        };
        // Candidates in parallel (on the runner's pool); rows, maps and errors are taken in
        // candidate order, so the output does not depend on the thread count.
        let per_candidate = cat.candidates[q]
            .par_iter()
            .map(|c| -> anyhow::Result<CandidateScores> {
                let base = |method: &str, mode: &str, value: Option<f64>, valid_fraction: f64| ScoreRow {
                    query: q.clone(),
                    rank: c.row.rank,
                    db_image: c.row.db_image.clone(),
                    method: method.to_string(),
                    mode: mode.to_string(),
                    value,
                    valid_fraction,
                };
                let mut rows = vec![base(DENSE_PE, MODE_SINGLE, c.camera_from_world.map(|_| c.row.score), 1.0)];
                let mut maps = Vec::new();
                let rk = render_key(q, c.row.rank);
                let rendered = ictx.store.artifacts(ictx.input_fingerprint(stage::RENDER, &rk)?)?;
                for mode in &modes {
                    if !rendered.iter().any(|a| a.name == format!("{mode}.rgb")) {
                        // A skipped render (no pose): no method can score it.
                        for m in rp_score::Method::ALL {
                            rows.push(base(m.name(), mode, None, 0.0));
                        }
                        continue;
                    }
                    let rrgb: Grid<u8> = load_grid(ictx, stage::RENDER, &rk, &format!("{mode}.rgb"))?;
                    let depth: Grid<u16> = load_grid(ictx, stage::RENDER, &rk, &format!("{mode}.depth_mm"))?;
                    let rn = decode_normals_u8(&load_grid(ictx, stage::RENDER, &rk, &format!("{mode}.normals"))?);
                    let rl: Grid<u16> = load_grid(ictx, stage::RENDER, &rk, &format!("{mode}.labels"))?;
                    let rgray = rp_score::rgb_to_gray(&rrgb);
                    let valid: Vec<bool> = depth.data.iter().map(|&d| d > 0).collect();
                    let rv = RenderView { gray: &rgray, valid: &valid, normals: &rn, labels: &rl };
                    let (scores, m) = rp_score::score_candidate(&qv, &rv, once.as_ref(), dsift, scfg, &table, level)?;
                    for s in &scores {
                        rows.push(base(s.method.name(), mode, s.value, s.valid_fraction));
                    }
                    if scfg.tie_break != rp_score::TieBreak::None {
                        for s in scores.iter().filter(|s| s.method != rp_score::Method::PSC) {
                            let name = format!("{}{TIE_BREAK_SUFFIX}", s.method.name());
                            rows.push(base(&name, mode, s.tie_break, s.valid_fraction));
                        }
                    }
                    if let Some(m) = m {
                        maps.push((format!("{:02}.{mode}", c.row.rank), m));
                    }
                }
                Ok((rows, maps))
            })
            .collect::<Vec<_>>()
            .into_iter()
            // The first failing candidate in rank order, whatever the thread count.
            .collect::<anyhow::Result<Vec<_>>>()?;
        let mut out = Output::new();
        let mut rows = Vec::new();
        for (r, maps) in per_candidate {
            rows.extend(r);
            for (p, m) in maps {
                out = out
                    .grid(&format!("{p}.sd"), &m.descriptor)
                    .grid(&format!("{p}.cosine"), &m.cosine)
                    .grid(&format!("{p}.sn"), &m.normal);
            }
        }
        Ok(Outcome::Done(out.records(rows)))
    })?;
    Ok(r)
}
