//! `semantics`: superclass maps and the verification masks A/B/C of every labelled query,
//! superclass maps of labelled database images, and labelled scan points for PSC (each scan point
//! takes the label of a database image of its scan that sees it).

use anyhow::Context;
use rp_core::Grid;
use rp_runner::{Outcome, Output, WorkItem};
use rp_semantics::{LabelledView, MaskVariant, SuperclassTable};

use crate::catalog::Catalog;
use crate::codec::load_grid;
use crate::predict::{db_labels_stage, query_labels_stage};
use crate::source::{db_key, query_key, scan_key};
use crate::{Ctx, stage, stage_spec};

pub const CODE_VERSION: u32 = 1;

/// Tolerance of the label transfer's visibility check: `abs + rel · depth`.
const TRANSFER_ABS_TOL_M: f64 = 0.05;
const TRANSFER_REL_TOL: f64 = 0.02;

/// Artifact name of a mask variant.
pub fn mask_name(v: MaskVariant) -> &'static str {
    match v {
        MaskVariant::A => "mask_a",
        MaskVariant::B => "mask_b",
        MaskVariant::C => "mask_c",
    }
}

/// Each item names the stage its labels come from (import, or predict: see
/// `predict::query_labels_stage`); a scan item, each of its database images with theirs.
enum Item {
    Query(&'static str),
    Db(&'static str),
    Scan(Vec<(String, &'static str)>),
}

/// Loads the superclass table named by the config.
pub fn table(ctx: &Ctx<'_>) -> anyhow::Result<(SuperclassTable, Vec<u8>)> {
    // Relative to the config file's folder; the fingerprints hash the file's content (and the
    // field as written), not where the checkout is.
    let path = &ctx.cfg.resolve(&ctx.cfg.semantics.superclass_csv);
    let bytes =
        std::fs::read(path).with_context(|| format!("{}: cannot read the superclass mapping", path.display()))?;
    // Parse the bytes already read (their hash enters the fingerprints) rather than reading again.
    let text = std::str::from_utf8(&bytes).with_context(|| format!("{}: not UTF-8", path.display()))?;
    Ok((SuperclassTable::parse(text, &path.display().to_string())?, bytes))
}

/// Runs the semantics stage.
pub fn run(ctx: &Ctx<'_>) -> anyhow::Result<rp_runner::RunReport> {
    let spec = stage_spec(ctx.cfg, stage::SEMANTICS)?;
    crate::predict::check_fresh(ctx, stage::SEMANTICS)?;
    let cat = Catalog::load(ctx.store)?;
    let (table, csv) = table(ctx)?;
    let mut items = Vec::new();
    for (q, info) in &cat.queries {
        if let Some(from) = query_labels_stage(ctx.cfg, &info.row) {
            items.push(
                WorkItem::new(query_key(q), Item::Query(from))
                    .input(from, query_key(q))
                    .extra("superclasses", csv.clone()),
            );
        }
    }
    for (d, info) in &cat.dbs {
        if let Some(from) = db_labels_stage(ctx.cfg, &info.row) {
            items.push(
                WorkItem::new(db_key(d), Item::Db(from)).input(from, db_key(d)).extra("superclasses", csv.clone()),
            );
        }
    }
    for s in cat.scans.keys() {
        let dbs: Vec<(String, &'static str)> = cat
            .dbs_of_scan(s)
            .into_iter()
            .filter_map(|d| db_labels_stage(ctx.cfg, &d.row).map(|from| (d.row.name.clone(), from)))
            .collect();
        let mut w = WorkItem::new(scan_key(s), Item::Scan(dbs.clone())).input(stage::IMPORT, scan_key(s));
        for (d, from) in &dbs {
            w = w.input(stage::IMPORT, db_key(d));
            if *from != stage::IMPORT {
                w = w.input(from, db_key(d));
            }
        }
        items.push(w);
    }
    let skip = ctx.skip_bad_items();
    let r = crate::exec(ctx, &spec, &items, |item, ictx| {
        let key = ictx.key;
        let bad = |e: rp_semantics::SemanticsError| -> anyhow::Result<Outcome> {
            if skip { Ok(Outcome::Skip(e.to_string())) } else { Err(anyhow::anyhow!("{key}: {e}")) }
        };
        match item {
            Item::Query(from) => {
                let labels: Grid<u16> = load_grid(ictx, from, key, "labels")?;
                let sc = match rp_semantics::superclass_map(&labels, &table) {
                    Ok(s) => s,
                    Err(e) => return bad(e),
                };
                let mut out = Output::new().grid("superclass", &sc);
                for v in [MaskVariant::A, MaskVariant::B, MaskVariant::C] {
                    out = out.grid(mask_name(v), &rp_semantics::verification_mask(&labels, &table, v)?);
                }
                Ok(Outcome::Done(out))
            }
            Item::Db(from) => {
                let name = key.strip_prefix("db/").unwrap_or(key);
                let labels = db_labels(ctx, ictx, from, name)?;
                match rp_semantics::superclass_map(&labels, &table) {
                    Ok(s) => Ok(Outcome::Done(Output::new().grid("superclass", &s))),
                    Err(e) => bad(e),
                }
            }
            Item::Scan(dbs) => {
                let name = key.strip_prefix("scan/").unwrap_or(key);
                let scan = &cat.scans[name];
                let xyz = crate::bulk::scan_points(&ctx.cfg.dataset, ictx, name)?;
                let mut grids = Vec::with_capacity(dbs.len());
                for (d, from) in dbs {
                    let (labels, dxyz) = if *from == stage::IMPORT {
                        let a = crate::bulk::db_arrays(&ctx.cfg.dataset, ictx, d, true, true)?;
                        (a.labels.with_context(|| format!("database image {d} has no labels"))?, a.xyz)
                    } else {
                        let labels: Grid<u16> = load_grid(ictx, from, &db_key(d), "labels")?;
                        (labels, crate::bulk::db_arrays(&ctx.cfg.dataset, ictx, d, true, false)?.xyz)
                    };
                    if let Err(e) = rp_semantics::validate_labels(&labels) {
                        return bad(e);
                    }
                    let info = &cat.dbs[d];
                    grids.push((info.intrinsics, info.camera_from_world * scan.world_from_scan, labels, dxyz));
                }
                let views: Vec<LabelledView<'_>> = grids
                    .iter()
                    .map(|(k, c, l, x)| LabelledView { intrinsics: *k, camera_from_scan: *c, labels: l, xyz: x })
                    .collect();
                let labels = rp_semantics::transfer_labels_to_scan(&xyz, &views, TRANSFER_ABS_TOL_M, TRANSFER_REL_TOL);
                let g = Grid::from_vec(xyz.width, xyz.height, 1, labels)?;
                Ok(Outcome::Done(Output::new().grid("labels", &g)))
            }
        }
    })?;
    Ok(r)
}

/// A database image's labels from the stage that provides them (the import's through
/// [`crate::bulk`], which may read them from the dataset).
fn db_labels(ctx: &Ctx<'_>, ictx: &rp_runner::ItemCtx<'_>, from: &str, name: &str) -> anyhow::Result<Grid<u16>> {
    if from == stage::IMPORT {
        let a = crate::bulk::db_arrays(&ctx.cfg.dataset, ictx, name, false, true)?;
        return a.labels.with_context(|| format!("database image {name} has no labels"));
    }
    load_grid(ictx, from, &db_key(name), "labels")
}
