//! The paper's Figure 3: percentage of queries localised as the distance threshold grows, at a
//! fixed rotation bound, one curve per method.

use crate::metrics::Evaluation;
use crate::plot::{DEFAULT_SIZE, Panel, Series, panels_plot};
use crate::{EvalError, PlotError};

/// Rotation bound of the paper's Figure 3, degrees.
pub const FIGURE3_MAX_ORIENTATION_DEG: f64 = 10.0;
/// Largest distance threshold of the curves, metres.
pub const FIGURE3_MAX_POSITION_M: f64 = 2.0;
/// Number of intervals between 0 and the largest distance (1 cm steps up to 2 m).
pub const FIGURE3_STEPS: usize = 200;

/// Curves of `methods` (all evaluated methods, in order, when empty): for distance thresholds
/// `x_k = max_position_m · k / steps`, k = 0..=steps, the percentage of ground-truth queries whose
/// pose is within `x_k` metres and `max_orientation_deg` degrees. Curve names are the method names.
pub fn accuracy_curves(
    evaluation: &Evaluation,
    methods: &[&str],
    max_orientation_deg: f64,
    max_position_m: f64,
    steps: usize,
) -> Result<Vec<Series>, EvalError> {
    let valid = |v: f64| v.is_finite() && v >= 0.0;
    if !valid(max_orientation_deg) || !valid(max_position_m) || max_position_m == 0.0 || steps == 0 {
        return Err(EvalError::InvalidCurve { max_position_m, steps, max_orientation_deg });
    }
    let selected: Vec<_> = if methods.is_empty() {
        evaluation.methods.iter().collect()
    } else {
        methods
            .iter()
            .map(|name| evaluation.method(name).ok_or_else(|| EvalError::UnknownMethod(name.to_string())))
            .collect::<Result<_, _>>()?
    };
    Ok(selected
        .into_iter()
        .map(|m| {
            // Position errors of queries within the rotation bound, sorted, swept once.
            let mut errors: Vec<f64> = m
                .queries
                .iter()
                .filter_map(|q| q.chosen.as_ref())
                .filter(|c| c.orientation_error_deg <= max_orientation_deg)
                .map(|c| c.position_error_m)
                .collect();
            errors.sort_by(f64::total_cmp);
            let total = m.queries.len();
            let mut within = 0;
            let points = (0..=steps)
                .map(|k| {
                    let x = max_position_m * k as f64 / steps as f64;
                    while within < errors.len() && errors[within] <= x {
                        within += 1;
                    }
                    (x, crate::metrics::percent(within, total))
                })
                .collect();
            Series { name: m.method.clone(), points }
        })
        .collect())
}

/// Renders curves like Figure 3 to a 900×600 PNG: y from 0 to 100 %, x from 0 to the curves' last
/// distance, a legend with every method to the right.
pub fn accuracy_plot(curves: &[Series], max_orientation_deg: f64) -> Result<Vec<u8>, PlotError> {
    let x_max = curves.iter().flat_map(|s| s.points.iter().map(|p| p.0)).fold(0.0f64, f64::max);
    let panel = Panel {
        title: format!("Queries localised within a distance, rotation error ≤ {max_orientation_deg}°"),
        x_label: "distance threshold [m]".to_string(),
        y_label: "queries localised [%]".to_string(),
        series: curves.to_vec(),
        x_range: (x_max > 0.0 && x_max.is_finite()).then_some((0.0, x_max)),
        y_range: Some((0.0, 100.0)),
    };
    panels_plot(&[panel], DEFAULT_SIZE)
}
