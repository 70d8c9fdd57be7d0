//! ScoreNet: seeded initialisation, forward shapes, masking semantics, shape errors.

use rp_trainpv::{
    DType, Device, InvalidPixels, NetSpec, ScoreNet, SimilarityMap, Tensor, TrainConfig, TrainedModel, maps_to_tensors,
};

fn sin_maps(n: usize, h: usize, w: usize) -> Tensor {
    let v: Vec<f32> = (0..n * h * w).map(|i| ((i as f32) * 0.37).sin() * 0.5 + 0.5).collect();
    Tensor::from_vec(v, (n, 1, h, w), &Device::Cpu).unwrap()
}

fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_dtype(DType::F32).unwrap().to_vec1().unwrap()
}

#[test]
fn seeded_init_is_reproducible_and_pytorch_bounded() {
    let a = ScoreNet::new_seeded(NetSpec::default(), 5, DType::F32).unwrap();
    let b = ScoreNet::new_seeded(NetSpec::default(), 5, DType::F32).unwrap();
    let c = ScoreNet::new_seeded(NetSpec::default(), 6, DType::F32).unwrap();
    let shapes: Vec<Vec<usize>> = a.named_tensors().iter().map(|(_, t)| t.dims().to_vec()).collect();
    assert_eq!(
        shapes,
        vec![
            vec![32, 1, 5, 5],
            vec![32],
            vec![32, 32, 5, 5],
            vec![32],
            vec![32, 32, 5, 5],
            vec![32],
            vec![1, 32, 5, 5],
            vec![1]
        ]
    );
    for ((na, ta), ((_, tb), (_, tc))) in a.named_tensors().iter().zip(b.named_tensors().iter().zip(&c.named_tensors()))
    {
        assert_eq!(flat(ta), flat(tb), "{na}");
        assert_ne!(flat(ta), flat(tc), "{na}");
        let fan_in = if na.starts_with("conv0") { 25.0 } else { 800.0 };
        let bound = 1.0 / f32::sqrt(fan_in);
        assert!(flat(ta).iter().all(|v| v.abs() <= bound), "{na}");
    }
    assert_eq!(a.varmap().all_vars().len(), 8);
}

#[test]
fn forward_gives_one_score_per_map() {
    let net = ScoreNet::new_seeded(NetSpec::default(), 3, DType::F32).unwrap();
    let s = net.forward(&sin_maps(4, 9, 11)).unwrap();
    assert_eq!(s.dims(), &[4]);
    // Each score depends only on its own map.
    let one = net.forward(&sin_maps(4, 9, 11).narrow(0, 2, 1).unwrap()).unwrap();
    assert!((flat(&s)[2] - flat(&one)[0]).abs() < 1e-6);
    // 1×1 maps work (padding covers the kernel).
    assert_eq!(net.forward(&sin_maps(2, 1, 1)).unwrap().dims(), &[2]);
    for bad in [
        Tensor::zeros((4, 2, 9, 11), DType::F32, &Device::Cpu).unwrap(),
        Tensor::zeros((9, 11), DType::F32, &Device::Cpu).unwrap(),
        Tensor::zeros((0, 1, 9, 11), DType::F32, &Device::Cpu).unwrap(),
    ] {
        assert!(net.forward(&bad).is_err(), "{:?}", bad.dims());
    }
    let mask = Tensor::ones((4, 1, 9, 10), DType::F32, &Device::Cpu).unwrap();
    assert!(net.forward_masked(&sin_maps(4, 9, 11), Some(&mask)).is_err());
}

