//! `eval`: the top-1 candidate of every method on every test query, its error against the
//! reference pose, and the paper's Table 1 (terminal, Markdown, CSV), the Figure 3 curves (PNG),
//! the per-query errors and the benchmark submission file, all stored as artifacts.

use std::collections::BTreeMap;

use rp_eval::{Chosen, GroundTruth, MethodChoice, RowSpec};
use rp_runner::{Outcome, Output, WorkItem};
use rp_store::Array;
use rp_store::records::{ChoiceRow, ScoreRow, SummaryRow};

use crate::catalog::Catalog;
use crate::geometry::{MODE_GRAPH, MODE_SINGLE};
use crate::import::{candidates_key, query_key};
use crate::score::DENSE_PE;
use crate::{Ctx, check_upstream, stage, stage_spec};

pub const CODE_VERSION: u32 = 1;
/// Item key of the evaluation.
pub const ITEM: &str = "table";
/// Files the evaluation writes (artifact name = file name).
pub const FILES: [&str; 6] = ["table.txt", "table.md", "table.csv", "curves.png", "errors.csv", "submission.txt"];
/// Steps of the accuracy curves.
const CURVE_STEPS: usize = 200;

/// The rows of Table 1: `(method, mode, section)`, in the paper's order.
pub fn table_rows(single: bool, graph: bool) -> Vec<(&'static str, &'static str, &'static str)> {
    let hand = ["DensePV", "PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"];
    let mut rows = vec![(DENSE_PE, MODE_SINGLE, "w/o scan-graph")];
    if single {
        rows.extend(hand.iter().map(|m| (*m, MODE_SINGLE, "w/o scan-graph")));
    }
    if graph {
        rows.extend(hand.iter().map(|m| (*m, MODE_GRAPH, "w/ scan-graph")));
    }
    rows
}

/// Internal method id `Method@mode`.
pub fn method_id(method: &str, mode: &str) -> String {
    if method == DENSE_PE { DENSE_PE.to_string() } else { format!("{method}@{mode}") }
}

/// Picks the top-1 candidate of each (method, mode) from score rows: highest value, ties to the
/// better localiser rank; a candidate without a value never wins.
pub fn top1(scores: &[ScoreRow]) -> BTreeMap<(String, String), (i64, String)> {
    let mut best: BTreeMap<(String, String), (f64, i64, String)> = BTreeMap::new();
    for s in scores {
        let Some(v) = s.value else { continue };
        if !v.is_finite() {
            continue;
        }
        let key = (method_id(&s.method, &s.mode), s.query.clone());
        let better = match best.get(&key) {
            None => true,
            Some((bv, br, _)) => v > *bv || (v == *bv && s.rank < *br),
        };
        if better {
            best.insert(key, (v, s.rank, s.db_image.clone()));
        }
    }
    best.into_iter().map(|(k, (_, r, d))| (k, (r, d))).collect()
}

