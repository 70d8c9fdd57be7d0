//! Criterion benches, fast vs candle backend: scoring one candidate map (dense-SIFT grid and full
//! resolution, with and without `map_pool`) and one training step of a 10-candidate query.
//!
//! Single-thread figures: `RAYON_NUM_THREADS=1 CANDLE_NUM_THREADS=1 cargo bench -p rp-trainpv`.

use std::hint::black_box;
use std::time::Duration;

use candle_core::DType;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_trainpv::{
    Adam, Backend, FastNet, MapInput, QueryInput, ScoreNet, SimilarityMap, TrainConfig, TrainedModel,
    cross_entropy_tensor, maps_to_tensors, target_distribution,
};

fn random_map(h: usize, w: usize, rng: &mut ChaCha8Rng) -> SimilarityMap {
    let v = (0..h * w).map(|_| rng.random_range(0.0..1.0)).collect();
    let valid = (0..h * w).map(|_| rng.random::<f32>() > 0.2).collect();
    SimilarityMap::new(h, w, v, Some(valid)).unwrap()
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Dense-SIFT grid of a 504×378 image (step 4): 89 rows × 120 columns.
    let grid = [random_map(89, 120, &mut rng)];
    let full = [random_map(378, 504, &mut rng)];

    let mut g = c.benchmark_group("score");
    g.sample_size(10).warm_up_time(Duration::from_secs(1));
    for (backend, name) in [(Backend::Fast, "fast"), (Backend::Candle, "candle")] {
        for map_pool in [1, 2, 4] {
            if backend == Backend::Candle && map_pool == 4 {
                continue;
            }
            let cfg = TrainConfig { backend, map_pool, ..TrainConfig::default() };
            let model = TrainedModel::untrained(&cfg).unwrap();
            g.bench_function(format!("{name} 89x120 map_pool {map_pool}"), |b| {
                b.iter(|| black_box(model.score(black_box(&grid)).unwrap()))
            });
            if map_pool == 1 || backend == Backend::Fast {
                g.bench_function(format!("{name} 378x504 map_pool {map_pool}"), |b| {
                    b.iter(|| black_box(model.score(black_box(&full)).unwrap()))
                });
            }
        }
    }
    g.finish();

    // One Adam step on one query of 10 candidates at 89×120 (and pooled by 2 and 4 for the fast path).
    let cfg = TrainConfig::default();
    let maps: Vec<SimilarityMap> = (0..10).map(|_| random_map(89, 120, &mut rng)).collect();
    let r: Vec<f64> = (0..10).map(|i| 1.0 + i as f64).collect();
    let p = target_distribution(&r, 1e-6).unwrap();
    let mut g = c.benchmark_group("train step, 10 candidates");
    g.sample_size(10).warm_up_time(Duration::from_secs(1));
    for map_pool in [1, 2, 4] {
        let pooled: Vec<SimilarityMap> = maps.iter().map(|m| m.avg_pooled(map_pool).unwrap()).collect();
        let vals: Vec<Vec<f32>> = pooled.iter().map(|m| m.masked_values()).collect();
        let masks: Vec<Vec<f32>> = pooled
            .iter()
            .map(|m| m.valid.as_ref().unwrap().iter().map(|&b| if b { 1.0 } else { 0.0 }).collect())
            .collect();
        let inputs: Vec<MapInput> = pooled
            .iter()
            .zip(vals.iter().zip(&masks))
            .map(|(m, (v, k))| MapInput { height: m.height, width: m.width, values: v, valid: Some(k) })
            .collect();
        let mut net = FastNet::new_seeded(cfg.net_spec(), 0).unwrap();
        let mut adam = Adam::new(net.num_params(), cfg.learning_rate, 0.9, 0.999, 1e-8, 0.0);
        let (h, w) = (pooled[0].height, pooled[0].width);
        g.bench_function(format!("fast {h}x{w} (map_pool {map_pool})"), |b| {
            b.iter(|| {
                let (loss, grad) = net.loss_and_grad(&[QueryInput { maps: &inputs, target: &p }]).unwrap();
                let mut params = net.params_flat();
                adam.step(&mut params, &grad).unwrap();
                net.set_params_flat(&params).unwrap();
                black_box(loss)
            })
        });
    }
    let net = ScoreNet::new_seeded(cfg.net_spec(), 0, DType::F32).unwrap();
    let refs: Vec<&SimilarityMap> = maps.iter().collect();
    let (t, mask) = maps_to_tensors(&refs, DType::F32).unwrap();
    let target = candle_core::Tensor::from_vec(p, 10, &candle_core::Device::Cpu).unwrap().to_dtype(DType::F32).unwrap();
    let mut opt =
        AdamW::new(net.vars(), ParamsAdamW { lr: cfg.learning_rate, weight_decay: 0.0, ..ParamsAdamW::default() })
            .unwrap();
    g.bench_function("candle 89x120 (map_pool 1)", |b| {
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
