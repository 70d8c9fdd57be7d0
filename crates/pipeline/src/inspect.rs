//! What `rp-inspect` shows: stages, runs, items, artifacts and lineage, why a stage would rerun,
//! and image-like artifacts exported as PNG (normals as RGB, labels and superclasses with a fixed
//! palette, depth with a colour map, masks as black/white).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use rp_core::Grid;
use rp_runner::PlanStatus;
use rp_store::{DType, RawArray, Store};

use crate::{Ctx, stage};

/// One line per stage: heads, last run and its outcome.
pub fn stages(store: &Store) -> anyhow::Result<String> {
    let mut s = format!(
        "{:<10} {:>7}  {:<9} {:>8} {:>8} {:>8}  last run\n",
        "stage", "items", "status", "computed", "cached", "skipped"
    );
    let have: std::collections::BTreeMap<String, usize> = store.stages()?.into_iter().collect();
    for name in stage::ALL {
        let last = store.runs(Some(name), 1)?.into_iter().next();
        let n = have.get(name).copied().unwrap_or(0);
        match last {
            Some(r) => writeln!(
                s,
                "{:<10} {:>7}  {:<9} {:>8} {:>8} {:>8}  #{} {} ({:.1} s)",
                name,
                n,
                r.status,
                r.items_computed,
                r.items_cached,
                r.items_skipped,
                r.id,
                r.started_at,
                r.wall_ms.unwrap_or(0) as f64 / 1000.0
            )?,
            None => writeln!(s, "{name:<10} {n:>7}  never run")?,
        }
    }
    Ok(s)
}

/// The most recent runs, with why items were computed.
pub fn runs(store: &Store, stage_name: Option<&str>, limit: usize) -> anyhow::Result<String> {
    let mut s = String::new();
    for r in store.runs(stage_name, limit)? {
        writeln!(
            s,
            "#{} {} {} v{} config {} — {}: {} items, {} computed, {} cached, {} skipped, {} failed, {:.2} s{}",
            r.id,
            r.started_at,
            r.stage,
            r.code_version,
            &r.config_hash[..12],
            r.status,
            r.items_total,
            r.items_computed,
            r.items_cached,
            r.items_skipped,
            r.items_failed,
            r.wall_ms.unwrap_or(0) as f64 / 1000.0,
            r.error.as_deref().map(|e| format!("\n    error: {e}")).unwrap_or_default()
        )?;
        let mut reasons: std::collections::BTreeMap<(String, String), usize> = Default::default();
        for (_, action, why) in store.run_events(r.id)? {
            *reasons.entry((action, why)).or_default() += 1;
        }
        for ((action, why), n) in reasons {
            writeln!(s, "    {n:>5} {action}: {why}")?;
        }
    }
    Ok(s)
}

/// Items of a stage (heads), optionally only those whose key starts with `prefix`.
pub fn items(store: &Store, stage_name: &str, prefix: &str) -> anyhow::Result<String> {
    let mut s = String::new();
    for h in store.heads(stage_name)? {
        if !h.item.starts_with(prefix) {
            continue;
        }
        let info = store.item(&h.fingerprint)?;
        let arts = store.artifacts(&h.fingerprint)?;
        let bytes: u64 = arts.iter().map(|a| a.bytes).sum();
        writeln!(
            s,
            "{:<40} {}  {:<7} {:>3} artifacts {:>10} bytes{}",
            h.item,
            &h.fingerprint[..16],
            info.as_ref().map_or("?", |i| i.status.as_str()),
            arts.len(),
            bytes,
            info.as_ref().and_then(|i| i.message.as_ref()).map(|m| format!("  ({m})")).unwrap_or_default()
        )?;
    }
    Ok(s)
}

