//! How far `[score] query_descriptors = "per_query"` (the photo normalised over all its pixels
//! once per query, its descriptors shared by every candidate) departs from InLoc's exact
//! DensePV (`"per_candidate"`: the photo normalised with each render's mask): DensePV of every
//! stored render both ways, Spearman's rank correlation per query, the top-1 agreement and the
//! time per candidate, per render mode.
//!
//! ```text
//! make demo
//! cargo run --release -p rp-pipeline --example per_query_agreement -- cache/demo pipeline.toml
//! ```

use anyhow::Context;
use rayon::prelude::*;
use rp_core::Grid;
use rp_pipeline::catalog::Catalog;
use rp_pipeline::codec::load_head_grid;
use rp_pipeline::geometry::{MODE_GRAPH, MODE_SINGLE, render_key};
use rp_pipeline::source::query_key;
use rp_pipeline::stage;
use rp_score::{Method, QueryDescriptors, QueryView, RenderView, ScoreConfig};
use rp_semantics::SuperclassTable;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// DensePV of one query's candidates both ways (`None` where a way gives no score), in rank
/// order, and the time each way took.
struct QueryResult {
    exact: Vec<Option<f64>>,
    approx: Vec<Option<f64>>,
    exact_time: Duration,
    approx_time: Duration,
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(args.len() == 2, "usage: per_query_agreement CACHE_DIR PIPELINE_TOML");
    let cfg = rp_config::PipelineConfig::load(&PathBuf::from(&args[1]))?;
    let store = rp_store::Store::open_existing(&PathBuf::from(&args[0]), &cfg.store)?;
    let cat = Catalog::load(&store)?;
    let table = SuperclassTable::builtin();
    let exact_cfg = ScoreConfig { query_descriptors: QueryDescriptors::PerCandidate, ..cfg.score.clone() };
    let approx_cfg = ScoreConfig { query_descriptors: QueryDescriptors::PerQuery, ..cfg.score.clone() };
    let dsift = &cfg.features;
    let densepv = |scores: Vec<rp_score::Score>| scores.iter().find(|s| s.method == Method::DensePV).unwrap().value;

    for mode in [MODE_SINGLE, MODE_GRAPH] {
        let results: Vec<QueryResult> = cat
            .candidates
            .par_iter()
            .map(|(q, cands)| -> anyhow::Result<QueryResult> {
                let rgb: Grid<u8> = load_head_grid(&store, stage::IMPORT, &query_key(q), "rgb")?;
                let gray = rp_score::rgb_to_gray(&rgb);
                let qv = QueryView {
                    width: rgb.width,
                    height: rgb.height,
                    gray: &gray,
                    normals: None,
                    labels: None,
                    keep: None,
                };
                let t = Instant::now();
                let once = rp_score::query_descriptors_once(&qv, dsift)?;
                let mut approx_time = t.elapsed();
                let mut r =
                    QueryResult { exact: Vec::new(), approx: Vec::new(), exact_time: Duration::ZERO, approx_time };
                for c in cands {
                    let key = render_key(q, c.row.rank);
                    let Ok(rrgb) = load_head_grid::<u8>(&store, stage::RENDER, &key, &format!("{mode}.rgb")) else {
                        // A skipped render (no pose) has no score either way.
                        r.exact.push(None);
                        r.approx.push(None);
                        continue;
                    };
                    let depth: Grid<u16> = load_head_grid(&store, stage::RENDER, &key, &format!("{mode}.depth_mm"))?;
                    let rgray = rp_score::rgb_to_gray(&rrgb);
                    let valid: Vec<bool> = depth.data.iter().map(|&d| d > 0).collect();
                    let normals = Grid::filled(rgb.width, rgb.height, 3, f32::NAN);
                    let labels = Grid::filled(rgb.width, rgb.height, 1, 0u16);
                    let rv = RenderView { gray: &rgray, valid: &valid, normals: &normals, labels: &labels };
                    let level = cfg.semantics.psc_level;
                    let t = Instant::now();
                    let (e, _) = rp_score::score_candidate(&qv, &rv, None, dsift, &exact_cfg, &table, level)?;
                    r.exact_time += t.elapsed();
                    let t = Instant::now();
                    let (a, _) = rp_score::score_candidate(&qv, &rv, once.as_ref(), dsift, &approx_cfg, &table, level)?;
                    approx_time += t.elapsed();
                    r.exact.push(densepv(e));
                    r.approx.push(densepv(a));
                }
                r.approx_time = approx_time;
                Ok(r)
            })
            .collect::<anyhow::Result<_>>()
            .with_context(|| format!("mode {mode}"))?;

        let (mut rho_sum, mut rho_n, mut top1_same, mut queries, mut candidates) =
            (0.0, 0usize, 0usize, 0usize, 0usize);
        let (mut exact_time, mut approx_time) = (Duration::ZERO, Duration::ZERO);
        let mut max_rel = 0.0f64;
        for r in &results {
            exact_time += r.exact_time;
            approx_time += r.approx_time;
            let pairs: Vec<(f64, f64)> =
                r.exact.iter().zip(&r.approx).filter_map(|(e, a)| Some(((*e)?, (*a)?))).collect();
            candidates += r.exact.len();
            for (e, a) in &pairs {
                max_rel = max_rel.max((e - a).abs() / e.abs());
            }
            if r.exact.iter().all(Option::is_none) {
                continue;
            }
            queries += 1;
            top1_same += usize::from(top1(&r.exact) == top1(&r.approx));
            if let Some(rho) = spearman(&pairs) {
                rho_sum += rho;
                rho_n += 1;
            }
        }
        let per_cand = |d: Duration| d.as_secs_f64() * 1e3 / candidates.max(1) as f64;
        println!(
            "{mode}: {queries} queries, {candidates} candidates; mean Spearman {:.4} over {rho_n} queries; \
             same top-1 for {top1_same} of {queries} ({:.1} %); largest relative DensePV difference {max_rel:.3}; \
             {:.2} ms per candidate exact vs {:.2} ms per_query (one thread's time, {:.2}x)",
            rho_sum / rho_n.max(1) as f64,
            100.0 * top1_same as f64 / queries.max(1) as f64,
            per_cand(exact_time),
            per_cand(approx_time),
            exact_time.as_secs_f64() / approx_time.as_secs_f64().max(1e-12),
        );
    }
    Ok(())
}

/// The rank (0-based, localiser order) of the best score; ties go to the better localiser
/// rank, a candidate without a score never wins (as rp-eval picks).
fn top1(scores: &[Option<f64>]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, s) in scores.iter().enumerate() {
        if let Some(v) = s.filter(|v| v.is_finite())
            && best.is_none_or(|(_, b)| v > b)
        {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

/// Spearman's rank correlation (average ranks for ties); `None` for fewer than 3 pairs or a
/// constant side.
fn spearman(pairs: &[(f64, f64)]) -> Option<f64> {
    if pairs.len() < 3 {
        return None;
    }
    let ranks = |v: Vec<f64>| -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i;
            while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
                j += 1;
            }
            for &k in &idx[i..=j] {
                r[k] = (i + j) as f64 / 2.0;
            }
            i = j + 1;
        }
        r
    };
    let a = ranks(pairs.iter().map(|p| p.0).collect());
    let b = ranks(pairs.iter().map(|p| p.1).collect());
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(&b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma) * (x - ma)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb) * (y - mb)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}
