//! Training on a small synthetic set: the loss falls, ranking beats chance, weights are reproducible.

mod common;

use common::{N_CAND, synthetic_set};
use rp_trainpv::{Backend, TrainConfig, TrainSet, TrainedModel, train};

fn quick_config() -> TrainConfig {
    TrainConfig { epochs: 12, learning_rate: 2e-3, channels: 8, batch_queries: 2, seed: 3, ..TrainConfig::default() }
}

#[test]
fn training_lowers_loss_and_ranks_better_than_chance() {
    lowers_loss_and_ranks(Backend::Fast);
}

#[test]
#[cfg(feature = "candle-reference")]
fn candle_training_lowers_loss_and_ranks_better_than_chance() {
    lowers_loss_and_ranks(Backend::Candle);
}

fn lowers_loss_and_ranks(backend: Backend) {
    let train_set = synthetic_set(40, 1);
    let val_set = synthetic_set(20, 2);
    let cfg = TrainConfig { backend, ..quick_config() };
    let before = TrainedModel::untrained(&cfg).unwrap().evaluate(&val_set).unwrap().unwrap();
    let mut reports = Vec::new();
    let model = train(&train_set, &val_set, &cfg, &mut |r| reports.push(r)).unwrap();
    for r in &reports {
        eprintln!(
            "epoch {:2} train {:.4} val {:.4} top1 {:.3} best {}",
            r.epoch,
            r.train_loss,
            r.val_loss.unwrap(),
            r.val_top1.unwrap(),
            r.is_best
        );
    }
    let after = model.evaluate(&val_set).unwrap().unwrap();
    eprintln!("before: loss {:.4} top1 {:.3}; after: loss {:.4} top1 {:.3}", before.0, before.1, after.0, after.1);
    assert_eq!(reports.len(), cfg.epochs);
    assert!(reports.last().unwrap().train_loss < reports[0].train_loss);
    assert!(after.0 < before.0 - 0.1, "val loss {} -> {}", before.0, after.0);
    let chance = 1.0 / N_CAND as f64;
    assert!(after.1 >= 3.0 * chance, "val top-1 {} vs chance {chance}", after.1);
    // The kept epoch is the one with the lowest validation loss.
    let best = reports.iter().min_by(|a, b| a.val_loss.partial_cmp(&b.val_loss).unwrap()).unwrap();
    assert_eq!(model.best_epoch, best.epoch);
    assert!((after.0 - best.val_loss.unwrap()).abs() < 1e-6);
}

#[test]
fn same_seed_gives_bit_identical_weights_and_roundtrips() {
    identical_weights_and_roundtrip(Backend::Fast);
    #[cfg(feature = "candle-reference")]
    identical_weights_and_roundtrip(Backend::Candle);
}

