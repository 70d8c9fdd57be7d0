//! Finite-difference checks of the loss gradient w.r.t. the scores and w.r.t. network weights (f64).

use rp_trainpv::{
    DType, Device, NetSpec, ScoreNet, Tensor, cross_entropy, cross_entropy_tensor, loss::softmax, target_distribution,
};

/// Central-difference step in f64.
const STEP: f64 = 1e-6;
/// Max relative error between autograd and finite differences.
const MAX_REL_ERR: f64 = 1e-5;
/// Absolute slack for the weight probes: central differences of a loss ~1 with
/// step 1e-6 carry ~1e-10 of rounding error, which dominates tiny gradients.
const FD_ABS_TOL: f64 = 1e-9;

fn rel_err(a: f64, b: f64) -> f64 {
    (a - b).abs() / (a.abs() + b.abs()).max(1e-8)
}

#[test]
fn loss_gradient_wrt_scores_matches_finite_differences() {
    let r = [3.0, 1.5, 7.0, 1.5001, 20.0];
    let p = target_distribution(&r, 1e-6).unwrap();
    let s0 = [0.3, -1.2, 0.8, 2.0, -0.1];
    let scores = candle_core::Var::from_vec(s0.to_vec(), 5, &Device::Cpu).unwrap();
    let target = Tensor::from_vec(p.clone(), 5, &Device::Cpu).unwrap();
    let loss = cross_entropy_tensor(scores.as_tensor(), &target).unwrap();
    // Tensor and host losses agree.
    let host = cross_entropy(&s0, &p).unwrap();
    assert!((loss.to_scalar::<f64>().unwrap() - host).abs() < 1e-12);
    let grads = loss.backward().unwrap();
    let g: Vec<f64> = grads.get(scores.as_tensor()).unwrap().to_vec1().unwrap();
    let phat = softmax(&s0);
    for i in 0..5 {
        let mut sp = s0;
        let mut sm = s0;
        sp[i] += STEP;
        sm[i] -= STEP;
        let fd = (cross_entropy(&sp, &p).unwrap() - cross_entropy(&sm, &p).unwrap()) / (2.0 * STEP);
        assert!(rel_err(g[i], fd) < MAX_REL_ERR, "score {i}: autograd {} vs fd {fd}", g[i]);
        // Closed form: dL/ds_i = p̂_i − p_i.
        assert!((g[i] - (phat[i] - p[i])).abs() < 1e-12);
    }
}

#[test]
fn loss_gradient_wrt_weights_matches_finite_differences() {
    let spec = NetSpec::default(); // the paper's 4 × (5×5, 32 ch)
    // Seed 3: the final ReLU is alive on these maps (seed 7, say, is dead at init; see
    // `TrainConfig::last_bias_init`), so the gradients checked are non-zero.
    let net = ScoreNet::new_seeded(spec, 3, DType::F64).unwrap();
    let (n, h, w) = (3usize, 7usize, 9usize);
    let maps: Vec<f64> =
        (0..n * h * w).map(|i| ((i as f64 * 0.37).sin() * 0.5 + 0.5) * (1.0 + (i / (h * w)) as f64 * 0.3)).collect();
    let maps = Tensor::from_vec(maps, (n, 1, h, w), &Device::Cpu).unwrap();
    let p = target_distribution(&[2.0, 1.0, 6.0], 1e-6).unwrap();
    let target = Tensor::from_vec(p, n, &Device::Cpu).unwrap();
    let loss_of = |net: &ScoreNet| -> (Tensor, f64) {
        let s = net.forward(&maps).unwrap();
        let l = cross_entropy_tensor(&s, &target).unwrap();
        let v = l.to_scalar::<f64>().unwrap();
        (l, v)
    };
    let (loss, _) = loss_of(&net);
    let grads = loss.backward().unwrap();
    let vars = net.vars();
    // (var index in conv0.w, conv0.b, conv1.w, ..., flat element index)
    let probes = [(0usize, 12usize), (0, 3), (1, 5), (2, 1000), (4, 20_000), (5, 9), (6, 77), (7, 0)];
    let mut checked_nonzero = 0;
    for (vi, ei) in probes {
        let var = &vars[vi];
        let g: Vec<f64> = grads.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let orig: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let ei = ei % orig.len();
        let shape = var.dims().to_vec();
        let with = |delta: f64| {
            let mut v = orig.clone();
            v[ei] += delta;
            var.set(&Tensor::from_vec(v, shape.clone(), &Device::Cpu).unwrap()).unwrap();
            let (_, l) = loss_of(&net);
            l
        };
        let fd = (with(STEP) - with(-STEP)) / (2.0 * STEP);
        with(0.0);
        let err = rel_err(g[ei], fd);
        assert!(
            (g[ei] - fd).abs() <= FD_ABS_TOL + MAX_REL_ERR * fd.abs(),
            "var {vi} elem {ei}: autograd {} vs fd {fd} (rel err {err})",
            g[ei]
        );
        if g[ei].abs() > 1e-9 {
            checked_nonzero += 1;
        }
        eprintln!("var {vi} elem {ei}: autograd {:.9e} fd {fd:.9e} rel err {err:.2e}", g[ei]);
    }
    // The check is meaningless on a dead network: most probes must carry gradient.
    assert!(checked_nonzero >= probes.len() - 2, "only {checked_nonzero} probes had gradient");
}