/// Metadata and lineage of one item and its artifacts.
pub fn show(store: &Store, stage_name: &str, item: &str) -> anyhow::Result<String> {
    let head = store.head(stage_name, item)?.with_context(|| format!("stage {stage_name} has no item '{item}'"))?;
    let info = store.item(&head.fingerprint)?.context("head names a missing item")?;
    let mut s = String::new();
    writeln!(s, "{stage_name}/{item}")?;
    writeln!(s, "  fingerprint  {}", head.fingerprint)?;
    writeln!(s, "  status       {}{}", info.status, info.message.map(|m| format!(" ({m})")).unwrap_or_default())?;
    writeln!(s, "  made by run  #{} at {} in {} ms", info.run_id, info.created_at, info.compute_ms)?;
    writeln!(s, "  config hash  {} (code version {})", head.config_hash, head.code_version)?;
    writeln!(s, "  artifacts:")?;
    for a in store.artifacts(&head.fingerprint)? {
        writeln!(
            s,
            "    {:<22} {:<4} {:<16} {:>10} bytes  {}",
            a.name,
            a.dtype,
            format!("{:?}", a.shape),
            a.bytes,
            store.blob_path(&a.blob).display()
        )?;
    }
    writeln!(s, "  inputs:")?;
    for (st, it, fp) in store.lineage(&head.fingerprint)? {
        let current = store.head(&st, &it)?.map(|h| h.fingerprint);
        let mark = if current.as_deref() == Some(fp.as_str()) { "" } else { "  (no longer the head)" };
        writeln!(s, "    {st}/{it}  {}{mark}", &fp[..16])?;
    }
    Ok(s)
}

/// Says, without computing anything, which items of a stage would be computed and why.
pub fn why(ctx: &Ctx<'_>, stage_name: &str) -> anyhow::Result<String> {
    why_after(ctx, stage_name, &mut Default::default())
}

/// Items (`(stage, key)`) whose head a rerun would replace.
pub type Changing = std::collections::BTreeSet<(String, String)>;

/// [`why`] for a stage planned after its upstream stages: an item that is up to date against the
/// current heads but reads an item in `changing` is reported as recomputed ("input will
/// change"), and every item this stage would replace is added to `changing`. Plan stages in
/// pipeline order to predict a whole rerun.
pub fn why_after(ctx: &Ctx<'_>, stage_name: &str, changing: &mut Changing) -> anyhow::Result<String> {
    let plan_ctx = Ctx { plan: Some(Default::default()), ..Ctx::new(ctx.store, ctx.cfg, ctx.config_path.clone()) };
    if let Err(e) = crate::run_stage(&plan_ctx, stage_name) {
        return Ok(format!("{stage_name}: cannot plan: {e:#}\n"));
    }
    let mut entries = plan_ctx.plan.unwrap().into_inner().unwrap();
    for e in &mut entries {
        if matches!(e.status, PlanStatus::Fresh) {
            let upstream: std::collections::BTreeSet<&str> = e
                .inputs
                .iter()
                .filter(|i| changing.contains(&(i.stage.clone(), i.item.clone())))
                .map(|i| i.stage.as_str())
                .collect();
            if !upstream.is_empty() {
                let names: Vec<&str> = upstream.into_iter().collect();
                e.status = PlanStatus::Compute(format!("input will change: {}", names.join(", ")));
            }
        }
    }
    for e in &entries {
        if !matches!(e.status, PlanStatus::Fresh) {
            changing.insert((stage_name.to_string(), e.key.clone()));
        }
    }
    let mut reasons: std::collections::BTreeMap<String, Vec<String>> = Default::default();
    let mut fresh = 0;
    for e in &entries {
        match &e.status {
            PlanStatus::Fresh => fresh += 1,
            PlanStatus::Cached(w) => reasons.entry(format!("reusable: {w}")).or_default().push(e.key.clone()),
            PlanStatus::Compute(w) => reasons.entry(w.clone()).or_default().push(e.key.clone()),
        }
    }
    let mut s = format!("{stage_name}: {} items, {fresh} up to date", entries.len());
    if reasons.is_empty() {
        s.push_str(", nothing to recompute\n");
        return Ok(s);
    }
    s.push('\n');
    for (why, keys) in reasons {
        let shown: Vec<&str> = keys.iter().take(4).map(String::as_str).collect();
        let more = if keys.len() > 4 { format!(", … {} more", keys.len() - 4) } else { String::new() };
        writeln!(s, "  {} would be computed: {why}  [{}{more}]", keys.len(), shown.join(", "))?;
    }
    Ok(s)
}

/// Fixed palette for label ids (ADE20K classes, superclasses): distinct, stable colours.
pub fn palette(id: u32) -> [u8; 3] {
    if id == 0 {
        return [0, 0, 0];
    }
    // A golden-ratio walk round the hue circle with alternating lightness.
    let h = (id as f64 * 0.618_033_988_75).fract();
    let l = if id.is_multiple_of(2) { 0.55 } else { 0.7 };
    hsl(h, 0.75, l)
}