#[test]
fn invalid_pixels_are_zeroed_and_optionally_left_out_of_the_average() {
    let (h, w) = (8, 10);
    let values: Vec<f32> = (0..h * w).map(|i| (i as f32 * 0.1).cos() * 0.5 + 0.5).collect();
    let valid: Vec<bool> = (0..h * w).map(|i| i % 7 != 0).collect();
    let masked = SimilarityMap::new(h, w, values.clone(), Some(valid.clone())).unwrap();
    let zeroed = SimilarityMap::new(h, w, masked.masked_values(), None).unwrap();
    let cfg = TrainConfig { seed: 3, ..TrainConfig::default() };
    let zero = TrainedModel::untrained(&cfg).unwrap();
    let s = zero.score(&[masked.clone(), zeroed.clone()]).unwrap();
    // ZeroSimilarity: a mask is the same as writing zeros into the map.
    assert_eq!(s[0], s[1]);
    assert!(s[0] > 0.0);
    // MaskedAverage: the mean runs over valid pixels only. Checked exactly on a
    // 1-layer 1×1 linear net, whose score is w · mean_valid(x) + b.
    let cfg_m = TrainConfig {
        invalid_pixels: InvalidPixels::MaskedAverage,
        layers: 1,
        kernel_size: 1,
        relu_after_last: false,
        ..cfg
    };
    let avg = TrainedModel::untrained(&cfg_m).unwrap();
    let params = avg.net().named_tensors();
    let (wt, b) = (flat(&params[0].1)[0] as f64, flat(&params[1].1)[0] as f64);
    let (sum, n) =
        values.iter().zip(&valid).filter(|(_, ok)| **ok).fold((0.0, 0.0), |(s, n), (v, _)| (s + *v as f64, n + 1.0));
    let sm = avg.score(&[masked, zeroed.clone()]).unwrap();
    assert!((sm[0] as f64 - (wt * sum / n + b)).abs() < 1e-5, "{} vs {}", sm[0], wt * sum / n + b);
    let all: f64 = zeroed.values.iter().map(|v| *v as f64).sum::<f64>() / (h * w) as f64;
    assert!((sm[1] as f64 - (wt * all + b)).abs() < 1e-5);
    // A map with no valid pixel scores 0 under MaskedAverage.
    let none = SimilarityMap::new(h, w, values, Some(vec![false; h * w])).unwrap();
    assert_eq!(avg.score(&[none]).unwrap(), vec![0.0]);
}

#[test]
fn dead_final_relu_at_init_is_avoided_by_last_bias_init() {
    let maps = sin_maps(6, 12, 16);
    let dead = ScoreNet::new_seeded(NetSpec::default(), 7, DType::F32).unwrap();
    assert!(flat(&dead.forward(&maps).unwrap()).iter().all(|s| *s == 0.0));
    let spec = NetSpec { last_bias_init: Some(0.01), ..NetSpec::default() };
    let alive = ScoreNet::new_seeded(spec, 7, DType::F32).unwrap();
    assert!(flat(&alive.forward(&maps).unwrap()).iter().all(|s| *s > 0.0));
    // Only the last bias changed.
    let (a, d) = (alive.named_tensors(), dead.named_tensors());
    for i in 0..6 {
        assert_eq!(flat(&a[i].1), flat(&d[i].1));
    }
}

#[test]
fn maps_of_one_batch_must_share_a_size() {
    let a = SimilarityMap::new(2, 3, vec![0.5; 6], None).unwrap();
    let b = SimilarityMap::new(3, 2, vec![0.5; 6], None).unwrap();
    assert!(maps_to_tensors(&[&a, &b], DType::F32).is_err());
    assert!(maps_to_tensors(&[], DType::F32).is_err());
    assert!(SimilarityMap::new(2, 3, vec![0.5; 5], None).is_err());
    assert!(SimilarityMap::new(2, 3, vec![0.5; 6], Some(vec![true; 5])).is_err());
    assert!(SimilarityMap::new(2, 3, vec![f32::NAN; 6], None).is_err());
    assert!(SimilarityMap::new(0, 3, vec![], None).is_err());
    // Maps of different sizes can still be scored in one call.
    let m = TrainedModel::untrained(&TrainConfig::default()).unwrap();
    assert_eq!(m.score(&[a, b]).unwrap().len(), 2);
}
