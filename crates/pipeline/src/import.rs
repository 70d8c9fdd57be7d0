//! `import`: puts a dataset (native folder or InLoc layout) into the store, one item per scan,
//! database image, query and per-query candidate list. The whole dataset is validated before
//! anything is written, so a damaged dataset imports nothing.

use rp_core::dataset::{Candidate, DbParts};
use rp_runner::{Outcome, Output, WorkItem};
use rp_store::records::{CandidateRow, DbImageRow, QueryRow, ScanRow};

use crate::codec::pose_cols;
use crate::source::{Source, candidates_key, db_key, query_key, scan_key};
use crate::{Ctx, stage, stage_spec};

/// 2: one copy by default (scans and database images referenced, `bulk::SourceRef`).
pub const CODE_VERSION: u32 = 2;

enum Entity {
    /// With the reference kept instead of the bulk (one copy), if so.
    Scan(usize, Option<crate::bulk::SourceRef>),
    Db(usize, Option<crate::bulk::SourceRef>),
    Query(usize),
    Candidates(Vec<Candidate>),
}

/// Runs the import stage: validates `source` whole, then imports it (rp-import prints the
/// validation's warnings; this does not).
pub fn run(ctx: &Ctx<'_>, source: &dyn Source) -> anyhow::Result<rp_runner::RunReport> {
    source.validate()?;
    run_validated(ctx, source)
}

