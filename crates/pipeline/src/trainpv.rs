//! TrainPV (paper §4, appendix D): `trainset` (cosine similarity maps and reprojection errors of
//! the training queries' candidates, two variants), `train` (the score CNN per variant) and
//! `trainscore` (both models on every test candidate's single-scan render).
//!
//! Variants: **random** — the ground-truth pose perturbed `[trainpv] random_candidates` times by
//! up to ± `random_max_translation_m` per axis and a rotation of up to `random_max_rotation_deg`
//! about a random axis (ChaCha8 seeded by `random_seed` and the query name), rendered from one
//! scan: the scan of the top-ranked candidate within 1 m of the ground truth, else the scan whose
//! centre is nearest the ground-truth camera centre; **DPE** — the query's own candidates, through
//! their existing single-scan renders.
//!
//! The similarity map of a candidate is the cosine of RootSIFT descriptors on the descriptor grid
//! (`rp_score::score_candidate` with `keep_maps`), valid where the render has a descriptor. The
//! reprojection error r (eq. 7) uses up to `reprojection_points` scene points: valid pixels of the
//! ground-truth render (same scan) back-projected, an evenly strided subset. Points behind the
//! candidate camera have no projection; each counts as the image diagonal in pixels (a "completely
//! wrong" error), so r = (Σ_front e + n_behind · diag) / N.

use std::collections::BTreeMap;
use std::sync::Arc;

use anyhow::Context;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::PreparedScan;
use rp_runner::{ItemCtx, Outcome, Output, WorkItem};
use rp_score::{QueryView, RenderView};
use rp_store::Array;
use rp_store::records::{EpochRow, ScoreRow};
use rp_trainpv::{Candidate, QueryExample, SimilarityMap, TrainSet, TrainedModel};

use crate::catalog::Catalog;
use crate::codec::{decode_normals_u8, load_grid};
use crate::geometry::{MODE_SINGLE, ScanCache, render_key};
use crate::import::{query_key, scan_key};
use crate::{Ctx, check_upstream, stage, stage_spec};

pub const TRAINSET_CODE_VERSION: u32 = 1;
pub const TRAIN_CODE_VERSION: u32 = 1;
pub const TRAINSCORE_CODE_VERSION: u32 = 1;

/// Variants (item keys of `train`) and their method names in the scores table.
pub const RANDOM: &str = "random";
pub const DPE: &str = "dpe";
pub const VARIANTS: [&str; 2] = [RANDOM, DPE];
pub const METHOD_RANDOM: &str = "TrainPV (random)";
pub const METHOD_DPE: &str = "TrainPV (DPE)";
/// Validation fraction used when `[trainpv.train] validation_fraction` is 0.
pub const DEFAULT_VALIDATION_FRACTION: f64 = 0.2;
/// A candidate within this distance of the ground truth is a right place (for the scan choice).
const RIGHT_PLACE_M: f64 = 1.0;

/// Method name of a variant.
pub fn method_of(variant: &str) -> &'static str {
    if variant == RANDOM { METHOD_RANDOM } else { METHOD_DPE }
}

struct SetItem {
    query: String,
    scan: String,
    gt: Iso3,
    /// Ranks of the query's candidates (DPE variant).
    ranks: Vec<i64>,
}

fn seed_of(seed: u64, name: &str) -> u64 {
    let h = blake3::hash(name.as_bytes());
    seed ^ u64::from_le_bytes(h.as_bytes()[..8].try_into().unwrap())
}

/// A perturbed copy of `gt`: camera centre moved by up to ±`max_t` per axis, orientation rotated
/// in the camera frame by up to `max_deg` about a uniformly random axis.
fn perturb(gt: &Iso3, rng: &mut rand_chacha::ChaCha8Rng, max_t: f64, max_deg: f64) -> Iso3 {
    let c = rp_core::pose::camera_center(gt);
    let dt =
        Vector3::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)) * max_t;
    let axis = loop {
        let v = Vector3::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0));
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            break v / n;
        }
    };
    let angle = rng.random_range(-1.0..=1.0) * max_deg.to_radians();
    let rot = UnitQuaternion::from_scaled_axis(axis * angle) * gt.rotation;
    let c2 = c + dt;
    let t = -(rot * c2.coords);
    Iso3::from_parts(t.into(), rot)
}

