//! Localisation errors per query and the percentage of queries localised within (metres, degrees)
//! bounds, as the InLoc benchmark and the paper's Table 1 report them.

use std::collections::{BTreeMap, HashMap, HashSet};

use rp_core::Iso3;
use rp_core::pose::{orientation_error_rad, position_error_m};

use crate::EvalError;

/// The threshold pairs `(metres, degrees)` of the paper's Table 1.
pub const PAPER_THRESHOLDS: [(f64, f64); 4] = [(0.25, 5.0), (0.5, 5.0), (1.0, 10.0), (2.0, 10.0)];

/// Ground-truth `camera_from_world` per query name.
pub type GroundTruth = BTreeMap<String, Iso3>;

/// The candidate a method ranked first for a query.
#[derive(Debug, Clone, PartialEq)]
pub struct Chosen {
    /// Rank of the candidate in the localizer's list (0-based or 1-based, as the caller numbers them).
    pub rank: usize,
    /// Database image the candidate pose came from.
    pub db_image: String,
    pub camera_from_world: Iso3,
}

/// What one method chose for one query; `chosen` is `None` where the method had no valid candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodChoice {
    pub method: String,
    pub query: String,
    pub chosen: Option<Chosen>,
}

/// Errors of one method on one ground-truth query.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryResult {
    pub query: String,
    /// `None`: the method chose nothing for this query (or gave no entry for it), so it is not localised.
    pub chosen: Option<ChosenError>,
}

/// A chosen candidate with its errors against the ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct ChosenError {
    pub rank: usize,
    pub db_image: String,
    pub position_error_m: f64,
    pub orientation_error_deg: f64,
}

impl QueryResult {
    /// Whether the query counts as localised within `max_position_m` and `max_orientation_deg`
    /// (both bounds inclusive, as in "differ by no more than X metres and Y degrees").
    pub fn within(&self, max_position_m: f64, max_orientation_deg: f64) -> bool {
        self.chosen
            .as_ref()
            .is_some_and(|c| c.position_error_m <= max_position_m && c.orientation_error_deg <= max_orientation_deg)
    }
}

/// One method's results.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodEvaluation {
    pub method: String,
    /// One entry per ground-truth query, sorted by query name.
    pub queries: Vec<QueryResult>,
    /// Per threshold pair (in the order given), the percentage of ground-truth queries localised.
    pub localised_percent: Vec<f64>,
    /// Choices this method made for queries that have no ground truth; they are not counted.
    pub ignored_without_ground_truth: usize,
}

impl MethodEvaluation {
    /// Percentage of this method's ground-truth queries localised within the bounds.
    pub fn percent_within(&self, max_position_m: f64, max_orientation_deg: f64) -> f64 {
        percent(
            self.queries.iter().filter(|q| q.within(max_position_m, max_orientation_deg)).count(),
            self.queries.len(),
        )
    }
}

/// Results of every method on the same ground-truth queries and thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// `(metres, degrees)` pairs, in the order given.
    pub thresholds: Vec<(f64, f64)>,
    /// Number of queries with ground truth: the denominator of every percentage.
    pub num_queries: usize,
    /// Methods in the order of their first appearance in the choices.
    pub methods: Vec<MethodEvaluation>,
}

impl Evaluation {
    /// The results of a method by name.
    pub fn method(&self, name: &str) -> Option<&MethodEvaluation> {
        self.methods.iter().find(|m| m.method == name)
    }
}

pub(crate) fn percent(count: usize, total: usize) -> f64 {
    if total == 0 { 0.0 } else { 100.0 * count as f64 / total as f64 }
}

pub(crate) fn is_finite_pose(pose: &Iso3) -> bool {
    pose.translation.vector.iter().chain(pose.rotation.coords.iter()).all(|v| v.is_finite())
}

pub(crate) fn check_ground_truth(gt: &GroundTruth) -> Result<(), EvalError> {
    if gt.is_empty() {
        return Err(EvalError::EmptyGroundTruth);
    }
    match gt.iter().find(|(_, pose)| !is_finite_pose(pose)) {
        Some((query, _)) => Err(EvalError::NonFiniteGroundTruth { query: query.clone() }),
        None => Ok(()),
    }
}

