//! The public benchmark's result file: one line `name qw qx qy qz tx ty tz` per localised query.

use std::collections::{BTreeMap, HashSet};

use rp_core::pose::qt_from_iso;

use crate::EvalError;
use crate::metrics::{MethodChoice, is_finite_pose};

/// Decimals written for quaternion and translation entries (nanometre / 1e-9 rad resolution).
pub const SUBMISSION_DECIMALS: usize = 9;

/// The submission file of one method: a line `name qw qx qy qz tx ty tz` per query with a choice
/// (the `camera_from_world` pose, quaternion with w ≥ 0), sorted by query name, fixed decimals,
/// `\n` after every line. Queries without a choice get no line.
pub fn submission(choices: &[MethodChoice]) -> Result<String, EvalError> {
    let mut lines: BTreeMap<&str, String> = BTreeMap::new();
    let mut method: Option<&str> = None;
    let mut seen: HashSet<&str> = HashSet::new();
    for c in choices {
        match method {
            Some(m) if m != c.method => {
                return Err(EvalError::MixedMethods { first: m.to_string(), second: c.method.clone() });
            }
            _ => method = Some(&c.method),
        }
        if c.query.is_empty() || c.query.chars().any(char::is_whitespace) {
            return Err(EvalError::InvalidQueryName(c.query.clone()));
        }
        if !seen.insert(&c.query) {
            return Err(EvalError::DuplicateChoice { method: c.method.clone(), query: c.query.clone() });
        }
        let Some(chosen) = &c.chosen else { continue };
        if !is_finite_pose(&chosen.camera_from_world) {
            return Err(EvalError::NonFinitePose { method: c.method.clone(), query: c.query.clone() });
        }
        let (q, t) = qt_from_iso(&chosen.camera_from_world);
        let mut line = c.query.clone();
        for v in q.iter().chain(t.iter()) {
            line.push(' ');
            line.push_str(&fixed(*v));
        }
        line.push('\n');
        lines.insert(&c.query, line);
    }
    Ok(lines.into_values().collect())
}

/// Fixed-decimal text of a value, without a minus sign on a value that rounds to zero.
fn fixed(v: f64) -> String {
    let s = format!("{v:.SUBMISSION_DECIMALS$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}