fn identical_weights_and_roundtrip(backend: Backend) {
    let data = synthetic_set(6, 5);
    let cfg = TrainConfig { epochs: 2, validation_fraction: 0.34, backend, ..quick_config() };
    let a = train(&data, &TrainSet::default(), &cfg, &mut |_| {}).unwrap();
    let b = train(&data, &TrainSet::default(), &cfg, &mut |_| {}).unwrap();
    let bytes = a.to_safetensors_bytes().unwrap();
    assert_eq!(bytes, b.to_safetensors_bytes().unwrap());
    let c = train(&data, &TrainSet::default(), &TrainConfig { seed: 4, ..cfg.clone() }, &mut |_| {}).unwrap();
    assert_ne!(bytes, c.to_safetensors_bytes().unwrap());

    let back = TrainedModel::from_safetensors_bytes(&bytes).unwrap();
    assert_eq!(back.config, cfg);
    assert_eq!(back.best_epoch, a.best_epoch);
    assert_eq!(back.history, a.history);
    let maps: Vec<_> = data.queries[0].candidates.iter().map(|c| c.map.clone()).collect();
    assert_eq!(a.score(&maps).unwrap(), back.score(&maps).unwrap());
    assert_eq!(back.to_safetensors_bytes().unwrap(), bytes);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let cfg = quick_config();
    let empty = TrainSet::default();
    assert!(train(&empty, &empty, &cfg, &mut |_| {}).is_err());
    let mut data = synthetic_set(2, 9);
    data.queries[1].candidates[2].reprojection_error_px = -1.0;
    assert!(train(&data, &empty, &cfg, &mut |_| {}).is_err());
    let mut data = synthetic_set(2, 9);
    data.queries[0].candidates[1].map.values.pop();
    let err = train(&data, &empty, &cfg, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("query 0"), "{err}");
    let mut data = synthetic_set(2, 9);
    data.queries[0].candidates.clear();
    assert!(train(&data, &empty, &cfg, &mut |_| {}).is_err());
    let bad = TrainConfig { kernel_size: 4, ..cfg.clone() };
    assert!(train(&synthetic_set(2, 9), &empty, &bad, &mut |_| {}).is_err());
    assert!(TrainedModel::from_safetensors_bytes(b"not a model").is_err());
    // deny_unknown_fields
    assert!(serde_json::from_str::<TrainConfig>(r#"{"epochs": 3, "lr": 1.0}"#).is_err());
    let parsed: TrainConfig = serde_json::from_str(r#"{"epochs": 3}"#).unwrap();
    assert_eq!(parsed, TrainConfig { epochs: 3, ..TrainConfig::default() });
}

/// A 2-channel model learns from its extra channel what the cosine map does not hold, and keeps
/// its channel count through serialisation; a 1-channel model on the same cosine maps cannot
/// beat chance by much; a map of the wrong channel count is refused.
#[test]
fn extra_input_channels_are_learned_and_serialised() {
    let train_set = common::extra_channel_set(40, 11);
    let val_set = common::extra_channel_set(20, 12);
    // The pipeline's guard against a final ReLU dead from the start.
    let cfg = TrainConfig { last_bias_init: Some(0.01), ..quick_config() };
    let model = train(&train_set, &val_set, &cfg, &mut |_| {}).unwrap();
    assert_eq!(model.input_channels(), 2);
    let (_, top1) = model.evaluate(&val_set).unwrap().unwrap();
    let chance = 1.0 / N_CAND as f64;
    assert!(top1 >= 0.8, "2-channel val top-1 {top1}");
    let strip = |s: &TrainSet| TrainSet {
        queries: s
            .queries
            .iter()
            .map(|q| rp_trainpv::QueryExample {
                candidates: q
                    .candidates
                    .iter()
                    .map(|c| rp_trainpv::Candidate {
                        map: rp_trainpv::SimilarityMap { extra: Vec::new(), ..c.map.clone() },
                        ..c.clone()
                    })
                    .collect(),
            })
            .collect(),
    };
    let plain = train(&strip(&train_set), &strip(&val_set), &cfg, &mut |_| {}).unwrap();
    let (_, top1_plain) = plain.evaluate(&strip(&val_set)).unwrap().unwrap();
    eprintln!("val top-1: 2 channels {top1:.3}, cosine only {top1_plain:.3}, chance {chance:.3}");
    assert!(top1_plain < 0.5, "cosine-only val top-1 {top1_plain}");
    let back = TrainedModel::from_safetensors_bytes(&model.to_safetensors_bytes().unwrap()).unwrap();
    assert_eq!(back.input_channels(), 2);
    let maps: Vec<_> = val_set.queries[0].candidates.iter().map(|c| c.map.clone()).collect();
    assert_eq!(back.score(&maps).unwrap(), model.score(&maps).unwrap());
    let e = model.score(&[strip(&val_set).queries[0].candidates[0].map.clone()]).unwrap_err().to_string();
    assert!(e.contains("channels"), "{e}");
    // A set mixing channel counts is refused, naming the map.
    let mut mixed = train_set.clone();
    mixed.queries[3].candidates[2].map.extra.clear();
    let e = train(&mixed, &TrainSet::default(), &cfg, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("training query 3") && e.contains("similarity map 2 channels"), "{e}");
}

/// Without the candle reference, `backend = "candle"` is an error naming the feature, not a panic.
#[test]
#[cfg(not(feature = "candle-reference"))]
fn the_candle_backend_without_the_feature_names_it() {
    let data = synthetic_set(4, 3);
    let cfg = TrainConfig { backend: Backend::Candle, ..quick_config() };
    let e = train(&data, &TrainSet::default(), &cfg, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("candle-reference"), "{e}");
    let fast = TrainedModel::untrained(&quick_config()).unwrap().with_backend(Backend::Candle);
    let maps: Vec<_> = data.queries[0].candidates.iter().map(|c| c.map.clone()).collect();
    assert!(fast.score(&maps).unwrap_err().to_string().contains("candle-reference"));
}
