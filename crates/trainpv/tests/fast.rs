//! The fast path against the candle reference: forward scores, parameter gradients, Adam training,
//! cross-loading of weights, and map pooling.

mod common;

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_trainpv::{
    Backend, DType, FastNet, InvalidPixels, MapInput, NetSpec, QueryInput, ScoreNet, SimilarityMap, Tensor,
    TrainConfig, TrainSet, TrainedModel, cross_entropy_tensor, maps_to_tensors, target_distribution, train,
};

/// Agreement bound between the f32 fast path and candle's f32 conv2d/autograd.
const MAX_REL: f64 = 1e-4;

fn random_map(h: usize, w: usize, masked: bool, rng: &mut ChaCha8Rng) -> SimilarityMap {
    random_map_with(h, w, 1, masked, rng)
}

/// A map of `channels` input channels (the extra ones in [-1, 1], as normal agreement and 0/1
/// masks are).
fn random_map_with(h: usize, w: usize, channels: usize, masked: bool, rng: &mut ChaCha8Rng) -> SimilarityMap {
    let v = (0..h * w).map(|_| rng.random_range(-0.2..1.0)).collect();
    let valid = masked.then(|| (0..h * w).map(|_| rng.random::<f32>() > 0.25).collect());
    let extra = (1..channels).map(|_| (0..h * w).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
    SimilarityMap::new(h, w, v, valid).unwrap().with_extra(extra).unwrap()
}

/// A seeded net whose weights are then perturbed by U(±0.5·bound) noise, so the test is not tied to
/// the initialiser.
fn random_net(spec: NetSpec, seed: u64) -> ScoreNet {
    let base = ScoreNet::new_seeded(spec, seed, DType::F32).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD);
    let tensors: HashMap<String, Tensor> = base
        .named_tensors()
        .into_iter()
        .map(|(n, t)| {
            let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
            let bound = v.iter().fold(0f32, |m, x| m.max(x.abs()));
            let v: Vec<f32> = v.iter().map(|x| x + rng.random_range(-0.5..0.5) * bound).collect();
            (n, Tensor::from_vec(v, t.dims(), t.device()).unwrap())
        })
        .collect();
    ScoreNet::from_tensors(spec, &tensors, "test", DType::F32).unwrap()
}

fn inputs(maps: &[SimilarityMap]) -> (Vec<Vec<f32>>, Vec<Option<Vec<f32>>>) {
    let vals = maps.iter().map(|m| m.masked_input()).collect();
    let masks =
        maps.iter().map(|m| m.valid.as_ref().map(|v| v.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect())).collect();
    (vals, masks)
}

fn map_inputs<'a>(maps: &[SimilarityMap], vals: &'a [Vec<f32>], masks: &'a [Option<Vec<f32>>]) -> Vec<MapInput<'a>> {
    maps.iter()
        .zip(vals.iter().zip(masks))
        .map(|(m, (v, k))| MapInput { height: m.height, width: m.width, values: v, valid: k.as_deref() })
        .collect()
}

fn rel(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / scale.max(1e-12)
}

