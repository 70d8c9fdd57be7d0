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
use crate::score::{DENSE_PE, TIE_BREAK_SUFFIX};
use crate::source::{candidates_key, query_key};
use crate::{Ctx, check_upstream, stage, stage_spec};

/// 2: n/a rows and notes (missing inputs, tied top-1 picks, the submission's method), the
/// tie-break rows of `[score] tie_break`, the submission fallback. 3: the "Candidate recall" row. 4: the note of the queries the scan graph
/// turns right -> wrong and wrong -> right. 5: the candidate recall's per-query entry is the
/// candidate within the finest threshold (was the nearest in position); TrainPNV+S rows.
pub const CODE_VERSION: u32 = 5;
/// Item key of the evaluation.
pub const ITEM: &str = "table";
/// Files the evaluation writes (artifact name = file name).
pub const FILES: [&str; 6] = ["table.txt", "table.md", "table.csv", "curves.png", "errors.csv", "submission.txt"];
/// Artifact of the eval item with the warnings rp-eval prints (one a line; empty when none).
pub const WARNINGS: &str = "warnings.txt";
/// The table's ceiling row: the share of test queries with any candidate within the threshold.
pub const CANDIDATE_RECALL: &str = "Candidate recall";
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

/// The candidate a method ranks first for a query.
#[derive(Clone, Debug, PartialEq)]
pub struct Top1 {
    pub rank: i64,
    pub db_image: String,
    /// Another candidate has exactly the same score.
    pub tied: bool,
    /// Tied, and the tie-break statistic (`[score] tie_break`) rather than the localiser's rank
    /// decided.
    pub by_tie_break: bool,
}

/// One candidate's sort key: score, tie-break statistic, localiser rank.
type Key = (f64, Option<f64>, i64);

/// Whether candidate `a` ranks before `b`: the higher score; among exactly equal scores the
/// higher tie-break statistic (`[score] tie_break`; a candidate without one after those with
/// one); then the lower (better) localiser rank. Deterministic whatever the row order.
fn ranks_before(a: &Key, b: &Key) -> bool {
    use std::cmp::Ordering::*;
    let tb = match (a.1, b.1) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => Greater,
        (None, Some(_)) => Less,
        (None, None) => Equal,
    };
    a.0.total_cmp(&b.0).then(tb).then(b.2.cmp(&a.2)) == Greater
}

/// Picks the top-1 candidate of each (method, mode) from score rows: the highest value; exactly
/// equal values go to the higher tie-break statistic where `[score] tie_break` wrote one (rows
/// named `<method> (tie-break)`), then to the better (lower) localiser rank. A candidate without
/// a value never wins. Keys are `(Method@mode, query)`.
pub fn top1(scores: &[ScoreRow]) -> BTreeMap<(String, String), Top1> {
    let mut tie: BTreeMap<(String, String, i64), f64> = BTreeMap::new();
    for s in scores {
        if let (Some(base), Some(v)) = (s.method.strip_suffix(TIE_BREAK_SUFFIX), s.value)
            && v.is_finite()
        {
            tie.insert((method_id(base, &s.mode), s.query.clone(), s.rank), v);
        }
    }
    let mut by_key: BTreeMap<(String, String), Vec<(Key, &str)>> = BTreeMap::new();
    for s in scores {
        let Some(v) = s.value else { continue };
        if !v.is_finite() || s.method.ends_with(TIE_BREAK_SUFFIX) {
            continue;
        }
        let id = method_id(&s.method, &s.mode);
        let t = tie.get(&(id.clone(), s.query.clone(), s.rank)).copied();
        by_key.entry((id, s.query.clone())).or_default().push(((v, t, s.rank), &s.db_image));
    }
    by_key
        .into_iter()
        .map(|(k, cands)| {
            let mut best = &cands[0];
            for c in &cands[1..] {
                if ranks_before(&c.0, &best.0) {
                    best = c;
                }
            }
            let equal: Vec<&(Key, &str)> = cands.iter().filter(|c| c.0.0 == best.0.0).collect();
            let tied = equal.len() > 1;
            let by_tie_break = tied
                && best.0.1.is_some()
                && equal.iter().filter(|c| c.0.2 != best.0.2).all(|c| c.0.1.is_none_or(|t| t < best.0.1.unwrap()));
            (k, Top1 { rank: best.0.2, db_image: best.1.to_string(), tied, by_tie_break })
        })
        .collect()
}