fn hsl(h: f64, s: f64, l: f64) -> [u8; 3] {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let x = c * (1.0 - ((h * 6.0) % 2.0 - 1.0).abs());
    let m = l - c / 2.0;
    let (r, g, b) = match (h * 6.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    [((r + m) * 255.0) as u8, ((g + m) * 255.0) as u8, ((b + m) * 255.0) as u8]
}

/// A perceptual-ish colour map (dark blue → yellow) for depth; NaN black.
fn depth_colour(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] =
        [[68.0, 1.0, 84.0], [59.0, 82.0, 139.0], [33.0, 145.0, 140.0], [94.0, 201.0, 98.0], [253.0, 231.0, 37.0]];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let c = |k: usize| (STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f) as u8;
    [c(0), c(1), c(2)]
}

/// How an artifact is turned into an image.
fn kind_of(name: &str, raw: &RawArray) -> &'static str {
    let base = name.rsplit('.').next().unwrap_or(name);
    let channels = if raw.shape.len() == 3 { raw.shape[2] } else { 1 };
    match (base, raw.dtype, channels) {
        ("rgb", DType::U8, 3) => "rgb",
        ("normals", _, 3) => "normals",
        ("normals", DType::U16, 2) => "normals",
        ("labels", DType::U16, _) => "labels",
        ("superclass", DType::U8, _) => "labels",
        (b, DType::U8, 1) if b.starts_with("mask") => "mask",
        ("depth_mm", DType::U16, 1) => "depth",
        ("xyz", DType::F32, 3) => "range",
        (_, DType::F32, 1) => "scalar",
        (_, DType::U8, 3) => "rgb",
        _ => "unknown",
    }
}

/// Converts an image-like artifact into RGB pixels.
pub fn to_rgb(name: &str, raw: RawArray) -> anyhow::Result<Grid<u8>> {
    anyhow::ensure!(
        raw.shape.len() == 2 || raw.shape.len() == 3,
        "artifact '{name}' has shape {:?}, not an image",
        raw.shape
    );
    let (h, w) = (raw.shape[0], raw.shape[1]);
    let kind = kind_of(name, &raw);
    let mut out = Grid::filled(w, h, 3, 0u8);
    let put = |out: &mut Grid<u8>, i: usize, c: [u8; 3]| out.data[i * 3..i * 3 + 3].copy_from_slice(&c);
    match kind {
        "rgb" => out.data = raw.bytes,
        "normals" => {
            let raw = if raw.dtype == DType::U16 {
                let n = crate::codec::normals_from_raw(raw)?;
                RawArray {
                    dtype: DType::F32,
                    shape: vec![h, w, 3],
                    bytes: n.data.iter().flat_map(|v| v.to_ne_bytes()).collect(),
                }
            } else {
                raw
            };
            if raw.dtype == DType::U8 {
                out.data = raw.bytes;
            } else {
                let a = raw.into_array::<f32>().map_err(anyhow::Error::msg)?;
                for (i, n) in a.data.chunks_exact(3).enumerate() {
                    if n.iter().all(|v| v.is_finite()) {
                        put(&mut out, i, [0, 1, 2].map(|k| ((n[k].clamp(-1.0, 1.0) + 1.0) * 127.5) as u8));
                    }
                }
            }
        }
        "labels" => {
            let ids: Vec<u32> = match raw.dtype {
                DType::U16 => {
                    raw.into_array::<u16>().map_err(anyhow::Error::msg)?.data.into_iter().map(u32::from).collect()
                }
                _ => raw.bytes.iter().map(|&v| v as u32).collect(),
            };
            for (i, id) in ids.into_iter().enumerate() {
                put(&mut out, i, palette(id));
            }
        }
        "mask" => {
            for (i, &v) in raw.bytes.iter().enumerate() {
                put(&mut out, i, if v != 0 { [255; 3] } else { [0; 3] });
            }
        }
        "depth" | "range" | "scalar" => {
            let vals: Vec<f32> = match kind {
                "depth" => raw
                    .into_array::<u16>()
                    .map_err(anyhow::Error::msg)?
                    .data
                    .iter()
                    .map(|&d| if d == 0 { f32::NAN } else { d as f32 / 1000.0 })
                    .collect(),
                "range" => raw
                    .into_array::<f32>()
                    .map_err(anyhow::Error::msg)?
                    .data
                    .chunks_exact(3)
                    .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
                    .collect(),
                _ => raw.into_array::<f32>().map_err(anyhow::Error::msg)?.data,
            };
            let finite: Vec<f32> = vals.iter().copied().filter(|v| v.is_finite()).collect();
            let lo = finite.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = finite.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let span = (hi - lo).max(1e-6);
            for (i, v) in vals.iter().enumerate() {
                if v.is_finite() {
                    put(&mut out, i, depth_colour(((v - lo) / span) as f64));
                }
            }
        }
        _ => anyhow::bail!("artifact '{name}' ({} {:?}) is not image-like", raw.dtype.name(), raw.shape),
    }
    Ok(out)
}