#[test]
fn forward_scores_agree_with_candle() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut worst, mut dead) = (0f64, 0);
    let cases = [
        (NetSpec::default(), 13, 17, true),
        (NetSpec { invalid_pixels: InvalidPixels::MaskedAverage, ..NetSpec::default() }, 13, 17, true),
        (NetSpec { relu_after_last: false, ..NetSpec::default() }, 9, 31, false),
        (NetSpec { channels: 7, layers: 2, kernel_size: 3, ..NetSpec::default() }, 6, 3, true),
        (NetSpec { layers: 1, ..NetSpec::default() }, 2, 1, false),
        (NetSpec { invalid_pixels: InvalidPixels::MaskedAverage, ..NetSpec::default() }, 89, 120, true),
        (NetSpec::default().with_input_channels(4), 13, 17, true),
        (
            NetSpec { invalid_pixels: InvalidPixels::MaskedAverage, layers: 1, ..NetSpec::default() }
                .with_input_channels(3),
            7,
            9,
            true,
        ),
    ];
    for (ci, (spec, h, w, masked)) in cases.into_iter().enumerate() {
        for seed in 0..3u64 {
            let net = random_net(spec, seed + 10 * ci as u64);
            let fast = FastNet::from_score_net(&net).unwrap();
            let maps: Vec<SimilarityMap> =
                (0..3).map(|_| random_map_with(h, w, spec.input_channels, masked, &mut rng)).collect();
            let refs: Vec<&SimilarityMap> = maps.iter().collect();
            let (t, mask) = maps_to_tensors(&refs, DType::F32).unwrap();
            let want: Vec<f32> = net.forward_masked(&t, mask.as_ref()).unwrap().to_vec1().unwrap();
            let (vals, masks) = inputs(&maps);
            let got: Vec<f32> = map_inputs(&maps, &vals, &masks).iter().map(|m| fast.score(m).unwrap()).collect();
            let scale = want.iter().fold(0f64, |m, &x| m.max(f64::from(x).abs()));
            if scale < 1e-3 {
                // Final ReLU dead on every pixel (see `TrainConfig::last_bias_init`): nothing to compare.
                eprintln!("case {ci} seed {seed}: dead network, skipped");
                dead += 1;
                continue;
            }
            for (g, wv) in got.iter().zip(&want) {
                let e = rel(f64::from(*g), f64::from(*wv), scale);
                worst = worst.max(e);
                assert!(e < MAX_REL, "case {ci} seed {seed}: fast {g} vs candle {wv} (rel {e:.2e})");
            }
        }
    }
    eprintln!("forward: worst relative error {worst:.2e}");
    assert!(dead <= 3, "{dead} dead networks");
}

#[test]
fn gradients_agree_with_candle() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut worst = 0f64;
    for (ci, (spec, h, w)) in [
        (NetSpec::default(), 14, 19),
        (NetSpec { invalid_pixels: InvalidPixels::MaskedAverage, ..NetSpec::default() }, 11, 23),
        (NetSpec { relu_after_last: false, channels: 16, ..NetSpec::default() }, 17, 8),
        (NetSpec::default().with_input_channels(4), 12, 9),
    ]
    .into_iter()
    .enumerate()
    {
        let net = random_net(spec, 40 + ci as u64);
        let fast = FastNet::from_score_net(&net).unwrap();
        // Two queries of 4 and 3 candidates; the step loss is their mean.
        let queries: Vec<(Vec<SimilarityMap>, Vec<f64>)> = [4usize, 3]
            .iter()
            .map(|&n| {
                let maps = (0..n).map(|_| random_map_with(h, w, spec.input_channels, true, &mut rng)).collect();
                let r: Vec<f64> = (0..n).map(|_| rng.random_range(1.0..20.0)).collect();
                (maps, target_distribution(&r, 1e-6).unwrap())
            })
            .collect();
        // candle, in f32 and (as the reference) in f64 with the same weights
        let candle_grads = |dtype: DType| -> (f64, Vec<Vec<f64>>) {
            let tensors: HashMap<String, Tensor> = net.named_tensors().into_iter().collect();
            let net = ScoreNet::from_tensors(spec, &tensors, "test", dtype).unwrap();
            let mut total: Option<Tensor> = None;
            for (maps, p) in &queries {
                let refs: Vec<&SimilarityMap> = maps.iter().collect();
                let (t, mask) = maps_to_tensors(&refs, dtype).unwrap();
                let s = net.forward_masked(&t, mask.as_ref()).unwrap();
                let target = Tensor::from_vec(p.clone(), p.len(), t.device()).unwrap().to_dtype(dtype).unwrap();
                let l = cross_entropy_tensor(&s, &target).unwrap();
                total = Some(match total {
                    None => l,
                    Some(a) => (a + l).unwrap(),
                });
            }
            let mean = (total.unwrap() / queries.len() as f64).unwrap();
            let loss = mean.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap();
            let grads = mean.backward().unwrap();
            let g = net
                .vars()
                .iter()
                .map(|v| {
                    grads
                        .get(v.as_tensor())
                        .unwrap()
                        .to_dtype(DType::F64)
                        .unwrap()
                        .flatten_all()
                        .unwrap()
                        .to_vec1()
                        .unwrap()
                })
                .collect();
            (loss, g)
        };
        let (candle_loss, g32) = candle_grads(DType::F32);
        let (ref_loss, g64) = candle_grads(DType::F64);
        // fast
        let prepared: Vec<_> = queries.iter().map(|(maps, _)| inputs(maps)).collect();
        let mis: Vec<Vec<MapInput>> =
            queries.iter().zip(&prepared).map(|((maps, _), (v, m))| map_inputs(maps, v, m)).collect();
        let qs: Vec<QueryInput> =
            mis.iter().zip(&queries).map(|(maps, (_, p))| QueryInput { maps, target: p }).collect();
        let (losses, g) = fast.loss_and_grad(&qs).unwrap();
        let fast_loss = losses.iter().sum::<f64>() / losses.len() as f64;
        assert!(rel(fast_loss, ref_loss, ref_loss.abs()) < MAX_REL, "loss {fast_loss} vs {ref_loss}");
        assert!(rel(fast_loss, candle_loss, ref_loss.abs()) < MAX_REL, "loss {fast_loss} vs {candle_loss}");
        let mut off = 0;
        for (name, (want, want32)) in net.named_tensors().iter().map(|(n, _)| n).zip(g64.iter().zip(&g32)) {
            let got = &g[off..off + want.len()];
            off += want.len();
            let scale = want.iter().fold(0f64, |m, &x| m.max(x.abs()));
            if scale < 1e-9 {
                // Without the final ReLU the last bias gets Σ_i (p̂_i − p_i) = 0: nothing relative to check.
                assert!(got.iter().all(|x| x.abs() < 1e-6), "case {ci} {name}: {got:?}");
                continue;
            }
            let err = |a: &mut dyn Iterator<Item = f64>| {
                a.zip(want.iter()).map(|(x, y)| rel(x, *y, scale)).fold(0f64, f64::max)
            };
            let e = err(&mut got.iter().map(|&x| f64::from(x)));
            let e32 = err(&mut want32.iter().copied());
            let e_vs32 = got.iter().zip(want32).map(|(a, b)| rel(f64::from(*a), *b, scale)).fold(0f64, f64::max);
            eprintln!(
                "case {ci} {name}: vs candle f64: fast {e:.2e}, candle f32 {e32:.2e}; fast vs candle f32 {e_vs32:.2e} (scale {scale:.2e})"
            );
            worst = worst.max(e);
            assert!(e < MAX_REL, "case {ci} {name}: gradient rel error {e:.2e}");
        }
        assert_eq!(off, g.len());
    }
    eprintln!("gradients: worst relative error {worst:.2e}");
}

