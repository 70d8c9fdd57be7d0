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
//! (`rp_score::score_candidate` with `keep_maps`), valid where the render has a descriptor.
//! **TrainPNV+S** (not in the paper) trains the same network on the same candidates (random and
//! DPE) with three more input channels read at the frame centres: `S_N` (the cosine of the
//! query's and the render's normals, 0 where undefined), the query's semantic mask (1 kept, 0 an
//! ignored superclass) and the labels' agreement (PSC's test: 1 where both are labelled and agree
//! at `[semantics] psc_level`, else 0). A query without normals or labels has no such channels:
//! TrainPNV+S leaves it out of training and gives its candidates no score. The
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
use rp_score::RenderView;
use rp_store::Array;
use rp_store::records::{EpochRow, ScoreRow};
use rp_trainpv::{Candidate, QueryExample, SimilarityMap, TrainSet, TrainedModel};

use crate::catalog::Catalog;
use crate::codec::{decode_normals_u8, load_grid};
use crate::geometry::{MODE_SINGLE, ScanCache, render_key};
use crate::score::QueryData;
use crate::source::scan_key;
use crate::{Ctx, check_upstream, stage, stage_spec};

/// 2: the extra channels of TrainPNV+S (`{set}.extra`).
pub const TRAINSET_CODE_VERSION: u32 = 2;
/// 2: the TrainPNV+S variants. 3: curve titles name the method ("TrainPNV+S (DPE)").
pub const TRAIN_CODE_VERSION: u32 = 3;
/// 2: TrainPNV+S rows.
pub const TRAINSCORE_CODE_VERSION: u32 = 2;

/// Variants (item keys of `train`) and their method names in the scores table.
pub const RANDOM: &str = "random";
pub const DPE: &str = "dpe";
pub const PNVS_RANDOM: &str = "pnvs_random";
pub const PNVS_DPE: &str = "pnvs_dpe";
pub const VARIANTS: [&str; 4] = [RANDOM, DPE, PNVS_RANDOM, PNVS_DPE];
pub const METHOD_RANDOM: &str = rp_config::TRAINED_METHODS[0];
pub const METHOD_DPE: &str = rp_config::TRAINED_METHODS[1];
pub const METHOD_PNVS_RANDOM: &str = rp_config::TRAINED_METHODS[2];
pub const METHOD_PNVS_DPE: &str = rp_config::TRAINED_METHODS[3];
/// Extra input channels of TrainPNV+S: normal agreement, semantic mask, label agreement.
pub const EXTRA_CHANNELS: usize = 3;
/// Validation fraction used when `[trainpv.train] validation_fraction` is 0.
pub const DEFAULT_VALIDATION_FRACTION: f64 = 0.2;
/// A candidate within this distance of the ground truth is a right place (for the scan choice).
const RIGHT_PLACE_M: f64 = 1.0;

/// Method name of a variant.
pub fn method_of(variant: &str) -> &'static str {
    match variant {
        RANDOM => METHOD_RANDOM,
        DPE => METHOD_DPE,
        PNVS_RANDOM => METHOD_PNVS_RANDOM,
        _ => METHOD_PNVS_DPE,
    }
}

