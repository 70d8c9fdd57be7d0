//! Shared helpers of the integration tests: a synthetic TrainPV training set.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_trainpv::{Candidate, QueryExample, SimilarityMap, TrainSet};

/// Map size of the synthetic set.
pub const H: usize = 12;
pub const W: usize = 16;
/// Candidates per synthetic query.
pub const N_CAND: usize = 6;

/// Queries whose right candidate (smallest r) has a coherent block of high
/// similarity, while wrong candidates get scattered bright pixels with 60 % of
/// that mass over the same noise floor. The right candidate sits at a random index.
pub fn synthetic_set(n_queries: usize, seed: u64) -> TrainSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut queries = Vec::new();
    for _ in 0..n_queries {
        let right = rng.random_range(0..N_CAND);
        let mut candidates = Vec::new();
        for i in 0..N_CAND {
            let mut v: Vec<f32> = (0..H * W).map(|_| rng.random_range(0.0..0.5)).collect();
            let (bh, bw) = (5, 6);
            let r_px = if i == right {
                let (y0, x0) = (rng.random_range(0..H - bh), rng.random_range(0..W - bw));
                for y in y0..y0 + bh {
                    for x in x0..x0 + bw {
                        v[y * W + x] += 0.4;
                    }
                }
                rng.random_range(0.5..2.0)
            } else {
                for _ in 0..(bh * bw * 6 / 10) {
                    v[rng.random_range(0..H * W)] += 0.4;
                }
                rng.random_range(5.0..40.0)
            };
            let valid: Vec<bool> = (0..H * W).map(|_| rng.random::<f32>() > 0.05).collect();
            candidates.push(Candidate {
                map: SimilarityMap::new(H, W, v, Some(valid)).unwrap(),
                reprojection_error_px: r_px,
            });
        }
        queries.push(QueryExample { candidates });
    }
    TrainSet { queries }
}

/// Queries whose cosine maps carry no signal (the same noise distribution for every candidate)
/// and whose second channel does: the right candidate's is mostly 1 (normals agree), the wrong
/// ones' mostly 0. Only a network that sees the extra channel can rank them.
#[allow(dead_code)] // training.rs only
pub fn extra_channel_set(n_queries: usize, seed: u64) -> TrainSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut queries = Vec::new();
    for _ in 0..n_queries {
        let right = rng.random_range(0..N_CAND);
        let candidates = (0..N_CAND)
            .map(|i| {
                let v: Vec<f32> = (0..H * W).map(|_| rng.random_range(0.0..1.0)).collect();
                let p = if i == right { 0.8 } else { 0.2 };
                let agree: Vec<f32> = (0..H * W).map(|_| f32::from(u8::from(rng.random::<f64>() < p))).collect();
                let valid: Vec<bool> = (0..H * W).map(|_| rng.random::<f32>() > 0.05).collect();
                let map = SimilarityMap::new(H, W, v, Some(valid)).unwrap().with_extra(vec![agree]).unwrap();
                let r_px = if i == right { rng.random_range(0.5..2.0) } else { rng.random_range(5.0..40.0) };
                Candidate { map, reprojection_error_px: r_px }
            })
            .collect();
        queries.push(QueryExample { candidates });
    }
    TrainSet { queries }
}
