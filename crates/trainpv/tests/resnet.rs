//! The ResNet-18 extractor (candle reference): shapes, values against an unfolded-BatchNorm
//! reference, and error messages.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_trainpv::{DenseGrid, Device, FeatureExtractor, ResNet18Conv4, Tensor, TrainPvError, similarity_from_features};

/// A torchvision-named random ResNet-18 state dict (plus keys the extractor must ignore).
fn random_state_dict(seed: u64) -> HashMap<String, Tensor> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sd = HashMap::new();
    for (key, shape) in ResNet18Conv4::expected_keys() {
        let n: usize = shape.iter().product();
        let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
        let v: Vec<f32> = (0..n)
            .map(|_| {
                if key.ends_with("running_var") {
                    rng.random_range(0.5..1.5)
                } else if key.contains("bn") || key.contains("downsample.1") {
                    rng.random_range(-0.2..0.2) + if key.ends_with(".weight") { 1.0 } else { 0.0 }
                } else {
                    rng.random_range(-1.0..1.0) * (3.0 / fan_in as f32).sqrt()
                }
            })
            .collect();
        sd.insert(key, Tensor::from_vec(v, shape, &Device::Cpu).unwrap());
    }
    sd.insert("fc.weight".into(), Tensor::zeros((1000, 512), candle_core::DType::F32, &Device::Cpu).unwrap());
    sd.insert("bn1.num_batches_tracked".into(), Tensor::new(&[10i64], &Device::Cpu).unwrap());
    sd
}

#[test]
fn resnet18_layer3_has_stride_16_and_256_channels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("resnet18.safetensors");
    candle_core::safetensors::save(&random_state_dict(1), &path).unwrap();
    let net = ResNet18Conv4::from_safetensors_file(&path).unwrap();
    let (h, w) = (64, 96);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let img: Vec<f32> = (0..3 * h * w).map(|_| rng.random()).collect();
    let out = net.extract(&DenseGrid::new(3, h, w, img.clone()).unwrap()).unwrap();
    assert_eq!((out.channels, out.height, out.width), (256, h / 16, w / 16));
    assert!(out.data.iter().all(|v| v.is_finite() && *v >= 0.0)); // post-ReLU
    assert!(out.data.iter().any(|v| *v > 0.0));
    // Odd sizes follow PyTorch's floor arithmetic: each stride-2 step maps n to ceil(n/2): 50 → 25 → 13 → 7 → 4.
    let odd = net.extract(&DenseGrid::new(3, 50, 33, vec![0.5; 3 * 50 * 33]).unwrap()).unwrap();
    assert_eq!((odd.height, odd.width), (4, 3));
    // Similarity of an image with itself is 1 wherever the descriptor is non-zero.
    let grid = DenseGrid::new(3, h, w, img).unwrap();
    let s = similarity_from_features(&net, &grid, &grid, None).unwrap();
    assert_eq!((s.height, s.width), (4, 6));
    assert!(s.values.iter().all(|v| (*v - 1.0).abs() < 1e-5 || *v == 0.0));
    // Wrong input channel count is an error.
    assert!(net.extract(&DenseGrid::new(1, h, w, vec![0.0; h * w]).unwrap()).is_err());
}

/// Unfolded eval-mode reference: conv → BatchNorm with running stats, max-pool padded with −∞.
fn reference_forward(sd: &HashMap<String, Tensor>, x: &Tensor) -> Tensor {
    let t = |k: &str| sd[k].clone();
    let conv_bn = |x: &Tensor, conv: &str, bn: &str, stride: usize, pad: usize| -> Tensor {
        let y = x.conv2d(&t(&format!("{conv}.weight")), pad, stride, 1, 1).unwrap();
        let c = y.dims()[1];
        let r = |k: &str| t(&format!("{bn}.{k}")).reshape((1, c, 1, 1)).unwrap();
        let norm = y.broadcast_sub(&r("running_mean")).unwrap();
        let norm = norm.broadcast_div(&(r("running_var") + 1e-5).unwrap().sqrt().unwrap()).unwrap();
        norm.broadcast_mul(&r("weight")).unwrap().broadcast_add(&r("bias")).unwrap()
    };
    let y = conv_bn(x, "conv1", "bn1", 2, 3).relu().unwrap();
    let (n, c, h, w) = y.dims4().unwrap();
    let neg = |h: usize, w: usize| Tensor::full(-1e30f32, (n, c, h, w), &Device::Cpu).unwrap();
    let y = Tensor::cat(&[&neg(1, w), &y, &neg(1, w)], 2).unwrap();
    let y = Tensor::cat(&[&neg(h + 2, 1), &y, &neg(h + 2, 1)], 3).unwrap();
    let mut y = y.max_pool2d_with_stride(3, 2).unwrap();
    for (p, stride, down) in [
        ("layer1.0", 1, false),
        ("layer1.1", 1, false),
        ("layer2.0", 2, true),
        ("layer2.1", 1, false),
        ("layer3.0", 2, true),
        ("layer3.1", 1, false),
    ] {
        let a = conv_bn(&y, &format!("{p}.conv1"), &format!("{p}.bn1"), stride, 1).relu().unwrap();
        let a = conv_bn(&a, &format!("{p}.conv2"), &format!("{p}.bn2"), 1, 1);
        let skip = if down {
            conv_bn(&y, &format!("{p}.downsample.0"), &format!("{p}.downsample.1"), stride, 0)
        } else {
            y.clone()
        };
        y = (a + skip).unwrap().relu().unwrap();
    }
    y
}