/// The training set a variant trains on (`random` or `dpe`) and whether it sees the extra channels.
pub fn set_of(variant: &str) -> (&'static str, bool) {
    match variant {
        RANDOM => (RANDOM, false),
        DPE => (DPE, false),
        PNVS_RANDOM => (RANDOM, true),
        _ => (DPE, true),
    }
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

/// The map of one render against the query: the cosine of the descriptors (valid where the render
/// has a descriptor) with TrainPNV+S's extra channels when the query has normals and labels.
fn candidate_map(
    cfg: &rp_config::PipelineConfig,
    qd: &QueryData,
    r: &LoadedRender,
    table: &rp_semantics::SuperclassTable,
) -> anyhow::Result<SimilarityMap> {
    let (rgray, valid, rn, rl) = r;
    let rv = RenderView { gray: rgray, valid, normals: rn, labels: rl };
    let mut scfg = cfg.score.clone();
    scfg.keep_maps = true;
    scfg.query_descriptors = rp_score::QueryDescriptors::PerCandidate;
    let level = cfg.semantics.psc_level;
    let (_, maps) = rp_score::score_candidate(&qd.view(), &rv, None, &cfg.features, &scfg, table, level)?;
    let m = maps.context("score_candidate kept no maps")?;
    let mask: Vec<bool> = m.descriptor.data.iter().map(|v| v.is_finite()).collect();
    let values: Vec<f32> = m.cosine.data.iter().map(|v| if v.is_finite() { *v } else { 0.0 }).collect();
    let map = SimilarityMap::new(m.cosine.height, m.cosine.width, values, Some(mask))?;
    let (Some(_), Some(ql), Some(keep)) = (&qd.normals, &qd.labels, &qd.keep) else { return Ok(map) };
    let n = m.cosine.data.len();
    let (mut sn, mut kept, mut agree) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    for k in 0..n {
        let (cx, cy) = m.grid.centre(k);
        if cx >= qd.width || cy >= qd.height {
            continue;
        }
        let i = cy * qd.width + cx;
        let s = m.normal.data[i];
        sn[k] = if s.is_finite() { s } else { 0.0 };
        kept[k] = f32::from(u8::from(keep[i]));
        let ok = valid[i] && rp_score::pixel_labels_agree(ql.data[i], rl.data[i], table, level) == Some(true);
        agree[k] = f32::from(u8::from(ok));
    }
    Ok(map.with_extra(vec![sn, kept, agree])?)
}

/// The map a model takes: with the extra channels for a model that has them (`None` when the map
/// has none), without for a 1-channel model.
fn map_for(model: &TrainedModel, map: &SimilarityMap) -> Option<SimilarityMap> {
    if model.input_channels() == 1 {
        return Some(SimilarityMap { extra: Vec::new(), ..map.clone() });
    }
    (map.channels() == model.input_channels()).then(|| map.clone())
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

/// A training set's arrays: `{set}.maps` and `{set}.valid` (`n × h × w`), `{set}.r` (`n`) and,
/// when every map has TrainPNV+S's channels, `{set}.extra` (`n × 3 × h × w`).
fn maps_output(out: Output, set: &str, maps: &[SimilarityMap], r: &[f64]) -> Output {
    let Some(first) = maps.first() else { return out };
    let (h, w) = (first.height, first.width);
    let values: Vec<f32> = maps.iter().flat_map(|m| m.values.iter().copied()).collect();
    let valid: Vec<u8> =
        maps.iter().flat_map(|m| m.valid.as_ref().unwrap().iter().map(|&b| u8::from(b)).collect::<Vec<_>>()).collect();
    let mut out = out
        .array(&format!("{set}.maps"), &Array::new(vec![maps.len(), h, w], values).expect("shape"))
        .array(&format!("{set}.valid"), &Array::new(vec![maps.len(), h, w], valid).expect("shape"))
        .array(&format!("{set}.r"), &Array::new(vec![r.len()], r.to_vec()).expect("shape"));
    if maps.iter().all(|m| m.extra.len() == EXTRA_CHANNELS) {
        let extra: Vec<f32> = maps.iter().flat_map(|m| m.extra.iter().flatten().copied()).collect();
        out = out
            .array(&format!("{set}.extra"), &Array::new(vec![maps.len(), EXTRA_CHANNELS, h, w], extra).expect("shape"));
    }
    out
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
            // A scan's queries go to one shard, which prepares the scan once.
            let w =
                WorkItem::new(q.clone(), SetItem { query: q.clone(), scan: scan.clone(), gt, ranks: ranks.clone() })
                    .group(format!("scan {scan}"));
            let mut w = QueryData::declare(w, ctx.cfg, &info.row, q);
            // A query without candidates has no candidate list in the store: its (DPE) set is
            // empty and its (random) set is made all the same.
            if cat.candidates.contains_key(q) {
                w = w.input(stage::IMPORT, crate::source::candidates_key(q));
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
    // A scan's queries one after another, so each scan is prepared about once while the bounded
    // cache holds it (item order never changes a result: each item writes its own set).
    items.sort_by(|a, b| a.payload.scan.cmp(&b.payload.scan).then_with(|| a.key.cmp(&b.key)));
    let (table, _) = crate::semantics::table(ctx)?;
    let cache = ScanCache::for_stage(ctx);
    let rcfg = &ctx.cfg.render.renderer;
    let pcfg = ctx.cfg;
    let r = crate::exec(ctx, &spec, &items, |it, ictx| {
        let info = &cat.queries[&it.query];
        let k = info.intrinsics;
        let qd = QueryData::load(ictx, pcfg, &info.row, &it.query)?;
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
            let loaded = (rp_score::rgb_to_gray(&rd.rgb), rd.valid.data, rd.normals, rd.labels);
            rmaps.push(candidate_map(pcfg, &qd, &loaded, &table)?);
            rr.push(reprojection_error(&points, &k, &it.gt, &pose));
        }
        let (mut dmaps, mut dr) = (Vec::new(), Vec::new());
        let cands = &cat.candidates.get(&it.query).map(Vec::as_slice).unwrap_or(&[]);
        for rank in &it.ranks {
            let Some(c) = cands.iter().find(|c| c.row.rank == *rank) else { continue };
            let Some(pose) = c.camera_from_world else { continue };
            let Some(loaded) = load_render(ictx, &render_key(&it.query, *rank))? else { continue };
            dmaps.push(candidate_map(pcfg, &qd, &loaded, &table)?);
            dr.push(reprojection_error(&points, &k, &it.gt, &pose));
        }
        let out = maps_output(Output::new(), RANDOM, &rmaps, &rr);
        let out = maps_output(out, DPE, &dmaps, &dr);
        Ok(Outcome::Done(out))
    })?;
    Ok(r)
}

/// A query's training example for `variant` from its `trainset` item (`fp`): `None` when its set
/// is empty, or when the variant sees the extra channels and the query has none. Shared by the
/// train stage and `examples/trainpv_diagnose.rs`.
pub fn stored_example(store: &rp_store::Store, fp: &str, variant: &str) -> anyhow::Result<Option<QueryExample>> {
    let (set, with_extra) = set_of(variant);
    let q = store.item(fp)?.map_or_else(|| fp.to_string(), |i| i.item);
    let arts = store.artifacts(fp)?;
    let has = |name: &str| arts.iter().any(|a| a.name == format!("{set}.{name}"));
    if !has("r") || (with_extra && !has("extra")) {
        return Ok(None);
    }
    let maps = store.load::<f32>(fp, &format!("{set}.maps"))?;
    let valid = store.load::<u8>(fp, &format!("{set}.valid"))?;
    let r = store.load::<f64>(fp, &format!("{set}.r"))?;
    let extra = if with_extra { Some(store.load::<f32>(fp, &format!("{set}.extra"))?) } else { None };
    anyhow::ensure!(maps.shape.len() == 3, "{set}.maps of {q} is not n × h × w");
    let (n, h, w) = (maps.shape[0], maps.shape[1], maps.shape[2]);
    anyhow::ensure!(
        valid.shape == maps.shape && r.shape == [n],
        "{set}.valid or {set}.r of {q} does not match {set}.maps ({n} × {h} × {w})"
    );
    if let Some(e) = &extra {
        anyhow::ensure!(
            e.shape == [n, EXTRA_CHANNELS, h, w],
            "{set}.extra of {q} is not {n} × {EXTRA_CHANNELS} × {h} × {w}"
        );
    }
    let mut candidates = Vec::with_capacity(n);
    for i in 0..n {
        let s = i * h * w..(i + 1) * h * w;
        let map = SimilarityMap::new(
            h,
            w,
            maps.data[s.clone()].to_vec(),
            Some(valid.data[s].iter().map(|&b| b != 0).collect()),
        )?;
        let map = match &extra {
            Some(e) => map.with_extra(
                (0..EXTRA_CHANNELS).map(|c| e.data[(i * EXTRA_CHANNELS + c) * h * w..][..h * w].to_vec()).collect(),
            )?,
            None => map,
        };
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
        title: format!("{}: loss", method_of(variant)),
        x_label: "epoch".into(),
        y_label: "cross-entropy".into(),
        series: vec![
            Series::new("train", pts(&|e| Some(e.train_loss))),
            Series::new("validation", pts(&|e| e.val_loss)),
        ],
        ..Default::default()
    };
    let acc = Panel {
        title: format!("{}: validation top-1", method_of(variant)),
        x_label: "epoch".into(),
        y_label: "top-1 accuracy".into(),
        series: vec![Series::new("validation", pts(&|e| e.val_top1))],
        y_range: Some((0.0, 1.0)),
        ..Default::default()
    };
    Ok(rp_eval::panels_plot(&[loss, acc], (1200, 500))?)
}

/// Runs the training stage (items: [`VARIANTS`]).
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
            if let Some(ex) = stored_example(ictx.store, ictx.input_fingerprint(stage::TRAINSET, q)?, variant)?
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
            let mut w = QueryData::declare(WorkItem::new(q.clone(), q.clone()), ctx.cfg, &info.row, q);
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
        let qd = QueryData::load(ictx, pcfg, &cat.queries[q].row, q)?;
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
                Some(r) => Some(candidate_map(pcfg, &qd, r, &table)?),
                None => None,
            };
            for (method, m) in &loaded {
                let value = match map.as_ref().and_then(|map| map_for(m, map)) {
                    Some(map) => Some(f64::from(m.score(std::slice::from_ref(&map))?[0])),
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