fn tp_k(k: &Intrinsics) -> rp_trainpv::Intrinsics {
    rp_trainpv::Intrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy }
}

/// Mean reprojection error of `est` against `gt` over `points`; points behind `est` count as the
/// image diagonal (see the module docs).
fn reprojection_error(points: &[[f64; 3]], k: &Intrinsics, gt: &Iso3, est: &Iso3) -> f64 {
    let diag = ((k.width * k.width + k.height * k.height) as f64).sqrt();
    let g = rp_core::pose::matrix3x4(gt);
    let e = rp_core::pose::matrix3x4(est);
    let behind = points
        .iter()
        .filter(|p| {
            let z = e[8] * p[0] + e[9] * p[1] + e[10] * p[2] + e[11];
            z <= rp_trainpv::reproj::MIN_DEPTH_M
        })
        .count();
    let front = points.len() - behind;
    let r_front =
        if front > 0 { rp_trainpv::mean_reprojection_error_px(points, &tp_k(k), &g, &e).unwrap_or(diag) } else { 0.0 };
    if points.is_empty() {
        return diag;
    }
    (r_front * front as f64 + diag * behind as f64) / points.len() as f64
}

/// Up to `n` valid pixels of a depth map back-projected to world points, evenly strided.
fn sample_points(depth: &Grid<f32>, k: &Intrinsics, cam_from_world: &Iso3, n: usize) -> Vec<[f64; 3]> {
    let valid: Vec<usize> =
        (0..depth.data.len()).filter(|&i| depth.data[i].is_finite() && depth.data[i] > 0.0).collect();
    if valid.is_empty() || n == 0 {
        return Vec::new();
    }
    let step = (valid.len() as f64 / n as f64).max(1.0);
    let world_from_cam = cam_from_world.inverse();
    let mut out = Vec::with_capacity(n);
    let mut f = 0.0;
    while (f as usize) < valid.len() && out.len() < n {
        let i = valid[f as usize];
        let (u, v) = ((i % depth.width) as f64, (i / depth.width) as f64);
        let z = depth.data[i] as f64;
        let p = Point3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        let w = world_from_cam * p;
        out.push([w.x, w.y, w.z]);
        f += step;
    }
    out
}

/// The cosine map of one render against the query (valid where the render has a descriptor).
#[allow(clippy::too_many_arguments)]
fn cosine_map(
    cfg: &rp_config::PipelineConfig,
    gray: &[f32],
    k: &Intrinsics,
    rgray: &[f32],
    valid: &[bool],
    rn: &Grid<f32>,
    rl: &Grid<u16>,
    table: &rp_semantics::SuperclassTable,
) -> anyhow::Result<SimilarityMap> {
    let qv = QueryView { width: k.width, height: k.height, gray, normals: None, labels: None, keep: None };
    let rv = RenderView { gray: rgray, valid, normals: rn, labels: rl };
    let mut scfg = cfg.score.clone();
    scfg.keep_maps = true;
    scfg.query_descriptors = rp_score::QueryDescriptors::PerCandidate;
    let (_, maps) = rp_score::score_candidate(&qv, &rv, None, &cfg.features, &scfg, table, cfg.semantics.psc_level)?;
    let m = maps.context("score_candidate kept no maps")?;
    let mask: Vec<bool> = m.descriptor.data.iter().map(|v| v.is_finite()).collect();
    let values: Vec<f32> = m.cosine.data.iter().map(|v| if v.is_finite() { *v } else { 0.0 }).collect();
    Ok(SimilarityMap::new(m.cosine.height, m.cosine.width, values, Some(mask))?)
}

/// A stored render as scoring needs it: grey image, valid mask, normals, labels.
type LoadedRender = (Vec<f32>, Vec<bool>, Grid<f32>, Grid<u16>);

