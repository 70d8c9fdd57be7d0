//! What the import stage put in the store, as typed lookups: scans, database images, queries and
//! candidates by name, from the current import heads.

use std::collections::BTreeMap;

use rp_core::dataset::ScanProjection;
use rp_core::{Intrinsics, Iso3};
use rp_store::Store;
use rp_store::records::{CandidateRow, DbImageRow, QueryRow, ScanRow};

use crate::codec::{intrinsics, opt_pose_from_cols, pose_from_cols};
use crate::stage;

/// An imported scan.
#[derive(Clone, Debug)]
pub struct ScanInfo {
    pub row: ScanRow,
    pub world_from_scan: Iso3,
    pub projection: ScanProjection,
}

/// An imported database image.
#[derive(Clone, Debug)]
pub struct DbInfo {
    pub row: DbImageRow,
    pub intrinsics: Intrinsics,
    pub camera_from_world: Iso3,
}

/// An imported query.
#[derive(Clone, Debug)]
pub struct QueryInfo {
    pub row: QueryRow,
    pub intrinsics: Intrinsics,
    pub gt_camera_from_world: Option<Iso3>,
}

/// A candidate pose.
#[derive(Clone, Debug)]
pub struct CandInfo {
    pub row: CandidateRow,
    pub camera_from_world: Option<Iso3>,
}

/// Everything imported, by name.
#[derive(Clone, Debug, Default)]
pub struct Catalog {
    pub scans: BTreeMap<String, ScanInfo>,
    pub dbs: BTreeMap<String, DbInfo>,
    pub queries: BTreeMap<String, QueryInfo>,
    /// Per query, in rank order.
    pub candidates: BTreeMap<String, Vec<CandInfo>>,
}

/// A scan row's projection (`panoramic`, or `perspective` with its camera columns).
fn scan_projection(row: &ScanRow) -> anyhow::Result<ScanProjection> {
    match (row.projection.as_str(), row.fx, row.fy, row.cx, row.cy) {
        ("panoramic", ..) => Ok(ScanProjection::Panoramic),
        ("perspective", Some(fx), Some(fy), Some(cx), Some(cy)) => {
            Ok(ScanProjection::Perspective { intrinsics: intrinsics(row.cols, row.rows, fx, fy, cx, cy) })
        }
        (p, ..) => anyhow::bail!("scan {}: stored projection {p:?} without a usable camera", row.name),
    }
}

impl Catalog {
    pub fn load(store: &Store) -> anyhow::Result<Catalog> {
        let mut c = Catalog::default();
        for row in store.current_records::<ScanRow>(stage::IMPORT)? {
            let world_from_scan = pose_from_cols([row.qw, row.qx, row.qy, row.qz, row.tx, row.ty, row.tz])?;
            let projection = scan_projection(&row)?;
            c.scans.insert(row.name.clone(), ScanInfo { row, world_from_scan, projection });
        }
        for row in store.current_records::<DbImageRow>(stage::IMPORT)? {
            let camera_from_world = pose_from_cols([row.qw, row.qx, row.qy, row.qz, row.tx, row.ty, row.tz])?;
            let k = intrinsics(row.width, row.height, row.fx, row.fy, row.cx, row.cy);
            c.dbs.insert(row.name.clone(), DbInfo { row, intrinsics: k, camera_from_world });
        }
        for row in store.current_records::<QueryRow>(stage::IMPORT)? {
            let gt = opt_pose_from_cols([row.qw, row.qx, row.qy, row.qz, row.tx, row.ty, row.tz])?;
            let k = intrinsics(row.width, row.height, row.fx, row.fy, row.cx, row.cy);
            c.queries.insert(row.name.clone(), QueryInfo { row, intrinsics: k, gt_camera_from_world: gt });
        }
        for row in store.current_records::<CandidateRow>(stage::IMPORT)? {
            let pose = opt_pose_from_cols([row.qw, row.qx, row.qy, row.qz, row.tx, row.ty, row.tz]).ok().flatten();
            c.candidates.entry(row.query.clone()).or_default().push(CandInfo { row, camera_from_world: pose });
        }
        for v in c.candidates.values_mut() {
            v.sort_by_key(|c| c.row.rank);
        }
        if c.scans.is_empty() {
            anyhow::bail!("the store holds no imported dataset; run rp-import first");
        }
        Ok(c)
    }

    /// Database images cut out of a scan, by name.
    pub fn dbs_of_scan(&self, scan: &str) -> Vec<&DbInfo> {
        self.dbs.values().filter(|d| d.row.scan == scan).collect()
    }
}
