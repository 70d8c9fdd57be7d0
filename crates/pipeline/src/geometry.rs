//! The geometry stages: `normals` (per-point scan normals, database normal maps), `scangraph`
//! (image-scan graph edges) and `render` (every candidate, single-scan and scan-graph modes).

use std::collections::BTreeMap;
use std::sync::Arc;

use anyhow::Context;
use rp_geom::{DbView, PreparedScan, RenderConfig};
use rp_runner::{Outcome, Output, WorkItem};
use rp_store::records::{EdgeRow, RenderRow, RenderSourceRow};

use crate::catalog::{CandInfo, Catalog};
use crate::codec::{encode_depth_mm, encode_normals_oct, encode_normals_u8};
use crate::source::{candidates_key, db_key, query_key, scan_key};
use crate::{Ctx, check_upstream, stage, stage_spec};

/// 2: normals stored octahedral (`u16 × 2`, [`crate::codec::encode_normals_oct`]).
/// 3: the plane fit sums its neighbourhood in one pass (last bits of some normals differ).
pub const NORMALS_CODE_VERSION: u32 = 3;
/// 2: images over `[scangraph] max_image_pixels` tested on pixel blocks against subsampled scans.
pub const SCANGRAPH_CODE_VERSION: u32 = 2;
/// 4: `render_sources` rows (each scan's pixels of a render) and `[render.renderer] merge`.
pub const RENDER_CODE_VERSION: u32 = 4;

/// Render modes as stored: artifact prefixes and the `mode` column.
pub const MODE_SINGLE: &str = "single";
pub const MODE_GRAPH: &str = "graph";

enum NormalsItem {
    /// `wrap`: the scan is a panorama whose first and last columns are neighbours.
    Scan {
        wrap: bool,
    },
    Db {
        camera_from_scan: rp_core::Iso3,
    },
}

