//! Why a TrainPV training set does (or does not) learn: statistics of the stored training sets
//! (`trainset` items) and short training runs with one setting changed at a time.
//!
//! For a variant (`random`, `dpe`, `pnvs_random`, `pnvs_dpe`) it prints each input channel's mean
//! for the best candidate of a query against the others, the map size after pooling, the valid
//! share and the cosine values over valid pixels, the reprojection errors (the smallest per query and the
//! others' ratio to it, which set how peaked the target `softmax(−r / min r)` is: its entropy),
//! and the untrained network's score spread across a query's candidates; then the epoch table of
//! `[trainpv.train]` as configured and with each override given as `key=value` (JSON values,
//! several comma-separated per run, e.g. `learning_rate=1e-3` or `map_pool=4,relu_after_last=false`).
//!
//! ```text
//! cargo run --release -p rp-pipeline --example trainpv_diagnose -- cache/inloc pipeline.toml dpe \
//!     learning_rate=1e-3 relu_after_last=false
//! ```

use std::path::PathBuf;

use anyhow::Context;
use rp_pipeline::stage;
use rp_trainpv::{SimilarityMap, TrainConfig, TrainSet, TrainedModel};

fn load_set(store: &rp_store::Store, variant: &str) -> anyhow::Result<TrainSet> {
    let mut set = TrainSet::default();
    for h in store.heads(stage::TRAINSET)? {
        if let Some(ex) = rp_pipeline::trainpv::stored_example(store, &h.fingerprint, variant)?
            && !ex.candidates.is_empty()
        {
            set.queries.push(ex);
        }
    }
    Ok(set)
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (m, (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt())
}

fn quantiles(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN);
    format!("min {:.3} q25 {:.3} median {:.3} q75 {:.3} max {:.3}", q(0.0), q(0.25), q(0.5), q(0.75), q(1.0))
}

fn describe(set: &TrainSet, cfg: &TrainConfig) -> anyhow::Result<()> {
    let first = &set.queries.first().context("empty set")?.candidates[0].map;
    let pooled = first.avg_pooled(cfg.map_pool)?;
    let (mut valid_share, mut cos, mut min_r, mut ratio, mut entropy, mut spread, mut level) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let untrained = TrainedModel::untrained_with_channels(cfg, first.channels())?;
    for q in &set.queries {
        for c in &q.candidates {
            let v = c.map.valid.as_ref().unwrap();
            valid_share.push(v.iter().filter(|b| **b).count() as f64 / v.len() as f64);
            cos.extend(c.map.values.iter().zip(v).filter(|(_, b)| **b).map(|(x, _)| f64::from(*x)));
        }
        let r: Vec<f64> = q.candidates.iter().map(|c| c.reprojection_error_px).collect();
        let m = r.iter().copied().fold(f64::INFINITY, f64::min);
        min_r.push(m);
        ratio.extend(r.iter().filter(|x| **x > m).map(|x| x / m.max(cfg.min_reprojection_error_px)));
        let p = rp_trainpv::target_distribution(&r, cfg.min_reprojection_error_px)?;
        entropy
            .push(-p.iter().filter(|x| **x > 0.0).map(|x| x * x.ln()).sum::<f64>() / (r.len() as f64).ln().max(1e-9));
        let maps: Vec<SimilarityMap> = q.candidates.iter().map(|c| c.map.clone()).collect();
        let s: Vec<f64> = untrained.score(&maps)?.into_iter().map(f64::from).collect();
        spread.push(mean_std(&s).1);
        level.extend(s);
    }
    // Every channel's mean over the valid pixels of a map: the best candidate (smallest r) of each
    // query against the others (how much a channel tells them apart in this set).
    for ch in 0..first.channels() {
        let (mut best, mut others) = (vec![], vec![]);
        for q in &set.queries {
            let r: Vec<f64> = q.candidates.iter().map(|c| c.reprojection_error_px).collect();
            let b = (0..r.len()).min_by(|&i, &j| r[i].total_cmp(&r[j])).unwrap_or(0);
            for (i, c) in q.candidates.iter().enumerate() {
                let v = c.map.valid.as_ref().unwrap();
                let x = c.map.masked_channel(ch);
                let n = v.iter().filter(|b| **b).count().max(1) as f64;
                let mean = x.iter().map(|&a| f64::from(a)).sum::<f64>() / n;
                if i == b { best.push(mean) } else { others.push(mean) }
            }
        }
        let name =
            ["cosine", "normal agreement S_N", "semantic mask (kept)", "label agreement"].get(ch).unwrap_or(&"?");
        println!(
            "  channel {ch} ({name}) mean over valid pixels: best candidate {:.3}, others {:.3}",
            mean_std(&best).0,
            mean_std(&others).0
        );
    }
    let (cm, cs) = mean_std(&cos);
    println!(
        "  {} queries, {} candidates; map {}x{} (pooled by {}: {}x{})",
        set.queries.len(),
        set.queries.iter().map(|q| q.candidates.len()).sum::<usize>(),
        first.height,
        first.width,
        cfg.map_pool,
        pooled.height,
        pooled.width
    );
    println!("  valid share of the map: {}", quantiles(valid_share));
    println!("  cosine over valid pixels: mean {cm:.3} std {cs:.3}");
    println!("  smallest r per query (px): {}", quantiles(min_r));
    println!("  other candidates' r / smallest r: {}", quantiles(ratio));
    println!("  target entropy / ln(candidates): {}", quantiles(entropy));
    println!("  untrained scores' std across a query's candidates: {}", quantiles(spread));
    println!("  untrained scores: {} (the last layer's bias alone gives {:?})", quantiles(level), cfg.last_bias_init);
    Ok(())
}

fn run(set: &TrainSet, cfg: &TrainConfig, label: &str) -> anyhow::Result<()> {
    println!("  -- {label}");
    let t0 = std::time::Instant::now();
    let mut progress = |e: rp_trainpv::EpochReport| {
        println!("     {}", rp_pipeline::trainpv::epoch_line(&e, t0.elapsed().as_secs_f64()));
    };
    rp_trainpv::train(set, &TrainSet::default(), cfg, &mut progress)?;
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(
        args.len() >= 3,
        "usage: trainpv_diagnose CACHE_DIR PIPELINE_TOML VARIANT [key=value[,key=value] ...]"
    );
    let cfg = rp_config::PipelineConfig::load(&PathBuf::from(&args[1]))?;
    let store = rp_store::Store::open_read_only(&PathBuf::from(&args[0]), &cfg.store)?;
    let mut base = cfg.trainpv.train.clone();
    if base.validation_fraction == 0.0 {
        base.validation_fraction = rp_pipeline::trainpv::DEFAULT_VALIDATION_FRACTION;
    }
    let variant = &args[2];
    let set = load_set(&store, variant)?;
    println!("variant {variant}");
    describe(&set, &base)?;
    if args.len() == 3 {
        return run(&set, &base, "as configured");
    }
    for over in &args[3..] {
        let mut json = serde_json::to_value(&base)?;
        for kv in over.split(',') {
            let (k, v) = kv.split_once('=').with_context(|| format!("{kv}: expected key=value"))?;
            let v: serde_json::Value = serde_json::from_str(v).unwrap_or(serde_json::Value::String(v.into()));
            anyhow::ensure!(json.get(k).is_some(), "{k} is not a [trainpv.train] key");
            json[k] = v;
        }
        let cfg: TrainConfig = serde_json::from_value(json)?;
        if cfg.map_pool != base.map_pool {
            describe(&set, &cfg)?;
        }
        run(&set, &cfg, over)?;
    }
    Ok(())
}
