//! Bit-identical training across thread counts: re-runs this test binary as a child with
//! RAYON_NUM_THREADS = 1, 2 and 3 and compares the serialised weights.

mod common;

use std::process::Command;

use rp_trainpv::{Backend, TrainConfig, TrainSet, train};

const CHILD_OUT: &str = "TRAINPV_DETERMINISM_OUT";

/// Trains a small model and writes its bytes to `$TRAINPV_DETERMINISM_OUT`; a no-op otherwise.
#[test]
#[ignore = "child process of same_weights_for_any_thread_count"]
fn determinism_child() {
    let Ok(path) = std::env::var(CHILD_OUT) else { return };
    let data = common::synthetic_set(4, 11);
    let mut bytes = Vec::new();
    // Both backends; the fast one also with batches of 2 queries (12 candidates per step) and
    // validation, so gradient reduction over many candidates and parallel scoring are covered.
    let mut runs = vec![(Backend::Fast, 1, 0.0), (Backend::Fast, 2, 0.25)];
    if rp_trainpv::CANDLE_REFERENCE {
        runs.insert(0, (Backend::Candle, 1, 0.0));
    }
    for (backend, batch_queries, validation_fraction) in runs {
        let cfg = TrainConfig {
            epochs: 2,
            learning_rate: 1e-3,
            channels: 32,
            backend,
            batch_queries,
            validation_fraction,
            ..TrainConfig::default()
        };
        let model = train(&data, &TrainSet::default(), &cfg, &mut |_| {}).unwrap();
        bytes.extend(model.to_safetensors_bytes().unwrap());
        let maps: Vec<_> = data.queries[0].candidates.iter().map(|c| c.map.clone()).collect();
        for s in model.score(&maps).unwrap() {
            bytes.extend_from_slice(&s.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn same_weights_for_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut outputs = Vec::new();
    for threads in ["1", "2", "3"] {
        let out = dir.path().join(format!("t{threads}.bin"));
        let status = Command::new(&exe)
            .args(["--exact", "determinism_child", "--ignored", "--test-threads=1"])
            .env(CHILD_OUT, &out)
            .env("RAYON_NUM_THREADS", threads)
            .env("CANDLE_NUM_THREADS", threads)
            .status()
            .unwrap();
        assert!(status.success());
        outputs.push((threads, std::fs::read(&out).unwrap()));
    }
    for (t, bytes) in &outputs[1..] {
        assert!(*bytes == outputs[0].1, "weights with {t} threads differ from 1 thread");
    }
}