#[test]
fn resnet18_matches_unfolded_batchnorm_reference() {
    let sd = random_state_dict(4);
    let net = ResNet18Conv4::from_tensors(&sd, "in-memory").unwrap();
    let (h, w) = (48, 40);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let img: Vec<f32> = (0..3 * h * w).map(|_| rng.random()).collect();
    let out = net.extract(&DenseGrid::new(3, h, w, img.clone()).unwrap()).unwrap();
    // Reference on the ImageNet-normalised image.
    let mean = [0.485f32, 0.456, 0.406];
    let std = [0.229f32, 0.224, 0.225];
    let norm: Vec<f32> = img.iter().enumerate().map(|(i, v)| (v - mean[i / (h * w)]) / std[i / (h * w)]).collect();
    let x = Tensor::from_vec(norm, (1, 3, h, w), &Device::Cpu).unwrap();
    let reference: Vec<f32> = reference_forward(&sd, &x).flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(reference.len(), out.data.len());
    let scale = reference.iter().fold(0f32, |m, v| m.max(v.abs()));
    let max_diff = reference.iter().zip(&out.data).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(scale > 0.0 && max_diff <= 1e-4 * scale, "max diff {max_diff} at scale {scale}");
}

#[test]
fn resnet18_missing_key_names_key_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("partial.safetensors");
    let mut sd = random_state_dict(3);
    sd.remove("layer2.0.downsample.0.weight");
    candle_core::safetensors::save(&sd, &path).unwrap();
    let err = ResNet18Conv4::from_safetensors_file(&path).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, TrainPvError::MissingKey { .. }), "{msg}");
    assert!(msg.contains("layer2.0.downsample.0.weight"), "{msg}");
    assert!(msg.contains("partial.safetensors"), "{msg}");

    let mut sd = random_state_dict(3);
    sd.insert("layer3.1.bn2.running_var".into(), Tensor::ones(255, candle_core::DType::F32, &Device::Cpu).unwrap());
    candle_core::safetensors::save(&sd, &path).unwrap();
    let msg = ResNet18Conv4::from_safetensors_file(&path).unwrap_err().to_string();
    assert!(msg.contains("layer3.1.bn2.running_var") && msg.contains("[256]"), "{msg}");

    let missing = ResNet18Conv4::from_safetensors_file(&dir.path().join("nope.safetensors")).unwrap_err();
    assert!(missing.to_string().contains("nope.safetensors"));
}

#[test]
fn expected_keys_follow_torchvision_naming() {
    let keys: Vec<String> = ResNet18Conv4::expected_keys().into_iter().map(|k| k.0).collect();
    for k in [
        "conv1.weight",
        "bn1.running_mean",
        "layer1.0.conv1.weight",
        "layer2.0.downsample.0.weight",
        "layer2.0.downsample.1.running_var",
        "layer3.1.bn2.running_var",
    ] {
        assert!(keys.iter().any(|x| x == k), "{k}");
    }
    assert!(!keys.iter().any(|k| k.starts_with("layer4") || k.starts_with("fc")));
    assert!(!keys.iter().any(|k| k.starts_with("layer1.0.downsample")));
    // conv1+bn1: 5, six blocks × 10, two downsamples × 5.
    assert_eq!(keys.len(), 5 + 6 * 10 + 2 * 5);
}