/// Runs the import stage on a source the caller has just validated whole ([`Source::validate`]),
/// so that it is not read twice (rp-import validates before it creates the cache folder).
pub fn run_validated(ctx: &Ctx<'_>, source: &dyn Source) -> anyhow::Result<rp_runner::RunReport> {
    let spec = stage_spec(ctx.cfg, stage::IMPORT)?;
    // One copy (the default): scans and database images are referenced, not copied.
    let refer = if ctx.cfg.dataset.copy_into_cache { None } else { source.root().map(crate::bulk::absolute) };
    let format = serde_json::to_value(ctx.cfg.dataset.format)?.as_str().unwrap_or_default().to_string();
    let options = crate::bulk::options_hash(&ctx.cfg.dataset);
    let reference = |name: &str, bytes: &[u8]| {
        refer.as_ref().map(|root| crate::bulk::SourceRef {
            format: format.clone(),
            dataset: root.display().to_string(),
            entity: name.to_string(),
            content: crate::bulk::content_hash(bytes),
            options: options.clone(),
            scan: None,
        })
    };
    let mut items = Vec::new();
    let mut scan_hashes = std::collections::BTreeMap::new();
    for (i, (name, bytes)) in source.scans()?.into_iter().enumerate() {
        let r = reference(&name, &bytes);
        scan_hashes.insert(name.clone(), crate::bulk::content_hash(&bytes));
        let mut w = WorkItem::new(scan_key(&name), Entity::Scan(i, r.clone())).extra("content", bytes);
        if let Some(r) = &r {
            w = w.extra("source", r.dataset.clone());
        }
        items.push(w);
    }
    for (i, (name, bytes)) in source.db_images()?.into_iter().enumerate() {
        let r = reference(&name, &bytes);
        let mut w = WorkItem::new(db_key(&name), Entity::Db(i, r.clone())).extra("content", bytes);
        if let Some(r) = &r {
            w = w.extra("source", r.dataset.clone());
        }
        items.push(w);
    }
    let queries = source.queries()?;
    for (i, (name, bytes)) in queries.iter().enumerate() {
        items.push(WorkItem::new(query_key(name), Entity::Query(i)).extra("content", bytes.clone()));
    }
    let mut by_query: std::collections::BTreeMap<String, Vec<Candidate>> = Default::default();
    for c in source.candidates() {
        by_query.entry(c.query.clone()).or_default().push(c);
    }
    for (q, cands) in by_query {
        let text: String = cands
            .iter()
            .map(|c| {
                format!(
                    "{} {} {:?} {:?}\n",
                    c.rank,
                    c.db_image,
                    c.camera_from_world.as_ref().map(pose_cols),
                    c.score.to_bits()
                )
            })
            .collect();
        items.push(WorkItem::new(candidates_key(&q), Entity::Candidates(cands)).extra("content", text.into_bytes()));
    }
    let r = crate::exec(ctx, &spec, &items, |entity, _| {
        Ok(Outcome::Done(match entity {
            Entity::Scan(i, reference) => {
                let s = source.load_scan(*i)?;
                let p = pose_cols(&s.world_from_scan);
                s.projection
                    .check_grid(s.xyz.height, s.xyz.width)
                    .map_err(|m| anyhow::anyhow!("scan {}: {m}", s.name))?;
                let k = s.projection.intrinsics();
                let projection = if k.is_some() { "perspective" } else { "panoramic" }.to_string();
                let out = match reference {
                    Some(r) => Output::new().grid(crate::bulk::SOURCE_ARTIFACT, &r.to_grid()),
                    None => Output::new().grid("xyz", &s.xyz).grid("rgb", &s.rgb),
                };
                out.record(ScanRow {
                    valid_points: s.valid_points() as i64,
                    name: s.name,
                    floor: s.floor,
                    rows: s.xyz.height as i64,
                    cols: s.xyz.width as i64,
                    qw: p[0],
                    qx: p[1],
                    qy: p[2],
                    qz: p[3],
                    tx: p[4],
                    ty: p[5],
                    tz: p[6],
                    projection,
                    fx: k.map(|k| k.fx),
                    fy: k.map(|k| k.fy),
                    cx: k.map(|k| k.cx),
                    cy: k.map(|k| k.cy),
                })
            }
            Entity::Db(i, reference) => {
                // One copy: the row needs the metadata and whether there are labels, no arrays.
                let parts =
                    if reference.is_some() { DbParts { rgb: false, xyz: false, labels: true } } else { DbParts::ALL };
                let d = source.load_db_parts(*i, parts)?;
                let p = pose_cols(&d.camera_from_world);
                let k = d.intrinsics;
                let out = match reference {
                    Some(r) => {
                        let scan = scan_hashes.get(&d.scan).map(|h| (d.scan.clone(), h.clone()));
                        let r = crate::bulk::SourceRef { scan, ..r.clone() };
                        Output::new().grid(crate::bulk::SOURCE_ARTIFACT, &r.to_grid())
                    }
                    None => {
                        let mut out = Output::new().grid("rgb", &d.rgb).grid("xyz", &d.xyz);
                        if let Some(l) = &d.labels {
                            out = out.grid("labels", l);
                        }
                        out
                    }
                };
                out.record(DbImageRow {
                    name: d.name,
                    scan: d.scan,
                    width: k.width as i64,
                    height: k.height as i64,
                    fx: k.fx,
                    fy: k.fy,
                    cx: k.cx,
                    cy: k.cy,
                    qw: p[0],
                    qx: p[1],
                    qy: p[2],
                    qz: p[3],
                    tx: p[4],
                    ty: p[5],
                    tz: p[6],
                    has_labels: i64::from(d.labels.is_some()),
                })
            }
            Entity::Query(i) => {
                let q = source.load_query(*i)?;
                let p = q.gt_camera_from_world.as_ref().map(pose_cols);
                let g = |j: usize| p.map(|p| p[j]);
                let k = q.intrinsics;
                let mut out = Output::new().grid("rgb", &q.rgb);
                if let Some(l) = &q.labels {
                    out = out.grid("labels", l);
                }
                if let Some(n) = &q.normals {
                    out = out.grid("normals", n);
                }
                out.record(QueryRow {
                    name: q.name,
                    split: q.split.as_str().to_string(),
                    width: k.width as i64,
                    height: k.height as i64,
                    fx: k.fx,
                    fy: k.fy,
                    cx: k.cx,
                    cy: k.cy,
                    qw: g(0),
                    qx: g(1),
                    qy: g(2),
                    qz: g(3),
                    tx: g(4),
                    ty: g(5),
                    tz: g(6),
                    has_labels: i64::from(q.labels.is_some()),
                    has_normals: i64::from(q.normals.is_some()),
                })
            }
            Entity::Candidates(cands) => Output::new().records(cands.iter().map(|c| {
                let p = c.camera_from_world.as_ref().map(pose_cols);
                let g = |j: usize| p.map(|p| p[j]);
                CandidateRow {
                    query: c.query.clone(),
                    rank: c.rank as i64,
                    db_image: c.db_image.clone(),
                    qw: g(0),
                    qx: g(1),
                    qy: g(2),
                    qz: g(3),
                    tx: g(4),
                    ty: g(5),
                    tz: g(6),
                    score: c.score,
                }
            })),
        }))
    })?;
    Ok(r)
}