/// Writes RGB pixels as a PNG.
pub fn write_png(path: &Path, g: &Grid<u8>) -> anyhow::Result<()> {
    image::save_buffer(path, &g.data, g.width as u32, g.height as u32, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("{}: cannot write PNG", path.display()))
}

/// Exports one artifact of a stage item as a PNG.
pub fn export(store: &Store, stage_name: &str, item: &str, artifact: &str, out: &Path) -> anyhow::Result<()> {
    let head = store.head(stage_name, item)?.with_context(|| format!("stage {stage_name} has no item '{item}'"))?;
    let raw = store.load_raw(&head.fingerprint, artifact)?;
    if raw.shape.len() == 1 && artifact.ends_with(".png") {
        return std::fs::write(out, &raw.bytes).with_context(|| format!("{}", out.display()));
    }
    write_png(out, &to_rgb(artifact, raw)?)
}

/// Places images side by side (top-aligned, black padding).
pub fn side_by_side(images: &[Grid<u8>]) -> Grid<u8> {
    let w: usize = images.iter().map(|g| g.width).sum::<usize>() + 4 * images.len().saturating_sub(1);
    let h = images.iter().map(|g| g.height).max().unwrap_or(0);
    let mut out = Grid::filled(w, h, 3, 0u8);
    let mut x0 = 0;
    for g in images {
        for y in 0..g.height {
            for x in 0..g.width {
                out.pixel_mut(x0 + x, y).copy_from_slice(g.pixel(x, y));
            }
        }
        x0 += g.width + 4;
    }
    out
}

/// A candidate render beside its query photo: query | render rgb | render depth | render normals.
pub fn compare(store: &Store, query: &str, rank: i64, mode: &str, out: &Path) -> anyhow::Result<()> {
    let q = store.load_head_raw(stage::IMPORT, &crate::source::query_key(query), "rgb")?;
    let key = crate::geometry::render_key(query, rank);
    let mut imgs = vec![to_rgb("rgb", q)?];
    for part in ["rgb", "depth_mm", "normals", "labels"] {
        let name = format!("{mode}.{part}");
        imgs.push(to_rgb(&name, store.load_head_raw(stage::RENDER, &key, &name)?)?);
    }
    write_png(out, &side_by_side(&imgs))
}