/// Loads a candidate's stored single-scan render: grey image, valid mask, normals, labels; `None`
/// when the render was skipped.
fn load_render(ictx: &ItemCtx<'_>, rk: &str) -> anyhow::Result<Option<LoadedRender>> {
    let rendered = ictx.store.artifacts(ictx.input_fingerprint(stage::RENDER, rk)?)?;
    if !rendered.iter().any(|a| a.name == format!("{MODE_SINGLE}.rgb")) {
        return Ok(None);
    }
    let rrgb: Grid<u8> = load_grid(ictx, stage::RENDER, rk, &format!("{MODE_SINGLE}.rgb"))?;
    let depth: Grid<u16> = load_grid(ictx, stage::RENDER, rk, &format!("{MODE_SINGLE}.depth_mm"))?;
    let rn = decode_normals_u8(&load_grid(ictx, stage::RENDER, rk, &format!("{MODE_SINGLE}.normals"))?);
    let rl: Grid<u16> = load_grid(ictx, stage::RENDER, rk, &format!("{MODE_SINGLE}.labels"))?;
    let valid: Vec<bool> = depth.data.iter().map(|&d| d > 0).collect();
    Ok(Some((rp_score::rgb_to_gray(&rrgb), valid, rn, rl)))
}

fn maps_output(out: Output, variant: &str, maps: &[SimilarityMap], r: &[f64]) -> Output {
    let Some(first) = maps.first() else { return out };
    let (h, w) = (first.height, first.width);
    let values: Vec<f32> = maps.iter().flat_map(|m| m.values.iter().copied()).collect();
    let valid: Vec<u8> =
        maps.iter().flat_map(|m| m.valid.as_ref().unwrap().iter().map(|&b| u8::from(b)).collect::<Vec<_>>()).collect();
    out.array(&format!("{variant}.maps"), &Array::new(vec![maps.len(), h, w], values).expect("shape"))
        .array(&format!("{variant}.valid"), &Array::new(vec![maps.len(), h, w], valid).expect("shape"))
        .array(&format!("{variant}.r"), &Array::new(vec![r.len()], r.to_vec()).expect("shape"))
}

