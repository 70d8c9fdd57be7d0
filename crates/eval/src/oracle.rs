//! The oracle of the paper's §5: per query, the best top-1 pose among several methods, chosen with
//! the ground truth (an upper bound on what combining those methods could reach).

use std::collections::HashMap;

use crate::EvalError;
use crate::metrics::{Chosen, GroundTruth, MethodChoice, check_ground_truth, errors_of, group_by_method};

/// The members of the paper's oracle, as the caller is expected to name the methods.
pub const PAPER_ORACLE_MEMBERS: [&str; 4] =
    ["DensePV", "DensePV w/ scan-graph", "DensePV+S w/ scan-graph", "DensePNV w/ scan-graph"];

/// Builds the choices of an oracle method called `name` from the top-1 poses of `members`.
///
/// "Smallest error" is lexicographic: the smallest position error wins; equal position errors are
/// decided by the smaller orientation error, then by the order of `members` (earlier wins). Position
/// comes first because the failures verification has to catch are wrong places, metres off, while the
/// rotation bounds (5°, 10°) are loose for a pose at the right place; note that this rule can still
/// prefer a pose 0.1 m / 30° off over one 0.2 m / 2° off.
///
/// The result has one entry per ground-truth query, sorted by name; `chosen` is `None` where no
/// member chose a pose. The chosen pose keeps the member's rank and database image. Queries without
/// ground truth get no entry (the oracle cannot judge them).
pub fn oracle(
    choices: &[MethodChoice],
    gt: &GroundTruth,
    members: &[&str],
    name: &str,
) -> Result<Vec<MethodChoice>, EvalError> {
    check_ground_truth(gt)?;
    if members.is_empty() {
        return Err(EvalError::NoOracleMembers);
    }
    let groups = group_by_method(choices)?;
    let mut member_choices: Vec<HashMap<&str, &Chosen>> = Vec::with_capacity(members.len());
    for (i, member) in members.iter().enumerate() {
        if members[..i].contains(member) {
            return Err(EvalError::DuplicateMethod(member.to_string()));
        }
        let (_, list) =
            groups.iter().find(|(m, _)| m == member).ok_or_else(|| EvalError::UnknownMethod(member.to_string()))?;
        member_choices.push(list.iter().filter_map(|c| c.chosen.as_ref().map(|p| (c.query.as_str(), p))).collect());
    }
    Ok(gt
        .iter()
        .map(|(query, gt_pose)| {
            let best = member_choices
                .iter()
                .filter_map(|by_query| by_query.get(query.as_str()).copied())
                .map(|c| (errors_of(c, gt_pose), c))
                // `min_by` keeps the first of equal elements, so earlier members win ties.
                .min_by(|(a, _), (b, _)| {
                    a.position_error_m
                        .total_cmp(&b.position_error_m)
                        .then(a.orientation_error_deg.total_cmp(&b.orientation_error_deg))
                });
            MethodChoice { method: name.to_string(), query: query.clone(), chosen: best.map(|(_, c)| c.clone()) }
        })
        .collect())
}

/// Percentage of ground-truth queries for which `method`'s pose is better than `reference`'s, with
/// "better" as in [`oracle`] (smaller position error, then smaller orientation error) and any pose
/// better than none. The paper reports DenseNV+S beating its oracle on about 9 % of the queries.
pub fn percent_better(evaluation: &crate::Evaluation, method: &str, reference: &str) -> Result<f64, EvalError> {
    let find = |name: &str| evaluation.method(name).ok_or_else(|| EvalError::UnknownMethod(name.to_string()));
    let (m, r) = (find(method)?, find(reference)?);
    // Both list every ground-truth query in the same (sorted) order.
    let better = m
        .queries
        .iter()
        .zip(&r.queries)
        .filter(|(a, b)| match (&a.chosen, &b.chosen) {
            (Some(a), Some(b)) => {
                a.position_error_m
                    .total_cmp(&b.position_error_m)
                    .then(a.orientation_error_deg.total_cmp(&b.orientation_error_deg))
                    == std::cmp::Ordering::Less
            }
            (Some(_), None) => true,
            _ => false,
        })
        .count();
    Ok(crate::metrics::percent(better, m.queries.len()))
}

/// The ceiling of every verification method: per threshold, the percentage of ground-truth queries
/// for which *any* of their candidates lies within it (no method that picks one of the candidates
/// can do better). Its per-query entry, for the error listing, is the candidate within the finest
/// threshold (the first of `thresholds` any candidate meets), nearest the ground truth among those
/// (position error, then orientation error, then the lower rank, as [`oracle`] orders poses); with
/// no candidate within any threshold, the nearest. With nested thresholds (each containing the one
/// before, as the paper's) the entries then reproduce every column: a query counts within a
/// threshold exactly when its entry is. The candidate nearest in position alone would not: it can
/// miss the orientation bound that another, slightly farther candidate meets.
///
/// `candidates` maps a query to its candidates with a pose (candidates without one cannot be
/// within any threshold); a ground-truth query missing from it has none. Queries of `candidates`
/// without ground truth are counted in `ignored_without_ground_truth`.
pub fn candidate_recall(
    candidates: &std::collections::BTreeMap<String, Vec<Chosen>>,
    gt: &GroundTruth,
    thresholds: &[(f64, f64)],
    name: &str,
) -> Result<crate::MethodEvaluation, EvalError> {
    check_ground_truth(gt)?;
    crate::metrics::check_thresholds(thresholds)?;
    let mut queries = Vec::with_capacity(gt.len());
    let mut within = vec![0usize; thresholds.len()];
    for (query, gt_pose) in gt {
        let errors: Vec<crate::ChosenError> = match candidates.get(query) {
            Some(list) => {
                if list.iter().any(|c| !crate::metrics::is_finite_pose(&c.camera_from_world)) {
                    return Err(EvalError::NonFinitePose { method: name.to_string(), query: query.clone() });
                }
                list.iter().map(|c| errors_of(c, gt_pose)).collect()
            }
            None => Vec::new(),
        };
        for (count, &(m, deg)) in within.iter_mut().zip(thresholds) {
            *count += usize::from(errors.iter().any(|e| e.position_error_m <= m && e.orientation_error_deg <= deg));
        }
        let finest = |e: &crate::ChosenError| {
            thresholds.iter().position(|&(m, deg)| e.position_error_m <= m && e.orientation_error_deg <= deg)
        };
        let entry = errors.into_iter().min_by(|a, b| {
            finest(a)
                .unwrap_or(usize::MAX)
                .cmp(&finest(b).unwrap_or(usize::MAX))
                .then(a.position_error_m.total_cmp(&b.position_error_m))
                .then(a.orientation_error_deg.total_cmp(&b.orientation_error_deg))
                .then(a.rank.cmp(&b.rank))
        });
        queries.push(crate::QueryResult { query: query.clone(), chosen: entry });
    }
    let ignored_without_ground_truth = candidates.keys().filter(|q| !gt.contains_key(*q)).count();
    Ok(crate::MethodEvaluation {
        method: name.to_string(),
        localised_percent: within.iter().map(|&n| crate::metrics::percent(n, gt.len())).collect(),
        queries,
        ignored_without_ground_truth,
    })
}