/// Why the scan graph changed (or kept) a query's decision: per candidate its error against the
/// reference pose (when there is one), the rendered fraction in both modes and each of `methods`'
/// score in both modes, the candidates each method ranks first (`*`), and which scans each merged
/// render took its pixels from.
pub fn explain(store: &Store, query: &str, methods: &[String]) -> anyhow::Result<String> {
    use rp_store::records::{RenderRow, RenderSourceRow, ScoreRow};
    let cat = crate::catalog::Catalog::load(store)?;
    let q = cat.queries.get(query).with_context(|| format!("no query '{query}' in the cache"))?;
    let cands = cat.candidates.get(query).with_context(|| format!("query '{query}' has no candidates"))?;
    let modes = [crate::geometry::MODE_SINGLE, crate::geometry::MODE_GRAPH];
    // Records of the query's render items and its score item.
    let mut renders: Vec<RenderRow> = Vec::new();
    let mut sources: Vec<RenderSourceRow> = Vec::new();
    for c in cands {
        if let Some(h) = store.head(stage::RENDER, &crate::geometry::render_key(query, c.row.rank))? {
            renders.extend(store.records_of::<RenderRow>(&h.fingerprint)?);
            sources.extend(store.records_of::<RenderSourceRow>(&h.fingerprint)?);
        }
    }
    let scores: Vec<ScoreRow> = match store.head(stage::SCORE, query)? {
        Some(h) => store.records_of::<ScoreRow>(&h.fingerprint)?,
        None => Vec::new(),
    };
    anyhow::ensure!(!renders.is_empty(), "query '{query}' has no renders: run rp-render first");
    let top = crate::eval::top1(&scores);
    let mut out = String::new();
    let gt = q.gt_camera_from_world;
    let _ = writeln!(
        out,
        "query {query} ({}, {} candidates{})",
        q.row.split,
        cands.len(),
        if gt.is_some() { "" } else { ", no reference pose" }
    );
    let score = |rank: i64, method: &str, mode: &str| {
        scores.iter().find(|s| s.rank == rank && s.method == method && s.mode == mode).and_then(|s| s.value)
    };
    let valid =
        |rank: i64, mode: &str| renders.iter().find(|r| r.rank == rank && r.mode == mode).map(|r| r.valid_fraction);
    // Header.
    let mut header =
        format!("{:>4}  {:<28} {:>8} {:>7}  {:>6} {:>6}", "rank", "db_image", "err_m", "err_deg", "valid", "valid");
    let mut header2 = format!("{:>4}  {:<28} {:>8} {:>7}  {:>6} {:>6}", "", "", "", "", "single", "graph");
    for m in methods {
        let _ = write!(header, "  {:>16}", m);
        let _ = write!(header2, "  {:>7} {:>8}", "single", "graph");
    }
    let _ = writeln!(out, "{header}\n{header2}");
    let picked = |method: &str, mode: &str, rank: i64| {
        top.get(&(crate::eval::method_id(method, mode), query.to_string())).is_some_and(|t| t.rank == rank)
    };
    let fmt_opt = |v: Option<f64>, prec: usize| v.map_or_else(|| "-".to_string(), |v| format!("{v:.prec$}"));
    for c in cands {
        let rank = c.row.rank;
        let (err_m, err_deg) = match (gt, c.camera_from_world) {
            (Some(g), Some(p)) => (
                Some(rp_core::pose::position_error_m(&p, &g)),
                Some(rp_core::pose::orientation_error_rad(&p, &g).to_degrees()),
            ),
            _ => (None, None),
        };
        let mut line = format!(
            "{rank:>4}  {:<28} {:>8} {:>7}  {:>6} {:>6}",
            c.row.db_image,
            fmt_opt(err_m, 2),
            fmt_opt(err_deg, 1),
            fmt_opt(valid(rank, modes[0]), 2),
            fmt_opt(valid(rank, modes[1]), 2)
        );
        for m in methods {
            for (mode, width) in [(modes[0], 7), (modes[1], 8)] {
                let mark = if picked(m, mode, rank) { "*" } else { " " };
                let cell = format!("{}{mark}", fmt_opt(score(rank, m, mode), 3));
                let _ = write!(line, " {cell:>width$}");
            }
            line.push(' ');
        }
        let _ = writeln!(out, "{}", line.trim_end());
    }
    let _ =
        writeln!(out, "* = the method's top-1 in that mode; err = position / orientation error of the candidate pose");
    let _ = writeln!(
        out,
        "\nscans of the merged (graph) renders, share of the image's pixels (own scan first, then by share):"
    );
    for c in cands {
        let mut rows: Vec<&RenderSourceRow> =
            sources.iter().filter(|s| s.rank == c.row.rank && s.mode == crate::geometry::MODE_GRAPH).collect();
        if rows.is_empty() {
            continue;
        }
        let own = cat.dbs.get(&c.row.db_image).map(|d| d.row.scan.as_str());
        rows.sort_by(|a, b| {
            (Some(b.scan.as_str()) == own)
                .cmp(&(Some(a.scan.as_str()) == own))
                .then(b.pixels.cmp(&a.pixels))
                .then(a.scan.cmp(&b.scan))
        });
        let parts: Vec<String> = rows
            .iter()
            .map(|s| {
                let tag = if Some(s.scan.as_str()) == own { " (own)" } else { "" };
                format!("{}{tag} {:.1} %", s.scan, 100.0 * s.fraction)
            })
            .collect();
        let _ = writeln!(out, "{:>4}  {}", c.row.rank, parts.join(", "));
    }
    Ok(out)
}