/// Runs the training-set stage.
pub fn trainset(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    // Disabled, the stage runs with no items and reads nothing upstream.
    if ctx.cfg.trainpv.enabled {
        check_upstream(ctx, stage::TRAINSET)?;
    }
    let spec = stage_spec(ctx.cfg, stage::TRAINSET)?;
    let cat = Catalog::load(ctx.store)?;
    let tcfg = &ctx.cfg.trainpv;
    let mut items = Vec::new();
    if tcfg.enabled {
        // Scans without normals or labels (recorded skips) cannot be rendered.
        let skipped = crate::geometry::skipped_scans(ctx)?;
        let usable: Vec<(&String, &crate::catalog::ScanInfo)> =
            cat.scans.iter().filter(|(n, _)| !skipped.contains_key(*n)).collect();
        let names: Vec<&String> = usable.iter().map(|(n, _)| *n).collect();
        let centers: Vec<Point3<f64>> =
            usable.iter().map(|(_, s)| s.world_from_scan.translation.vector.into()).collect();
        for (q, info) in &cat.queries {
            let Some(gt) = info.gt_camera_from_world else { continue };
            if info.row.split != "train" {
                continue;
            }
            let cands = cat.candidates.get(q).cloned().unwrap_or_default();
            let right = cands.iter().find(|c| {
                c.camera_from_world.is_some_and(|p| rp_core::pose::position_error_m(&p, &gt) <= RIGHT_PLACE_M)
            });
            let scan =
                match right.and_then(|c| cat.dbs.get(&c.row.db_image)).filter(|d| !skipped.contains_key(&d.row.scan)) {
                    Some(d) => d.row.scan.clone(),
                    None => {
                        let i = rp_geom::nearest_scans(&rp_core::pose::camera_center(&gt), &centers, 1)?;
                        names[*i.first().context("no scan")?].clone()
                    }
                };
            let ranks: Vec<i64> = cands.iter().map(|c| c.row.rank).collect();
            let mut w =
                WorkItem::new(q.clone(), SetItem { query: q.clone(), scan: scan.clone(), gt, ranks: ranks.clone() })
                    .input(stage::IMPORT, query_key(q));
            // A query without candidates has no candidate list in the store: its (DPE) set is
            // empty and its (random) set is made all the same.
            if cat.candidates.contains_key(q) {
                w = w.input(stage::IMPORT, crate::import::candidates_key(q));
            }
            w = w
                .input(stage::IMPORT, scan_key(&scan))
                .input(stage::NORMALS, scan_key(&scan))
                .input(stage::SEMANTICS, scan_key(&scan));
            for r in &ranks {
                w = w.input(stage::RENDER, render_key(q, *r));
            }
            items.push(w);
        }
    }
    let (table, _) = crate::semantics::table(ctx)?;
    let cache = ScanCache::for_stage(ctx);
    let rcfg = &ctx.cfg.render.renderer;
    let pcfg = ctx.cfg;
    let r = crate::exec(ctx, &spec, &items, |it, ictx| {
        let info = &cat.queries[&it.query];
        let k = info.intrinsics;
        let rgb: Grid<u8> = load_grid(ictx, stage::IMPORT, &query_key(&it.query), "rgb")?;
        let gray = rp_score::rgb_to_gray(&rgb);
        let prepared: Arc<PreparedScan> = cache.get(ictx, &cat, &it.scan, true, rcfg)?;
        let gt_render = rp_geom::render(&[prepared.as_ref()], &it.gt, &k, rcfg)?;
        let points = sample_points(&gt_render.depth, &k, &it.gt, tcfg.reprojection_points);
        if points.is_empty() {
            return Ok(Outcome::Skip(format!("the ground-truth view of scan {} has no valid pixel", it.scan)));
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed_of(tcfg.random_seed, &it.query));
        let (mut rmaps, mut rr) = (Vec::new(), Vec::new());
        for _ in 0..tcfg.random_candidates {
            let pose = perturb(&it.gt, &mut rng, tcfg.random_max_translation_m, tcfg.random_max_rotation_deg);
            let rd = rp_geom::render(&[prepared.as_ref()], &pose, &k, rcfg)?;
            let rgray = rp_score::rgb_to_gray(&rd.rgb);
            let valid = rd.valid.data.clone();
            rmaps.push(cosine_map(pcfg, &gray, &k, &rgray, &valid, &rd.normals, &rd.labels, &table)?);
            rr.push(reprojection_error(&points, &k, &it.gt, &pose));
        }
        let (mut dmaps, mut dr) = (Vec::new(), Vec::new());
        let cands = &cat.candidates.get(&it.query).map(Vec::as_slice).unwrap_or(&[]);
        for rank in &it.ranks {
            let Some(c) = cands.iter().find(|c| c.row.rank == *rank) else { continue };
            let Some(pose) = c.camera_from_world else { continue };
            let Some((rgray, valid, rn, rl)) = load_render(ictx, &render_key(&it.query, *rank))? else { continue };
            dmaps.push(cosine_map(pcfg, &gray, &k, &rgray, &valid, &rn, &rl, &table)?);
            dr.push(reprojection_error(&points, &k, &it.gt, &pose));
        }
        let out = maps_output(Output::new(), RANDOM, &rmaps, &rr);
        let out = maps_output(out, DPE, &dmaps, &dr);
        Ok(Outcome::Done(out))
    })?;
    Ok(r)
}

fn load_example(ictx: &ItemCtx<'_>, q: &str, variant: &str) -> anyhow::Result<Option<QueryExample>> {
    let fp = ictx.input_fingerprint(stage::TRAINSET, q)?;
    let arts = ictx.store.artifacts(fp)?;
    if !arts.iter().any(|a| a.name == format!("{variant}.r")) {
        return Ok(None);
    }
    let maps = ictx.load::<f32>(stage::TRAINSET, q, &format!("{variant}.maps"))?;
    let valid = ictx.load::<u8>(stage::TRAINSET, q, &format!("{variant}.valid"))?;
    let r = ictx.load::<f64>(stage::TRAINSET, q, &format!("{variant}.r"))?;
    anyhow::ensure!(maps.shape.len() == 3, "{variant}.maps of {q} is not n × h × w");
    let (n, h, w) = (maps.shape[0], maps.shape[1], maps.shape[2]);
    let mut candidates = Vec::with_capacity(n);
    for i in 0..n {
        let s = i * h * w..(i + 1) * h * w;
        let map = SimilarityMap::new(
            h,
            w,
            maps.data[s.clone()].to_vec(),
            Some(valid.data[s].iter().map(|&b| b != 0).collect()),
        )?;
        candidates.push(Candidate { map, reprojection_error_px: r.data[i] });
    }
    Ok(Some(QueryExample { candidates }))
}