/// Methods that need predicted query normals.
const NEED_NORMALS: [&str; 6] =
    ["DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S", rp_config::TRAINED_METHODS[2], rp_config::TRAINED_METHODS[3]];
/// Methods that need query labels (the semantic mask or the labels themselves).
const NEED_LABELS: [&str; 6] =
    ["PSC", "DensePV+S", "DenseNV+S", "DensePNV+S", rp_config::TRAINED_METHODS[2], rp_config::TRAINED_METHODS[3]];

/// Why a method of the table has no score for any candidate: the input the test queries lack,
/// else a generic reason.
fn missing_reason(method: &str, any_normals: bool, any_labels: bool) -> String {
    if NEED_NORMALS.contains(&method) && !any_normals {
        "no test query has predicted normals: DenseNV, DensePNV, their +S variants and TrainPNV+S have no score".into()
    } else if NEED_LABELS.contains(&method) && !any_labels {
        "no test query has semantic labels: PSC and the +S variants (TrainPNV+S too) have no score".into()
    } else if method.starts_with("TrainPV") || method.starts_with("TrainPNV") {
        "TrainPV has no score for any candidate (no model trained: rp-train needs 2 training queries with candidates)"
            .into()
    } else {
        format!("{method} has no score for any candidate")
    }
}

/// The line under the table that counts tied top-1 picks per method (methods without ties left
/// out).
fn ties_note(ties: &[(String, usize, usize)], tie_break: bool) -> String {
    let rule = if tie_break {
        "the higher [score] tie_break statistic wins, then the lower localiser rank"
    } else {
        "the lower localiser rank wins"
    };
    let parts: Vec<String> = ties
        .iter()
        .filter(|(_, n, _)| *n > 0)
        .map(|(m, n, by)| if tie_break { format!("{m} {n} ({by} by the statistic)") } else { format!("{m} {n}") })
        .collect();
    if parts.is_empty() {
        format!("tied top-1 picks (equal scores; {rule}): none")
    } else {
        format!("tied top-1 picks (equal scores; {rule}): {}", parts.join(", "))
    }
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
        rows_spec.extend(rp_config::TRAINED_METHODS.iter().map(|m| (*m, MODE_SINGLE, "trained")));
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
        // Per method: (id, tied top-1 picks, of which decided by the tie-break statistic).
        let mut ties: Vec<(String, usize, usize)> = Vec::new();
        for (m, mode, _) in &rows_spec {
            let id = method_id(m, mode);
            let (mut tied, mut by_stat) = (0, 0);
            for q in &test {
                let top = best.get(&(id.clone(), (*q).clone()));
                if let Some(t) = top {
                    tied += usize::from(t.tied);
                    by_stat += usize::from(t.by_tie_break);
                }
                let chosen = top.and_then(|t| {
                    let c = cat.candidates.get(*q)?.iter().find(|c| c.row.rank == t.rank)?;
                    Some(Chosen {
                        rank: t.rank as usize,
                        db_image: t.db_image.clone(),
                        camera_from_world: c.camera_from_world?,
                    })
                });
                choices.push(MethodChoice { method: id.clone(), query: (*q).clone(), chosen });
            }
            ties.push((id, tied, by_stat));
        }
        // A method that scored no candidate of any query lacks an input: "n/a", not 0 %.
        let has = |f: fn(&rp_store::records::QueryRow) -> bool| scored.iter().any(|q| f(&cat.queries[*q].row));
        let (any_normals, any_labels) = (has(|r| r.has_normals == 1), has(|r| r.has_labels == 1));
        let missing: BTreeMap<String, String> = rows_spec
            .iter()
            .filter(|(m, mode, _)| {
                let id = method_id(m, mode);
                !test.iter().any(|q| best.contains_key(&(id.clone(), (*q).clone())))
            })
            .map(|(m, mode, _)| (method_id(m, mode), missing_reason(m, any_normals, any_labels)))
            .collect();
        let members: Vec<&str> = ecfg.oracle.iter().map(String::as_str).collect();
        let oracle = rp_eval::oracle(&choices, &gt, &members, "Oracle")?;
        choices.extend(oracle);
        let mut evaluation = rp_eval::evaluate(&choices, &gt, &ecfg.thresholds)?;
        // The ceiling under the oracle: queries with any candidate within the threshold.
        let with_pose: BTreeMap<String, Vec<Chosen>> = test
            .iter()
            .map(|q| {
                let list = cat.candidates.get(*q).into_iter().flatten().filter_map(|c| {
                    Some(Chosen {
                        rank: c.row.rank as usize,
                        db_image: c.row.db_image.clone(),
                        camera_from_world: c.camera_from_world?,
                    })
                });
                ((*q).clone(), list.collect())
            })
            .collect();
        evaluation.methods.push(rp_eval::candidate_recall(&with_pose, &gt, &ecfg.thresholds, CANDIDATE_RECALL)?);

        let mut rows: Vec<RowSpec> = rows_spec
            .iter()
            .zip(&ties)
            .map(|((m, mode, section), (_, tied, _))| {
                let id = method_id(m, mode);
                let row = RowSpec::new(&id, section).label(m).tied_top1(*tied);
                match missing.get(&id) {
                    Some(why) => row.missing(why),
                    None => row,
                }
            })
            .collect();
        rows.push(RowSpec::new("Oracle", "oracle").label("Oracle (upper bound)").oracle(true));
        rows.push(RowSpec::new(CANDIDATE_RECALL, "oracle").label("Candidate recall").oracle(true));
        let mut table = rp_eval::build_table(&evaluation, &rows)?;
        let tie_break = ctx.cfg.score.tie_break != rp_score::TieBreak::None;
        let shown_ties: Vec<(String, usize, usize)> =
            ties.iter().filter(|(id, _, _)| !missing.contains_key(id)).cloned().collect();
        table.notes.push(ties_note(&shown_ties, tie_break));
        if let Some(line) = graph_flips_note(&evaluation, &rows_spec, &missing) {
            table.notes.push(line);
        }
        // Curves of the methods with scores (an n/a method would be a line at 0 %).
        let names: Vec<String> = rows_spec
            .iter()
            .map(|(m, mode, _)| method_id(m, mode))
            .filter(|id| !missing.contains_key(id))
            .chain(["Oracle".to_string()])
            .collect();
        let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let curves = rp_eval::accuracy_curves(
            &evaluation,
            &name_refs,
            ecfg.curve_max_rotation_deg,
            ecfg.curve_max_distance_m,
            CURVE_STEPS,
        )?;
        let png = rp_eval::accuracy_plot(&curves, ecfg.curve_max_rotation_deg)?;
        // The submission: `submission_method`, or, where it has no pose for any query (an input
        // is missing), `submission_fallback` with a warning; never an empty file.
        let of = |m: &str| -> Vec<MethodChoice> { choices.iter().filter(|c| c.method == m).cloned().collect() };
        let sub_choices = of(&ecfg.submission_method);
        anyhow::ensure!(
            !sub_choices.is_empty(),
            "[eval] submission_method '{}' is not a method of the table",
            ecfg.submission_method
        );
        let any_pose = |cs: &[MethodChoice]| cs.iter().any(|c| c.chosen.is_some());
        let mut warnings = Vec::new();
        let (sub_method, sub_choices) = if any_pose(&sub_choices) {
            (ecfg.submission_method.clone(), sub_choices)
        } else {
            let why = missing.get(&ecfg.submission_method).cloned().unwrap_or_else(|| "no pose for any query".into());
            let fallback = &ecfg.submission_fallback;
            let fb = if fallback.is_empty() { Vec::new() } else { of(fallback) };
            anyhow::ensure!(
                any_pose(&fb),
                "[eval] submission_method '{}' has no pose for any query ({why}) and {}: no submission.txt written",
                ecfg.submission_method,
                if fallback.is_empty() {
                    "[eval] submission_fallback is empty".to_string()
                } else {
                    format!("[eval] submission_fallback '{fallback}' has none either")
                }
            );
            warnings.push(format!(
                "submission.txt holds {fallback} ([eval] submission_fallback): [eval] submission_method {} has no pose for any query ({why})",
                ecfg.submission_method
            ));
            (fallback.clone(), fb)
        };
        table.notes.push(format!("submission.txt: {sub_method}"));
        table.notes.extend(warnings.iter().map(|w| format!("warning: {w}")));
        let submission = rp_eval::submission(&sub_choices)?;

        let mut out = Output::new();
        let warn_text: String = warnings.iter().map(|w| format!("{w}\n")).collect();
        out = out.array(WARNINGS, &Array::new(vec![warn_text.len()], warn_text.into_bytes()).expect("1-d"));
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
            // An n/a method has no percentages to record (its choices are rows without a pose).
            for (i, (m, d)) in evaluation.thresholds.iter().enumerate().filter(|_| !missing.contains_key(&me.method)) {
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

/// The queries the scan graph turns right → wrong and wrong → right at the first threshold, per
/// method with both modes in the table (`None` when there are none).
fn graph_flips_note(
    evaluation: &rp_eval::Evaluation,
    rows: &[(&str, &str, &str)],
    missing: &BTreeMap<String, String>,
) -> Option<String> {
    let &(m_max, deg_max) = evaluation.thresholds.first()?;
    let mut parts = Vec::new();
    for (m, mode, _) in rows.iter().filter(|(m, mode, _)| *mode == MODE_SINGLE && *m != DENSE_PE) {
        let (single, graph) = (method_id(m, mode), method_id(m, MODE_GRAPH));
        if missing.contains_key(&single) || missing.contains_key(&graph) {
            continue;
        }
        let (Some(a), Some(b)) = (evaluation.method(&single), evaluation.method(&graph)) else { continue };
        let (mut lost, mut won) = (0, 0);
        for (qa, qb) in a.queries.iter().zip(&b.queries) {
            match (qa.within(m_max, deg_max), qb.within(m_max, deg_max)) {
                (true, false) => lost += 1,
                (false, true) => won += 1,
                _ => {}
            }
        }
        parts.push(format!("{m} {lost} / {won}"));
    }
    (!parts.is_empty()).then(|| {
        format!(
            "scan graph vs single scan at {}, queries right -> wrong / wrong -> right: {}",
            rp_eval::table::column_label(m_max, deg_max),
            parts.join(", ")
        )
    })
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

/// The warnings of the evaluation in force (for instance the submission's fallback method).
pub fn warnings(store: &rp_store::Store) -> anyhow::Result<Vec<String>> {
    let a = store.load_head::<u8>(stage::EVAL, ITEM, WARNINGS)?;
    Ok(String::from_utf8_lossy(&a.data).lines().map(String::from).collect())
}

/// Every query's candidates re-ranked by one method (`Method@mode`, or `DensePE`): best first
/// (equal scores ordered as [`top1`] orders them: tie-break statistic, then localiser rank),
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
    let mut tie: BTreeMap<(String, i64), f64> = BTreeMap::new();
    for s in &scores {
        if let (Some(base), Some(v)) = (s.method.strip_suffix(TIE_BREAK_SUFFIX), s.value)
            && v.is_finite()
            && method_id(base, &s.mode) == method
        {
            tie.insert((s.query.clone(), s.rank), v);
        }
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
        let key = |v: f64, rank: i64| (v, tie.get(&(q.clone(), rank)).copied(), rank);
        list.sort_by(|a, b| match (a.0, b.0) {
            (Some(x), Some(y)) => {
                if ranks_before(&key(x, a.1), &key(y, b.1)) {
                    std::cmp::Ordering::Less
                } else if ranks_before(&key(y, b.1), &key(x, a.1)) {
                    std::cmp::Ordering::Greater
                } else {
                    std::cmp::Ordering::Equal
                }
            }
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => a.1.cmp(&b.1),
        });
        out.push((q, list.into_iter().map(|(v, _, d, p)| (d, v.unwrap_or(0.0), p)).collect()));
    }
    Ok(out)
}