/// Runs the normal-baking stage.
pub fn normals(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    let spec = stage_spec(ctx.cfg, stage::NORMALS)?;
    let cat = Catalog::load(ctx.store)?;
    // The angular size of the fit's window (`window_unit = "render_pixels"`), the same for every
    // scan; `None` for a window of `window_size` scan cells.
    let window_rad = match ctx.cfg.normals.window_unit {
        rp_geom::WindowUnit::ScanCells => None,
        rp_geom::WindowUnit::RenderPixels => {
            let px = render_pixel_rad(&cat).context(
                "[normals] window_unit = \"render_pixels\" sizes the window by the queries' pixels, and the \
                 dataset has no query (set window_unit = \"scan_cells\")",
            )?;
            Some(ctx.cfg.normals.window_size as f64 * px)
        }
    };
    let mut items = Vec::new();
    for (name, s) in &cat.scans {
        let wrap = s.projection.wraps_columns();
        let mut item = WorkItem::new(scan_key(name), NormalsItem::Scan { wrap }).input(stage::IMPORT, scan_key(name));
        if let Some(a) = window_rad {
            // The queries' cameras size the window: the same scan is refitted if they change.
            item = item.extra("window_rad", a.to_bits().to_le_bytes().to_vec());
        }
        items.push(item);
    }
    for (name, d) in cat.dbs.iter().filter(|_| ctx.cfg.normals.db_normal_maps) {
        let scan = cat
            .scans
            .get(&d.row.scan)
            .with_context(|| format!("database image {name} names unknown scan {}", d.row.scan))?;
        let camera_from_scan = d.camera_from_world * scan.world_from_scan;
        items
            .push(WorkItem::new(db_key(name), NormalsItem::Db { camera_from_scan }).input(stage::IMPORT, db_key(name)));
    }
    let cfg = &ctx.cfg.normals;
    let skip = ctx.skip_bad_items();
    // The windows the computed scans were fitted over: (rows, fewest and most columns of a row).
    let windows = std::sync::Mutex::new(std::collections::BTreeSet::new());
    let r = crate::exec(ctx, &spec, &items, |item, ictx| {
        let key = ictx.key;
        match item {
            NormalsItem::Scan { wrap } => {
                let xyz = crate::bulk::scan_points(&ctx.cfg.dataset, ictx, key.strip_prefix("scan/").unwrap_or(key))?;
                if !xyz.data.iter().any(|v| v.is_finite()) {
                    let why = "scan has no valid point".to_string();
                    return if skip { Ok(Outcome::Skip(why)) } else { anyhow::bail!(why) };
                }
                // A perspective depth frame never wraps its columns, whatever the config says.
                let cfg = rp_geom::NormalsConfig { wrap_columns: *wrap && cfg.wrap_columns, ..cfg.clone() };
                let window = match window_rad {
                    Some(a) => rp_geom::ScanWindow::for_angle(&xyz, a)?,
                    None => None,
                }
                .unwrap_or_else(|| rp_geom::ScanWindow::square(cfg.window_size, xyz.height));
                let n = rp_geom::bake_scan_normals_in(&xyz, &cfg, &window)?;
                let (cmin, cmax) = (window.cols.iter().min().copied(), window.cols.iter().max().copied());
                windows.lock().unwrap_or_else(|e| e.into_inner()).insert((
                    window.rows,
                    cmin.unwrap_or(0),
                    cmax.unwrap_or(0),
                ));
                // The window each grid row was fitted over (rows, then columns per row), to look at.
                let mut sides = vec![window.rows as u32];
                sides.extend(window.cols.iter().map(|&c| c as u32));
                let sides = rp_store::Array { shape: vec![sides.len()], data: sides };
                Ok(Outcome::Done(Output::new().grid("normals", &encode_normals_oct(&n)).array("window", &sides)))
            }
            NormalsItem::Db { camera_from_scan } => {
                let xyz = crate::bulk::db_arrays(
                    &ctx.cfg.dataset,
                    ictx,
                    key.strip_prefix("db/").unwrap_or(key),
                    true,
                    false,
                )?
                .xyz;
                let n = rp_geom::bake_image_normals(&xyz, camera_from_scan, cfg)?;
                Ok(Outcome::Done(Output::new().grid("normals", &encode_normals_oct(&n))))
            }
        }
    })?;
    let windows = windows.into_inner().unwrap_or_else(|e| e.into_inner());
    if let (Some(lo), Some(hi)) = (windows.first(), windows.last()) {
        let rows = if lo.0 == hi.0 { lo.0.to_string() } else { format!("{}–{}", lo.0, hi.0) };
        let (cmin, cmax) =
            (windows.iter().map(|w| w.1).min().unwrap_or(0), windows.iter().map(|w| w.2).max().unwrap_or(0));
        let cols = if cmin == cmax { cmin.to_string() } else { format!("{cmin}–{cmax}") };
        let unit = match window_rad {
            Some(a) => format!("{} rendered pixels, {:.1} mrad from the scanner", cfg.window_size, a * 1e3),
            None => format!("{} scan cells", cfg.window_size),
        };
        eprintln!("normals: fitted over windows of {rows} rows × {cols} columns ({unit})");
    }
    Ok(r)
}

pub use crate::scancache::ScanCache;