/// Runs the evaluation stage.
pub fn run(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    check_upstream(ctx, stage::EVAL)?;
    let spec = stage_spec(ctx.cfg, stage::EVAL)?;
    let cat = Catalog::load(ctx.store)?;
    // Every test query with a reference pose counts (the benchmark's denominator): one without
    // candidates has no pose from any method, a failure at every threshold.
    let test: Vec<&String> = cat
        .queries
        .iter()
        .filter(|(_, i)| i.row.split == "test" && i.gt_camera_from_world.is_some())
        .map(|(q, _)| q)
        .collect();
    let scored: Vec<&String> = test.iter().copied().filter(|q| cat.candidates.contains_key(*q)).collect();
    anyhow::ensure!(!scored.is_empty(), "no test query with a reference pose and candidates to evaluate");
    let mut w = WorkItem::new(ITEM, ());
    for q in &test {
        w = w.input(stage::IMPORT, query_key(q));
    }
    for q in &scored {
        w = w.input(stage::SCORE, q.as_str()).input(stage::IMPORT, candidates_key(q));
    }
    // TrainPV rows ("trained" section) when enabled and rp-train has scored the test queries.
    let trained =
        ctx.cfg.trainpv.enabled && ctx.cfg.render.single_scan && !ctx.store.heads(stage::TRAINSCORE)?.is_empty();
    if trained {
        check_upstream(ctx, stage::TRAINSCORE)?;
        if ctx.plan.is_none() {
            rp_runner::check_upstream(ctx.store, &stage_spec(ctx.cfg, stage::TRAINSCORE)?, stage::EVAL)?;
        }
        for q in &scored {
            w = w.input(stage::TRAINSCORE, q.as_str());
        }
    }
    let items = vec![w];
    let ecfg = &ctx.cfg.eval;
    let mut rows_spec = table_rows(ctx.cfg.render.single_scan, ctx.cfg.render.scan_graph);
    if trained {
        rows_spec.push((crate::trainpv::METHOD_RANDOM, MODE_SINGLE, "trained"));
        rows_spec.push((crate::trainpv::METHOD_DPE, MODE_SINGLE, "trained"));
    }
    let r = crate::exec(ctx, &spec, &items, |_, ictx| {
        let mut scores = Vec::new();
        for q in &scored {
            scores.extend(ictx.records::<ScoreRow>(stage::SCORE, q)?);
            if trained {
                scores.extend(ictx.records::<ScoreRow>(stage::TRAINSCORE, q)?);
            }
        }
        let best = top1(&scores);
        let gt: GroundTruth =
            test.iter().map(|q| ((*q).clone(), cat.queries[*q].gt_camera_from_world.unwrap())).collect();
        let mut choices = Vec::new();
        for (m, mode, _) in &rows_spec {
            let id = method_id(m, mode);
            for q in &test {
                let chosen = best.get(&(id.clone(), (*q).clone())).and_then(|(rank, db)| {
                    let c = cat.candidates.get(*q)?.iter().find(|c| c.row.rank == *rank)?;
                    Some(Chosen { rank: *rank as usize, db_image: db.clone(), camera_from_world: c.camera_from_world? })
                });
                choices.push(MethodChoice { method: id.clone(), query: (*q).clone(), chosen });
            }
        }
        let members: Vec<&str> = ecfg.oracle.iter().map(String::as_str).collect();
        let oracle = rp_eval::oracle(&choices, &gt, &members, "Oracle")?;
        choices.extend(oracle);
        let evaluation = rp_eval::evaluate(&choices, &gt, &ecfg.thresholds)?;

        let mut rows: Vec<RowSpec> =
            rows_spec.iter().map(|(m, mode, section)| RowSpec::new(&method_id(m, mode), section).label(m)).collect();
        rows.push(RowSpec::new("Oracle", "oracle").label("Oracle (upper bound)").oracle(true));
        let table = rp_eval::build_table(&evaluation, &rows)?;
        let names: Vec<String> =
            rows_spec.iter().map(|(m, mode, _)| method_id(m, mode)).chain(["Oracle".to_string()]).collect();
        let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let curves = rp_eval::accuracy_curves(
            &evaluation,
            &name_refs,
            ecfg.curve_max_rotation_deg,
            ecfg.curve_max_distance_m,
            CURVE_STEPS,
        )?;
        let png = rp_eval::accuracy_plot(&curves, ecfg.curve_max_rotation_deg)?;
        let sub_choices: Vec<MethodChoice> =
            choices.iter().filter(|c| c.method == ecfg.submission_method).cloned().collect();
        anyhow::ensure!(
            !sub_choices.is_empty(),
            "[eval] submission_method '{}' is not a method of the table",
            ecfg.submission_method
        );
        let submission = rp_eval::submission(&sub_choices)?;

        let mut out = Output::new();
        let files: [(&str, Vec<u8>); 6] = [
            ("table.txt", table.to_terminal().into_bytes()),
            ("table.md", table.to_markdown().into_bytes()),
            ("table.csv", table.to_csv().into_bytes()),
            ("curves.png", png),
            ("errors.csv", rp_eval::errors_csv(&evaluation).into_bytes()),
            ("submission.txt", submission.into_bytes()),
        ];
        for (name, bytes) in files {
            out = out.array(name, &Array::new(vec![bytes.len()], bytes).expect("1-d"));
        }
        for me in &evaluation.methods {
            for (i, (m, d)) in evaluation.thresholds.iter().enumerate() {
                out = out.record(SummaryRow {
                    method: me.method.clone(),
                    max_position_m: *m,
                    max_orientation_deg: *d,
                    percent: me.localised_percent[i],
                    queries: evaluation.num_queries as i64,
                });
            }
            for qr in &me.queries {
                out = out.record(ChoiceRow {
                    method: me.method.clone(),
                    query: qr.query.clone(),
                    rank: qr.chosen.as_ref().map(|c| c.rank as i64),
                    db_image: qr.chosen.as_ref().map(|c| c.db_image.clone()),
                    position_error_m: qr.chosen.as_ref().map(|c| c.position_error_m),
                    orientation_error_deg: qr.chosen.as_ref().map(|c| c.orientation_error_deg),
                });
            }
        }
        Ok(Outcome::Done(out))
    })?;
    Ok(r)
}