/// One epoch as rp-train prints it: losses, validation top-1, `*` for a kept epoch, time so far.
pub fn epoch_line(e: &rp_trainpv::EpochReport, elapsed_s: f64) -> String {
    format!(
        "epoch {:>3}  train loss {:.4}  val loss {}  val top-1 {}{}  ({elapsed_s:.1} s)",
        e.epoch,
        e.train_loss,
        e.val_loss.map_or("-".into(), |v| format!("{v:.4}")),
        e.val_top1.map_or("-".into(), |v| format!("{v:.3}")),
        if e.is_best { "  *" } else { "" },
    )
}

/// Training curve: loss and validation accuracy per epoch.
fn curve_png(variant: &str, history: &[rp_trainpv::EpochReport]) -> anyhow::Result<Vec<u8>> {
    use rp_eval::{Panel, Series};
    let pts = |f: &dyn Fn(&rp_trainpv::EpochReport) -> Option<f64>| -> Vec<(f64, f64)> {
        history.iter().filter_map(|e| f(e).map(|v| (e.epoch as f64, v))).collect()
    };
    let loss = Panel {
        title: format!("TrainPV ({variant}): loss"),
        x_label: "epoch".into(),
        y_label: "cross-entropy".into(),
        series: vec![
            Series::new("train", pts(&|e| Some(e.train_loss))),
            Series::new("validation", pts(&|e| e.val_loss)),
        ],
        ..Default::default()
    };
    let acc = Panel {
        title: format!("TrainPV ({variant}): validation top-1"),
        x_label: "epoch".into(),
        y_label: "top-1 accuracy".into(),
        series: vec![Series::new("validation", pts(&|e| e.val_top1))],
        y_range: Some((0.0, 1.0)),
        ..Default::default()
    };
    Ok(rp_eval::panels_plot(&[loss, acc], (1200, 500))?)
}

/// Runs the training stage (items `random` and `dpe`).
pub fn train(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    // Disabled, the stage runs with no items and reads nothing upstream.
    if ctx.cfg.trainpv.enabled {
        check_upstream(ctx, stage::TRAIN)?;
    }
    let spec = stage_spec(ctx.cfg, stage::TRAIN)?;
    let mut items = Vec::new();
    if ctx.cfg.trainpv.enabled {
        let queries: Vec<String> = ctx
            .store
            .heads(stage::TRAINSET)?
            .into_iter()
            .filter(|h| ctx.store.item(&h.fingerprint).ok().flatten().is_some_and(|i| i.status != "skipped"))
            .map(|h| h.item)
            .collect();
        for v in VARIANTS {
            let mut w = WorkItem::new(v, queries.clone());
            for q in &queries {
                w = w.input(stage::TRAINSET, q.as_str());
            }
            items.push(w);
        }
    }
    let mut cfg = ctx.cfg.trainpv.train.clone();
    if cfg.validation_fraction == 0.0 {
        cfg.validation_fraction = DEFAULT_VALIDATION_FRACTION;
    }
    let r = crate::exec(ctx, &spec, &items, |queries, ictx| {
        let variant = ictx.key;
        let mut set = TrainSet { queries: Vec::new() };
        for q in queries {
            if let Some(ex) = load_example(ictx, q, variant)?
                && !ex.candidates.is_empty()
            {
                set.queries.push(ex);
            }
        }
        if set.queries.len() < 2 {
            return Ok(Outcome::Skip(format!("{} training queries with candidates (need 2)", set.queries.len())));
        }
        let t0 = std::time::Instant::now();
        let mut progress = |e: rp_trainpv::EpochReport| {
            eprintln!("train {variant}: {}", epoch_line(&e, t0.elapsed().as_secs_f64()));
        };
        let model = rp_trainpv::train(&set, &TrainSet { queries: Vec::new() }, &cfg, &mut progress)?;
        let bytes = model.to_safetensors_bytes()?;
        let png = curve_png(variant, &model.history)?;
        let rows: Vec<EpochRow> = model
            .history
            .iter()
            .map(|e| EpochRow {
                variant: variant.to_string(),
                epoch: e.epoch as i64,
                train_loss: e.train_loss,
                val_loss: e.val_loss.unwrap_or(f64::NAN),
                val_top1: e.val_top1.unwrap_or(f64::NAN),
                best: i64::from(e.epoch == model.best_epoch),
            })
            .collect();
        Ok(Outcome::Done(
            Output::new()
                .array("model", &Array::new(vec![bytes.len()], bytes).expect("1-d"))
                .array("curve.png", &Array::new(vec![png.len()], png).expect("1-d"))
                .records(rows),
        ))
    })?;
    Ok(r)
}

