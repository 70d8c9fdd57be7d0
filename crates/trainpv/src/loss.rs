//! The TrainPV loss: target `p = softmax(-r / min r)`, prediction `p̂ = softmax(s)`, cross-entropy.

use crate::error::{Result, TrainPvError};

/// Target distribution of paper eq. 10: `p_i = softmax_i(-r_i / max(min_k r_k, eps))`.
///
/// `eps` guards a zero minimum: with `min r = 0` the relative errors of the
/// others become huge and the target is (numerically) one-hot on the
/// zero-error candidates. Errors must be finite and ≥ 0.
pub fn target_distribution(reprojection_errors_px: &[f64], eps: f64) -> Result<Vec<f64>> {
    if reprojection_errors_px.is_empty() {
        return Err(TrainPvError::Invalid("a query needs at least one candidate".into()));
    }
    if let Some(r) = reprojection_errors_px.iter().find(|r| !(r.is_finite() && **r >= 0.0)) {
        return Err(TrainPvError::Invalid(format!("reprojection errors must be finite and >= 0, got {r}")));
    }
    let min_r = reprojection_errors_px.iter().copied().fold(f64::INFINITY, f64::min).max(eps);
    let logits: Vec<f64> = reprojection_errors_px.iter().map(|r| -r / min_r).collect();
    Ok(softmax(&logits))
}

/// Numerically stable softmax.
pub fn softmax(logits: &[f64]) -> Vec<f64> {
    let m = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = logits.iter().map(|l| (l - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// Numerically stable log-softmax.
pub fn log_softmax(logits: &[f64]) -> Vec<f64> {
    let m = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lse = m + logits.iter().map(|l| (l - m).exp()).sum::<f64>().ln();
    logits.iter().map(|l| l - lse).collect()
}

/// Cross-entropy `-Σ p_i log softmax(s)_i` of one query, on the host in f64.
pub fn cross_entropy(scores: &[f64], target: &[f64]) -> Result<f64> {
    if scores.len() != target.len() || scores.is_empty() {
        return Err(crate::error::shape_err("scores vs target", target.len(), scores.len()));
    }
    let ls = log_softmax(scores);
    Ok(-target.iter().zip(&ls).map(|(p, l)| p * l).sum::<f64>())
}

/// Cross-entropy of one query as a differentiable candle scalar.
/// `scores` and `target` are rank-1 tensors of equal length and dtype.
#[cfg(feature = "candle-reference")]
pub fn cross_entropy_tensor(scores: &candle_core::Tensor, target: &candle_core::Tensor) -> Result<candle_core::Tensor> {
    if scores.dims().len() != 1 || scores.dims() != target.dims() {
        return Err(crate::error::shape_err(
            "scores vs target tensors",
            format!("{:?}", target.dims()),
            format!("{:?}", scores.dims()),
        ));
    }
    let ls = candle_nn::ops::log_softmax(scores, candle_core::D::Minus1)?;
    Ok((ls * target)?.sum_all()?.neg()?)
}

/// Whether the highest-scoring candidate (first on ties) has the minimal
/// reprojection error (any of the minimal ones on ties).
pub fn top1_correct(scores: &[f32], reprojection_errors_px: &[f64]) -> bool {
    if scores.is_empty() || scores.len() != reprojection_errors_px.len() {
        return false;
    }
    let mut best = 0;
    for (i, s) in scores.iter().enumerate() {
        if *s > scores[best] {
            best = i;
        }
    }
    let min_r = reprojection_errors_px.iter().copied().fold(f64::INFINITY, f64::min);
    reprojection_errors_px[best] == min_r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_target(r: &[f64], expected: &[f64]) {
        let p = target_distribution(r, 1e-6).unwrap();
        for (a, b) in p.iter().zip(expected) {
            assert!((a - b).abs() < 1e-12, "{p:?} vs {expected:?}");
        }
    }

    #[test]
    fn target_uses_relative_errors() {
        // r / min r = [1, 2, 3] → softmax(-1, -2, -3).
        let e = [(-1f64).exp(), (-2f64).exp(), (-3f64).exp()];
        let z: f64 = e.iter().sum();
        check_target(&[2.0, 4.0, 6.0], &[e[0] / z, e[1] / z, e[2] / z]);
        // Scale invariance: the same relative errors give the same target.
        check_target(&[20.0, 40.0, 60.0], &[e[0] / z, e[1] / z, e[2] / z]);
        // A zero minimum makes the target one-hot on the zero-error candidates.
        check_target(&[0.0, 1.0, 0.0], &[0.5, 0.0, 0.5]);
        check_target(&[5.0], &[1.0]);
    }

    #[test]
    fn target_rejects_bad_errors() {
        assert!(target_distribution(&[], 1e-6).is_err());
        assert!(target_distribution(&[1.0, -0.5], 1e-6).is_err());
        assert!(target_distribution(&[1.0, f64::NAN], 1e-6).is_err());
    }

    #[test]
    fn cross_entropy_is_minimal_at_target() {
        let p = target_distribution(&[1.0, 2.0, 4.0], 1e-6).unwrap();
        let at: Vec<f64> = p.iter().map(|v| v.ln() + 3.0).collect(); // softmax(at) = p
        let l0 = cross_entropy(&at, &p).unwrap();
        let entropy = -p.iter().map(|v| v * v.ln()).sum::<f64>();
        assert!((l0 - entropy).abs() < 1e-12);
        assert!(cross_entropy(&[0.0, 0.0, 0.0], &p).unwrap() > l0);
        assert!(cross_entropy(&[0.0], &p).is_err());
    }

    #[test]
    fn top1() {
        assert!(top1_correct(&[0.1, 0.9, 0.3], &[5.0, 1.0, 2.0]));
        assert!(!top1_correct(&[0.1, 0.9, 0.3], &[0.5, 1.0, 2.0]));
        assert!(top1_correct(&[0.9, 0.9], &[1.0, 1.0]));
        assert!(!top1_correct(&[], &[]));
    }
}
