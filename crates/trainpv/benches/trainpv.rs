//! Criterion benches: scoring one candidate map (dense-SIFT grid and full resolution) and one training step.

use std::hint::black_box;

use candle_core::DType;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_trainpv::{
    ScoreNet, SimilarityMap, TrainConfig, TrainedModel, cross_entropy_tensor, maps_to_tensors, target_distribution,
};

fn random_map(h: usize, w: usize, rng: &mut ChaCha8Rng) -> SimilarityMap {
    let v = (0..h * w).map(|_| rng.random_range(0.0..1.0)).collect();
    let valid = (0..h * w).map(|_| rng.random::<f32>() > 0.2).collect();
    SimilarityMap::new(h, w, v, Some(valid)).unwrap()
}

fn bench(c: &mut Criterion) {
    let cfg = TrainConfig::default();
    let model = TrainedModel::untrained(&cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Dense-SIFT grid of a 504×378 image (step 4): 89 rows × 120 columns.
    let grid = [random_map(89, 120, &mut rng)];
    c.bench_function("score one candidate 89x120", |b| b.iter(|| black_box(model.score(black_box(&grid)).unwrap())));
    let full = [random_map(378, 504, &mut rng)];
    let mut g = c.benchmark_group("full-res");
    g.sample_size(10);
    g.bench_function("score one candidate 378x504", |b| b.iter(|| black_box(model.score(black_box(&full)).unwrap())));
    g.finish();

    // One Adam step on one query of 10 candidates at 89×120.
    let net = ScoreNet::new_seeded(cfg.net_spec(), 0, DType::F32).unwrap();
    let maps: Vec<SimilarityMap> = (0..10).map(|_| random_map(89, 120, &mut rng)).collect();
    let refs: Vec<&SimilarityMap> = maps.iter().collect();
    let (t, mask) = maps_to_tensors(&refs, DType::F32).unwrap();
    let r: Vec<f64> = (0..10).map(|i| 1.0 + i as f64).collect();
    let p = target_distribution(&r, 1e-6).unwrap();
    let target = candle_core::Tensor::from_vec(p, 10, &candle_core::Device::Cpu).unwrap().to_dtype(DType::F32).unwrap();
    let mut opt =
        AdamW::new(net.vars(), ParamsAdamW { lr: cfg.learning_rate, weight_decay: 0.0, ..ParamsAdamW::default() })
            .unwrap();
    let mut g = c.benchmark_group("train");
    g.sample_size(10);
    g.bench_function("train step, 10 candidates 89x120", |b| {
        b.iter(|| {
            let s = net.forward_masked(&t, mask.as_ref()).unwrap();
            let loss = cross_entropy_tensor(&s, &target).unwrap();
            opt.backward_step(&loss).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