fn small_cfg(backend: Backend) -> TrainConfig {
    TrainConfig {
        epochs: 2,
        learning_rate: 1e-3,
        channels: 8,
        batch_queries: 2,
        seed: 3,
        backend,
        last_bias_init: Some(0.01),
        ..TrainConfig::default()
    }
}

fn weights(m: &TrainedModel) -> Vec<f32> {
    m.fast_net().params_flat()
}

#[test]
fn adam_training_tracks_candle() {
    let data = common::synthetic_set(6, 21);
    let fast = train(&data, &TrainSet::default(), &small_cfg(Backend::Fast), &mut |_| {}).unwrap();
    let cand = train(&data, &TrainSet::default(), &small_cfg(Backend::Candle), &mut |_| {}).unwrap();
    let init = weights(&TrainedModel::untrained(&small_cfg(Backend::Fast)).unwrap());
    let (wf, wc) = (weights(&fast), weights(&cand));
    let moved = wc.iter().zip(&init).map(|(c, i)| f64::from((c - i).abs())).fold(0f64, f64::max);
    let diff = wf.iter().zip(&wc).map(|(f, c)| f64::from((f - c).abs())).fold(0f64, f64::max);
    let mean_diff = wf.iter().zip(&wc).map(|(f, c)| f64::from((f - c).abs())).sum::<f64>() / wf.len() as f64;
    eprintln!(
        "after {} Adam steps: max |Δw| {moved:.3e}, max |fast − candle| {diff:.3e}, mean {mean_diff:.3e}",
        fast.history.len() * 3
    );
    // 6 Adam steps of lr 1e-3 move a weight by up to ~6e-3; the two paths must stay far closer.
    assert!(moved > 1e-3);
    assert!(diff < 0.05 * moved, "fast and candle weights diverged: {diff:.3e} vs moved {moved:.3e}");
    for (a, b) in fast.history.iter().zip(&cand.history) {
        assert!(rel(a.train_loss, b.train_loss, b.train_loss) < 1e-4, "{a:?} vs {b:?}");
    }
}