/// Runs the scoring stage of the trained models on every test query's single-scan renders.
pub fn trainscore(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    // Disabled, the stage runs with no items and reads nothing upstream.
    if ctx.cfg.trainpv.enabled {
        check_upstream(ctx, stage::TRAINSCORE)?;
    }
    let spec = stage_spec(ctx.cfg, stage::TRAINSCORE)?;
    let cat = Catalog::load(ctx.store)?;
    let mut items = Vec::new();
    let trained: Vec<&str> = VARIANTS
        .into_iter()
        .filter(|v| {
            ctx.store
                .head(stage::TRAIN, v)
                .ok()
                .flatten()
                .and_then(|h| ctx.store.item(&h.fingerprint).ok().flatten())
                .is_some_and(|i| i.status != "skipped")
        })
        .collect();
    if ctx.cfg.trainpv.enabled && ctx.cfg.render.single_scan {
        for (q, cands) in &cat.candidates {
            let Some(info) = cat.queries.get(q) else { continue };
            if info.row.split != "test" {
                continue;
            }
            let mut w = WorkItem::new(q.clone(), q.clone()).input(stage::IMPORT, query_key(q));
            for v in &trained {
                w = w.input(stage::TRAIN, *v);
            }
            for c in cands {
                w = w.input(stage::RENDER, render_key(q, c.row.rank));
            }
            items.push(w);
        }
    }
    let (table, _) = crate::semantics::table(ctx)?;
    let pcfg = ctx.cfg;
    let models: std::sync::Mutex<BTreeMap<String, Arc<TrainedModel>>> = Default::default();
    let r = crate::exec(ctx, &spec, &items, |q, ictx| {
        let info = &cat.queries[q];
        let k = info.intrinsics;
        let rgb: Grid<u8> = load_grid(ictx, stage::IMPORT, &query_key(q), "rgb")?;
        let gray = rp_score::rgb_to_gray(&rgb);
        let mut loaded = Vec::new();
        for v in &trained {
            let fp = ictx.input_fingerprint(stage::TRAIN, v)?.to_string();
            let cached = models.lock().unwrap().get(&fp).cloned();
            let m = match cached {
                Some(m) => m,
                None => {
                    let bytes = ictx.load::<u8>(stage::TRAIN, v, "model")?;
                    let m = Arc::new(TrainedModel::from_safetensors_bytes(&bytes.data)?);
                    models.lock().unwrap().insert(fp, m.clone());
                    m
                }
            };
            loaded.push((method_of(v), m));
        }
        let mut rows = Vec::new();
        for c in &cat.candidates[q] {
            let render = load_render(ictx, &render_key(q, c.row.rank))?;
            let map = match &render {
                Some((rgray, valid, rn, rl)) => Some(cosine_map(pcfg, &gray, &k, rgray, valid, rn, rl, &table)?),
                None => None,
            };
            for (method, m) in &loaded {
                let value = match &map {
                    Some(map) => Some(f64::from(m.score(std::slice::from_ref(map))?[0])),
                    None => None,
                };
                let valid_fraction = map.as_ref().map_or(0.0, |m| {
                    let v = m.valid.as_ref().unwrap();
                    v.iter().filter(|b| **b).count() as f64 / v.len().max(1) as f64
                });
                rows.push(ScoreRow {
                    query: q.clone(),
                    rank: c.row.rank,
                    db_image: c.row.db_image.clone(),
                    method: method.to_string(),
                    mode: MODE_SINGLE.to_string(),
                    value,
                    valid_fraction,
                });
            }
        }
        Ok(Outcome::Done(Output::new().records(rows)))
    })?;
    Ok(r)
}
