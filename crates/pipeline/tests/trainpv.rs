//! TrainPV stages on the tiny preset: weights, one epoch row per epoch and variant, a TrainPV
//! score for every test candidate, the "trained" rows of the table, and a no-op rerun.

use rp_pipeline::{Ctx, run_stage, stage};
use rp_store::records::{EpochRow, ScoreRow};

#[test]
fn trainpv_stages_on_the_tiny_preset() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let mut cfg = rp_config::PipelineConfig::load(std::path::Path::new(&format!("{root}/pipeline.toml"))).unwrap();
    cfg.semantics.superclass_csv = format!("{root}/{}", cfg.semantics.superclass_csv);
    cfg.run.progress = false;
    cfg.trainpv.train.epochs = 3;
    cfg.trainpv.random_candidates = 5;
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("dataset");
    rp_dataset::generate_to_dir(cfg.preset("tiny").unwrap(), &dataset).unwrap();
    cfg.dataset.path = dataset.to_string_lossy().into_owned();
    let store = rp_store::Store::open(&tmp.path().join("cache"), &cfg.store).unwrap();
    let ctx = Ctx::new(&store, &cfg, "pipeline.toml".into());
    for s in stage::ALL {
        run_stage(&ctx, s).unwrap_or_else(|e| panic!("stage {s}: {e:#}"));
    }

    for v in rp_pipeline::trainpv::VARIANTS {
        let model = store.load_head::<u8>(stage::TRAIN, v, "model").unwrap();
        let m = rp_trainpv::TrainedModel::from_safetensors_bytes(&model.data).unwrap();
        assert_eq!(m.history.len(), 3);
        let png = store.load_head::<u8>(stage::TRAIN, v, "curve.png").unwrap();
        assert_eq!(&png.data[1..4], b"PNG");
    }
    let epochs = store.current_records::<EpochRow>(stage::TRAIN).unwrap();
    for v in rp_pipeline::trainpv::VARIANTS {
        let mut e: Vec<i64> = epochs.iter().filter(|r| r.variant == v).map(|r| r.epoch).collect();
        e.sort_unstable();
        assert_eq!(e, vec![1, 2, 3], "epoch rows of {v}");
        assert_eq!(epochs.iter().filter(|r| r.variant == v && r.best == 1).count(), 1);
    }

    let cat = rp_pipeline::catalog::Catalog::load(&store).unwrap();
    let scores = store.current_records::<ScoreRow>(stage::TRAINSCORE).unwrap();
    let mut n_test = 0;
    for (q, cands) in &cat.candidates {
        if cat.queries[q].row.split != "test" {
            continue;
        }
        for c in cands {
            n_test += 1;
            for method in rp_config::TRAINED_METHODS {
                let row = scores.iter().find(|s| s.query == *q && s.rank == c.row.rank && s.method == method);
                let row = row.unwrap_or_else(|| panic!("no {method} score for {q} rank {}", c.row.rank));
                if c.camera_from_world.is_some() {
                    assert!(row.value.is_some_and(f64::is_finite), "{method} {q} {}", c.row.rank);
                }
            }
        }
    }
    assert!(n_test > 0);
    let table = store.load_head::<u8>(stage::EVAL, rp_pipeline::eval::ITEM, "table.txt").unwrap();
    let table = String::from_utf8(table.data).unwrap();
    assert!(table.contains("-- trained --"), "{table}");
    for m in rp_config::TRAINED_METHODS {
        assert!(table.contains(m), "no {m} row:\n{table}");
    }
    // TrainPNV+S sees the cosine map and three more channels; TrainPV the cosine map only.
    for v in rp_pipeline::trainpv::VARIANTS {
        let model = store.load_head::<u8>(stage::TRAIN, v, "model").unwrap();
        let m = rp_trainpv::TrainedModel::from_safetensors_bytes(&model.data).unwrap();
        let want = if rp_pipeline::trainpv::set_of(v).1 { 1 + rp_pipeline::trainpv::EXTRA_CHANNELS } else { 1 };
        assert_eq!(m.input_channels(), want, "{v}");
    }

    for s in stage::ALL {
        let r = run_stage(&ctx, s).unwrap();
        assert_eq!(r.counts.computed, 0, "rerun of {s} computed {}", r.counts.computed);
    }

    // the same inputs and config on one thread, in a fresh store: the same weights and table
    let mut one = cfg.clone();
    one.run.threads = 1;
    let store1 = rp_store::Store::open(&tmp.path().join("cache1"), &one.store).unwrap();
    let ctx1 = Ctx::new(&store1, &one, "pipeline.toml".into());
    for s in stage::ALL {
        run_stage(&ctx1, s).unwrap_or_else(|e| panic!("stage {s} on one thread: {e:#}"));
    }
    for v in rp_pipeline::trainpv::VARIANTS {
        let a = store.load_head::<u8>(stage::TRAIN, v, "model").unwrap();
        let b = store1.load_head::<u8>(stage::TRAIN, v, "model").unwrap();
        assert!(a.data == b.data, "{v} weights differ between all threads and one");
    }
    let table1 = store1.load_head::<u8>(stage::EVAL, rp_pipeline::eval::ITEM, "table.txt").unwrap();
    assert_eq!(String::from_utf8(table1.data).unwrap(), table, "the table differs between all threads and one");
}