#[test]
fn weights_load_across_backends() {
    let data = common::synthetic_set(4, 22);
    let maps: Vec<SimilarityMap> = data.queries[1].candidates.iter().map(|c| c.map.clone()).collect();
    for backend in [Backend::Fast, Backend::Candle] {
        let model = train(&data, &TrainSet::default(), &small_cfg(backend), &mut |_| {}).unwrap();
        let bytes = model.to_safetensors_bytes().unwrap();
        let back = TrainedModel::from_safetensors_bytes(&bytes).unwrap();
        assert_eq!(back.config.backend, backend);
        assert_eq!(back.to_safetensors_bytes().unwrap(), bytes);
        let a = back.with_backend(Backend::Fast);
        let fast_scores = a.score(&maps).unwrap();
        let b = a.with_backend(Backend::Candle);
        let candle_scores = b.score(&maps).unwrap();
        let scale = candle_scores.iter().fold(0f64, |m, &x| m.max(f64::from(x).abs()));
        for (f, c) in fast_scores.iter().zip(&candle_scores) {
            assert!(rel(f64::from(*f), f64::from(*c), scale) < MAX_REL, "{backend:?}: {f} vs {c}");
        }
        assert_eq!(
            model.score(&maps).unwrap(),
            TrainedModel::from_safetensors_bytes(&bytes).unwrap().score(&maps).unwrap()
        );
    }
}

#[test]
fn map_pool_pools_before_the_network() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let maps: Vec<SimilarityMap> = (0..3).map(|_| random_map(11, 14, true, &mut rng)).collect();
    let pooled: Vec<SimilarityMap> = maps.iter().map(|m| m.avg_pooled(3).unwrap()).collect();
    assert_eq!((pooled[0].height, pooled[0].width), (4, 5));
    let cfg = TrainConfig { last_bias_init: Some(0.01), ..TrainConfig::default() };
    let plain = TrainedModel::untrained(&cfg).unwrap();
    let with_pool = TrainedModel::untrained(&TrainConfig { map_pool: 3, ..cfg.clone() }).unwrap();
    assert_eq!(with_pool.score(&maps).unwrap(), plain.score(&pooled).unwrap());
    assert!(TrainConfig { map_pool: 0, ..cfg.clone() }.validate().is_err());

    // Training on pooled maps still learns.
    let train_set = common::synthetic_set(30, 1);
    let val_set = common::synthetic_set(12, 2);
    let cfg = TrainConfig { map_pool: 2, epochs: 8, ..small_cfg(Backend::Fast) };
    let before = TrainedModel::untrained(&cfg).unwrap().evaluate(&val_set).unwrap().unwrap();
    let model = train(&train_set, &val_set, &cfg, &mut |_| {}).unwrap();
    let after = model.evaluate(&val_set).unwrap().unwrap();
    eprintln!("map_pool 2: val loss {:.4} -> {:.4}, top1 {:.3} -> {:.3}", before.0, after.0, before.1, after.1);
    assert!(after.0 < before.0 - 0.05, "val loss {} -> {}", before.0, after.0);
}

/// The fast path's own initialisation and model files (no candle in the default build) are the
/// candle reference's, bit for bit: the seeded weights, and the safetensors bytes candle writes
/// for the same tensors and metadata (1 and 4 input channels).
#[test]
fn seeded_weights_and_model_bytes_equal_candles() {
    for channels in [1, 4] {
        let cfg = TrainConfig::default();
        let spec = cfg.net_spec().with_input_channels(channels);
        for seed in [0, 7, 123_456_789] {
            let fast = FastNet::new_seeded(spec, seed).unwrap();
            let candle = FastNet::from_score_net(&ScoreNet::new_seeded(spec, seed, DType::F32).unwrap()).unwrap();
            assert_eq!(fast, candle, "channels {channels} seed {seed}");
        }
        let model = TrainedModel::untrained_with_channels(&cfg, channels).unwrap();
        let ours = model.to_safetensors_bytes().unwrap();
        // The same file written from the candle network's tensors, with the metadata read back.
        let (_, header) = safetensors::SafeTensors::read_metadata(&ours).unwrap();
        let meta = header.metadata().clone();
        let tensors = model.net().named_tensors();
        let theirs = safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), meta).unwrap();
        assert_eq!(ours, theirs, "channels {channels}");
    }
}