/// The angle of one pixel of the rendered views: the median over the queries of the mean of
/// `1 / fx` and `1 / fy` (the pixel's angle at the image centre); `None` without queries.
pub fn render_pixel_rad(cat: &Catalog) -> Option<f64> {
    let mut v: Vec<f64> = cat.queries.values().map(|q| 0.5 * (1.0 / q.intrinsics.fx + 1.0 / q.intrinsics.fy)).collect();
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// The scans considered for a database image: its k nearest by centre.
fn nearest_for(cat: &Catalog, db: &str, k: usize) -> anyhow::Result<Vec<String>> {
    let names: Vec<&String> = cat.scans.keys().collect();
    let centers: Vec<nalgebra::Point3<f64>> =
        cat.scans.values().map(|s| s.world_from_scan.translation.vector.into()).collect();
    let d = &cat.dbs[db];
    let c = rp_core::pose::camera_center(&d.camera_from_world);
    let idx = rp_geom::nearest_scans(&c, &centers, k)?;
    Ok(idx.into_iter().map(|i| names[i].clone()).collect())
}

/// Runs the image-scan graph stage.
pub fn scangraph(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    check_upstream(ctx, stage::SCANGRAPH)?;
    let spec = stage_spec(ctx.cfg, stage::SCANGRAPH)?;
    let cat = Catalog::load(ctx.store)?;
    let cfg = &ctx.cfg.scangraph;
    let skipped_scans: std::collections::BTreeSet<String> = skipped_items(ctx, stage::NORMALS, "scan/")?;
    let mut items = Vec::new();
    for (name, d) in &cat.dbs {
        let near: Vec<String> =
            nearest_for(&cat, name, cfg.nearest_scans)?.into_iter().filter(|s| !skipped_scans.contains(s)).collect();
        let mut w = WorkItem::new(db_key(name), near.clone()).input(stage::IMPORT, db_key(name));
        for s in &near {
            w = w.input(stage::IMPORT, scan_key(s)).input(stage::NORMALS, scan_key(s));
        }
        let _ = d;
        items.push(w);
    }
    let cache = ScanCache::for_stage(ctx);
    // The overlap test projects in f32: the scan-frame copy an f64 preparation keeps is not needed.
    let prep_cfg = RenderConfig { projection: rp_geom::Projection::F32, ..RenderConfig::default() };
    let r = crate::exec(ctx, &spec, &items, |near, ictx| {
        let name = ictx.key.strip_prefix("db/").unwrap_or(ictx.key);
        let d = &cat.dbs[name];
        let own = &cat.scans[&d.row.scan];
        let xyz = crate::bulk::db_arrays(&ctx.cfg.dataset, ictx, name, true, false)?.xyz;
        let depth = rp_geom::db_depth_map(&xyz, &(d.camera_from_world * own.world_from_scan))?;
        // Large images are tested subsampled, their scans by the same factor (`max_image_pixels`).
        let f = rp_geom::overlap_factor(d.intrinsics.width, d.intrinsics.height, cfg.max_image_pixels);
        let view = DbView { intrinsics: d.intrinsics, camera_from_world: d.camera_from_world, depth: &depth };
        // One scan at a time, those the cache holds first (a result does not depend on the order).
        let mut overlaps = vec![0.0; near.len()];
        for i in cache.resident_first(near, f) {
            let prepared = cache.get_subsampled(ictx, &cat, &near[i], f, false, &prep_cfg)?;
            overlaps[i] = rp_geom::scan_overlap_counts_subsampled(&view, &prepared, cfg, f)?.ratio();
        }
        let rows: Vec<EdgeRow> = near
            .iter()
            .zip(overlaps)
            .map(|(s, overlap)| EdgeRow {
                db_image: name.to_string(),
                scan: s.clone(),
                overlap,
                is_edge: i64::from(overlap > cfg.min_overlap),
            })
            .collect();
        Ok(Outcome::Done(Output::new().records(rows)))
    })?;
    let mut r = r;
    r.notes.push(cache.summary());
    Ok(r)
}

/// Scans whose `normals` or `semantics` head is a recorded skip, with the reason.
pub fn skipped_scans(ctx: &Ctx<'_>) -> anyhow::Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    for st in [stage::NORMALS, stage::SEMANTICS] {
        for h in ctx.store.heads(st)? {
            let Some(name) = h.item.strip_prefix("scan/") else { continue };
            if let Some(i) = ctx.store.item(&h.fingerprint)?
                && i.status == "skipped"
            {
                out.entry(name.to_string()).or_insert_with(|| format!("{st}: {}", i.message.unwrap_or_default()));
            }
        }
    }
    Ok(out)
}

/// Item keys of a stage whose head is a recorded skip, with `prefix` removed.
fn skipped_items(ctx: &Ctx<'_>, stage_name: &str, prefix: &str) -> anyhow::Result<std::collections::BTreeSet<String>> {
    let mut out = std::collections::BTreeSet::new();
    for h in ctx.store.heads(stage_name)? {
        if let Some(i) = ctx.store.item(&h.fingerprint)?
            && i.status == "skipped"
        {
            out.insert(h.item.strip_prefix(prefix).unwrap_or(&h.item).to_string());
        }
    }
    Ok(out)
}