/// Writes the evaluation's files into `dir` (atomically each) and returns the terminal table.
pub fn write_outputs(ctx: &Ctx<'_>, dir: &std::path::Path) -> anyhow::Result<String> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: cannot create output folder: {e}", dir.display()))?;
    let mut table = String::new();
    for name in FILES {
        let a = ctx.store.load_head::<u8>(stage::EVAL, ITEM, name)?;
        let path = dir.join(name);
        let tmp = dir.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, &a.data).map_err(|e| anyhow::anyhow!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, &path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        if name == "table.txt" {
            table = String::from_utf8_lossy(&a.data).to_string();
        }
    }
    Ok(table)
}

/// Every query's candidates re-ranked by one method (`Method@mode`, or `DensePE`): best first,
/// candidates without a score last (in localiser order), each with the method's score and its pose — what an InLoc `ImgList` holds. Unscored candidates (no pose, or too few
/// valid pixels) get score 0 and keep their localiser order after the scored ones.
#[allow(clippy::type_complexity)]
pub fn reranked(
    store: &rp_store::Store,
    method: &str,
) -> anyhow::Result<Vec<(String, Vec<(String, f64, Option<rp_core::Iso3>)>)>> {
    let cat = Catalog::load(store)?;
    let scores = store.current_records::<ScoreRow>(stage::SCORE)?;
    let mut by_query: BTreeMap<String, BTreeMap<i64, Option<f64>>> = BTreeMap::new();
    for s in scores.iter().filter(|s| method_id(&s.method, &s.mode) == method) {
        by_query.entry(s.query.clone()).or_default().insert(s.rank, s.value.filter(|v| v.is_finite()));
    }
    anyhow::ensure!(
        !by_query.is_empty(),
        "no scores for method '{method}' (methods are written Method@mode, e.g. DensePV@graph)"
    );
    let mut out = Vec::new();
    for (q, vals) in by_query {
        let Some(cands) = cat.candidates.get(&q) else { continue };
        let mut list: Vec<(Option<f64>, i64, String, Option<rp_core::Iso3>)> = cands
            .iter()
            .map(|c| {
                (vals.get(&c.row.rank).copied().flatten(), c.row.rank, c.row.db_image.clone(), c.camera_from_world)
            })
            .collect();
        list.sort_by(|a, b| match (a.0, b.0) {
            (Some(x), Some(y)) => y.total_cmp(&x).then(a.1.cmp(&b.1)),
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => a.1.cmp(&b.1),
        });
        out.push((q, list.into_iter().map(|(v, _, d, p)| (d, v.unwrap_or(0.0), p)).collect()));
    }
    Ok(out)
}