/// Errors of one chosen pose against the ground truth, orientation converted to degrees.
pub(crate) fn errors_of(chosen: &Chosen, gt: &Iso3) -> ChosenError {
    ChosenError {
        rank: chosen.rank,
        db_image: chosen.db_image.clone(),
        position_error_m: position_error_m(&chosen.camera_from_world, gt),
        orientation_error_deg: orientation_error_rad(&chosen.camera_from_world, gt).to_degrees(),
    }
}

/// Groups choices by method (order of first appearance), rejecting duplicates and non-finite poses.
pub(crate) fn group_by_method(choices: &[MethodChoice]) -> Result<Vec<(&str, Vec<&MethodChoice>)>, EvalError> {
    let mut order: Vec<(&str, Vec<&MethodChoice>)> = Vec::new();
    let mut index: HashMap<&str, usize> = HashMap::new();
    let mut seen: HashSet<(&str, &str)> = HashSet::new();
    for choice in choices {
        if !seen.insert((&choice.method, &choice.query)) {
            return Err(EvalError::DuplicateChoice { method: choice.method.clone(), query: choice.query.clone() });
        }
        if choice.chosen.as_ref().is_some_and(|c| !is_finite_pose(&c.camera_from_world)) {
            return Err(EvalError::NonFinitePose { method: choice.method.clone(), query: choice.query.clone() });
        }
        let i = *index.entry(&choice.method).or_insert_with(|| {
            order.push((&choice.method, Vec::new()));
            order.len() - 1
        });
        order[i].1.push(choice);
    }
    Ok(order)
}

pub(crate) fn check_thresholds(thresholds: &[(f64, f64)]) -> Result<(), EvalError> {
    for &(position_m, orientation_deg) in thresholds {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(position_m) || !ok(orientation_deg) {
            return Err(EvalError::InvalidThreshold { position_m, orientation_deg });
        }
    }
    Ok(())
}

/// Evaluates every method's choices against the ground truth.
///
/// Each method is scored on every ground-truth query: a query for which the method has no entry, or
/// an entry with `chosen: None`, counts as not localised. Choices for queries without ground truth
/// are ignored (and counted in [`MethodEvaluation::ignored_without_ground_truth`]). Methods keep the
/// order of their first appearance in `choices`.
pub fn evaluate(
    choices: &[MethodChoice],
    gt: &GroundTruth,
    thresholds: &[(f64, f64)],
) -> Result<Evaluation, EvalError> {
    check_ground_truth(gt)?;
    check_thresholds(thresholds)?;
    let groups = group_by_method(choices)?;
    let methods = groups
        .into_iter()
        .map(|(method, list)| {
            let by_query: HashMap<&str, &MethodChoice> = list.iter().map(|c| (c.query.as_str(), *c)).collect();
            let queries: Vec<QueryResult> = gt
                .iter()
                .map(|(query, gt_pose)| QueryResult {
                    query: query.clone(),
                    chosen: by_query.get(query.as_str()).and_then(|c| c.chosen.as_ref()).map(|c| errors_of(c, gt_pose)),
                })
                .collect();
            let localised_percent = thresholds
                .iter()
                .map(|&(m, deg)| percent(queries.iter().filter(|q| q.within(m, deg)).count(), queries.len()))
                .collect();
            let ignored_without_ground_truth = list.iter().filter(|c| !gt.contains_key(&c.query)).count();
            MethodEvaluation { method: method.to_string(), queries, localised_percent, ignored_without_ground_truth }
        })
        .collect();
    Ok(Evaluation { thresholds: thresholds.to_vec(), num_queries: gt.len(), methods })
}

/// Quotes a CSV field when it holds a comma, quote or line break (RFC 4180).
pub(crate) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

/// Per-query errors of every method as CSV:
/// `method,query,rank,db_image,position_error_m,orientation_error_deg`, methods in evaluation order,
/// queries sorted by name; the last four fields are empty where the method chose nothing.
pub fn errors_csv(evaluation: &Evaluation) -> String {
    let mut out = String::from("method,query,rank,db_image,position_error_m,orientation_error_deg\n");
    for m in &evaluation.methods {
        for q in &m.queries {
            out.push_str(&csv_field(&m.method));
            out.push(',');
            out.push_str(&csv_field(&q.query));
            match &q.chosen {
                Some(c) => out.push_str(&format!(
                    ",{},{},{:.6},{:.6}\n",
                    c.rank,
                    csv_field(&c.db_image),
                    c.position_error_m,
                    c.orientation_error_deg
                )),
                None => out.push_str(",,,,\n"),
            }
        }
    }
    out
}