/// Scans linked to each database image in the current graph, in name order.
pub fn graph_links(ctx: &Ctx<'_>) -> anyhow::Result<BTreeMap<String, Vec<String>>> {
    let mut links: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for e in ctx.store.current_records::<EdgeRow>(stage::SCANGRAPH)? {
        if e.is_edge == 1 {
            links.entry(e.db_image).or_default().push(e.scan);
        }
    }
    for v in links.values_mut() {
        v.sort();
        v.dedup();
    }
    Ok(links)
}

/// Item key of a candidate render.
pub fn render_key(query: &str, rank: i64) -> String {
    format!("{query}/{rank:02}")
}

struct RenderItem {
    cand: CandInfo,
    own_scan: String,
    /// Why the own scan has no normals or labels (a recorded skip upstream), if so.
    own_skipped: Option<String>,
    /// Own scan first, then the linked ones.
    graph_scans: Vec<String>,
}

/// Runs the candidate rendering stage.
pub fn render(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    check_upstream(ctx, stage::RENDER)?;
    let spec = stage_spec(ctx.cfg, stage::RENDER)?;
    let cat = Catalog::load(ctx.store)?;
    let links = graph_links(ctx)?;
    let rcfg = &ctx.cfg.render;
    // Scans whose normals or labels are recorded skips (no valid point, …): a candidate on such
    // a scan is skipped in turn, and merged renders leave them out.
    let skipped = skipped_scans(ctx)?;
    let mut items = Vec::new();
    for (q, cands) in &cat.candidates {
        for c in cands {
            let db = cat
                .dbs
                .get(&c.row.db_image)
                .with_context(|| format!("candidate of {q} names unknown database image {}", c.row.db_image))?;
            let own_scan = db.row.scan.clone();
            let mut graph_scans = vec![own_scan.clone()];
            if rcfg.scan_graph {
                graph_scans.extend(
                    links
                        .get(&c.row.db_image)
                        .into_iter()
                        .flatten()
                        .filter(|s| **s != own_scan && !skipped.contains_key(*s))
                        .cloned(),
                );
            }
            let own_skipped = skipped.get(&own_scan).cloned();
            let group = format!("scan {own_scan}");
            let mut w = WorkItem::new(
                render_key(q, c.row.rank),
                RenderItem { cand: c.clone(), own_scan, own_skipped, graph_scans: graph_scans.clone() },
            )
            .group(group)
            .input(stage::IMPORT, candidates_key(q))
            .input(stage::IMPORT, query_key(q));
            if rcfg.scan_graph {
                w = w.input(stage::SCANGRAPH, db_key(&c.row.db_image));
            }
            for s in &graph_scans {
                w = w
                    .input(stage::IMPORT, scan_key(s))
                    .input(stage::NORMALS, scan_key(s))
                    .input(stage::SEMANTICS, scan_key(s));
            }
            items.push(w);
        }
    }
    // A scan's candidates one after another, so each scan is prepared once while the bounded
    // cache holds it (item order never changes a result).
    items.sort_by(|a, b| a.payload.own_scan.cmp(&b.payload.own_scan).then_with(|| a.key.cmp(&b.key)));
    let cache = ScanCache::for_stage(ctx);
    // A merged render holds all its scans at once: a cache below that would prepare them for
    // every candidate. Refused before any work, when an item that needs it is to be computed.
    let need = |it: &WorkItem<RenderItem>| -> usize {
        let mut s: Vec<&String> = it.payload.graph_scans.iter().collect();
        s.sort();
        s.dedup();
        s.iter().map(|s| crate::scancache::estimated_bytes(&cat, s, &rcfg.renderer)).sum()
    };
    if ctx.plan.is_none() && items.iter().any(|it| need(it) > cache.budget()) {
        let stale: std::collections::BTreeSet<String> = rp_runner::plan(ctx.store, &spec, &items)?
            .into_iter()
            .filter(|e| !matches!(e.status, rp_runner::PlanStatus::Fresh))
            .map(|e| e.key)
            .collect();
        let worst = items.iter().filter(|it| stale.contains(&it.key)).max_by_key(|it| (need(it), it.key.clone()));
        crate::scancache::check_budget(
            stage::RENDER,
            cache.budget(),
            worst.map(|it| (it.key.as_str(), it.payload.graph_scans.len(), need(it))),
        )?;
    }
    let skip = ctx.skip_bad_items();
    // Time inside the render kernel, to report the stage's overhead (loading, preparing, encoding,
    // committing) against it.
    let kernel_ns = std::sync::atomic::AtomicU64::new(0);
    let started = std::time::Instant::now();
    let r = crate::exec(ctx, &spec, &items, |it, ictx| {
        let Some(pose) = it.cand.camera_from_world else {
            let why = "the localiser gave no pose (NaN)".to_string();
            return if skip { Ok(Outcome::Skip(why)) } else { anyhow::bail!("{why}") };
        };
        if let Err(e) = rp_geom::check_pose(&pose) {
            let why = format!("candidate pose is not rigid: {e}");
            return if skip { Ok(Outcome::Skip(why)) } else { anyhow::bail!("{why}") };
        }
        if let Some(why) = &it.own_skipped {
            let why = format!("scan {} was skipped upstream: {why}", it.own_scan);
            return if skip { Ok(Outcome::Skip(why)) } else { anyhow::bail!("{why}") };
        }
        let k = cat
            .queries
            .get(&it.cand.row.query)
            .with_context(|| format!("unknown query {}", it.cand.row.query))?
            .intrinsics;
        let mut out = Output::new();
        let mut modes: Vec<(&str, Vec<&String>)> = Vec::new();
        if rcfg.single_scan {
            modes.push((MODE_SINGLE, vec![&it.own_scan]));
        }
        if rcfg.scan_graph {
            modes.push((MODE_GRAPH, it.graph_scans.iter().collect()));
        }
        for (mode, scans) in modes {
            let prepared: Vec<Arc<PreparedScan>> =
                scans.iter().map(|s| cache.get(ictx, &cat, s, true, &rcfg.renderer)).collect::<anyhow::Result<_>>()?;
            let refs: Vec<&PreparedScan> = prepared.iter().map(|p| p.as_ref()).collect();
            let t0 = std::time::Instant::now();
            let r = rp_geom::render(&refs, &pose, &k, &rcfg.renderer)?;
            kernel_ns.fetch_add(t0.elapsed().as_nanos() as u64, std::sync::atomic::Ordering::Relaxed);
            let valid = r.valid_pixels();
            let mut from_scan = vec![0i64; scans.len()];
            for &s in r.source_scan.data.iter().filter(|&&s| s != rp_geom::NO_SOURCE) {
                from_scan[s as usize] += 1;
            }
            for (scan, &pixels) in scans.iter().zip(&from_scan) {
                out = out.record(RenderSourceRow {
                    query: it.cand.row.query.clone(),
                    rank: it.cand.row.rank,
                    mode: mode.to_string(),
                    scan: (*scan).clone(),
                    pixels,
                    fraction: pixels as f64 / (k.width * k.height).max(1) as f64,
                });
            }
            out = out
                .grid(&format!("{mode}.rgb"), &r.rgb)
                .grid(&format!("{mode}.depth_mm"), &encode_depth_mm(&r.depth))
                .grid(&format!("{mode}.normals"), &encode_normals_u8(&r.normals))
                .grid(&format!("{mode}.labels"), &r.labels)
                .record(RenderRow {
                    query: it.cand.row.query.clone(),
                    rank: it.cand.row.rank,
                    db_image: it.cand.row.db_image.clone(),
                    mode: mode.to_string(),
                    scans: scans.len() as i64,
                    valid_fraction: valid as f64 / (k.width * k.height).max(1) as f64,
                });
        }
        Ok(Outcome::Done(out))
    })?;
    let mut r = r;
    r.notes.push(cache.summary());
    if r.counts.computed > 0 {
        let threads = ctx.run.threads.unwrap_or_else(rayon::current_num_threads) as f64;
        let kernel = kernel_ns.into_inner() as f64 / 1e6 / r.counts.computed as f64;
        let whole = started.elapsed().as_secs_f64() * 1e3 * threads / r.counts.computed as f64;
        r.notes.push(format!(
            "per candidate: render kernel {kernel:.1} ms, end to end {whole:.1} ms of thread time \
             ({:.2}x the kernel: loading and preparing scans, encoding, committing)",
            whole / kernel.max(1e-9)
        ));
    }
    Ok(r)
}
