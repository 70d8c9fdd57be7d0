//! The import [`Source`] over a kapture dataset (`[dataset] format = "kapture"`, read by
//! rp-kapture): scans are the mapping part's depth frames, database images its colour frames,
//! queries the query part's images.

use std::path::Path;

use rp_core::dataset::{Candidate, DbImage, Query, Scan};
use rp_kapture::{FrameEntry, KaptureDataset, KaptureOptions};

use crate::source::{Source, hash_file};

/// The entity's metadata (every number in full, the reader options that shape it) and the
/// hashes of its files.
fn content(meta: String, files: &[&Path]) -> anyhow::Result<Vec<u8>> {
    let mut out = meta.into_bytes();
    for f in files {
        out.extend_from_slice(&hash_file(f)?);
    }
    Ok(out)
}

/// Everything but where the dataset folder is (moving it re-imports nothing). `max_depth_m`
/// enters only when set, so the bytes of datasets imported before it existed stay the same.
fn frame_meta(kind: &str, f: &FrameEntry, o: &KaptureOptions) -> String {
    let sensors = (&f.depth_sensor, &f.depth_intrinsics, &f.colour_sensor, &f.colour_intrinsics);
    let poses = (&f.depth_from_world, &f.colour_from_world);
    let max_depth = if o.max_depth_m > 0.0 { format!(" max_depth={:?}", o.max_depth_m) } else { String::new() };
    format!(
        "kapture {kind} {} {} {} {sensors:?} {poses:?} floor={:?} uncoloured={:?}{max_depth}",
        f.scan, f.db_image, f.timestamp, o.floor, o.uncoloured_points
    )
}

fn scan_bytes(ds: &KaptureDataset, f: &FrameEntry) -> anyhow::Result<Vec<u8>> {
    content(frame_meta("scan", f, ds.options()), &[&f.depth_file, &f.colour_file])
}

fn db_bytes(ds: &KaptureDataset, f: &FrameEntry) -> anyhow::Result<Vec<u8>> {
    content(frame_meta("db", f, ds.options()), &[&f.colour_file, &f.depth_file])
}

impl Source for KaptureDataset {
    fn validate(&self) -> anyhow::Result<Vec<String>> {
        Ok(self.validate_all()?.warnings())
    }
    /// One copy: the stages read the frames from the dataset folder (see `crate::bulk`).
    fn root(&self) -> Option<&Path> {
        Some(KaptureDataset::root(self))
    }
    fn scans(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        self.frames().iter().map(|f| Ok((f.scan.clone(), scan_bytes(self, f)?))).collect()
    }
    fn db_images(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        (0..self.frames().len())
            .map(|i| {
                let f = self.db_frame(i).expect("one database image per frame");
                Ok((f.db_image.clone(), db_bytes(self, f)?))
            })
            .collect()
    }
    fn scan_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        let Some(i) = self.scan_index(name) else { return Ok(None) };
        Ok(Some((i, scan_bytes(self, &self.frames()[i])?)))
    }
    fn db_content(&self, name: &str) -> anyhow::Result<Option<(usize, Vec<u8>)>> {
        let Some(i) = self.db_index(name) else { return Ok(None) };
        let f = self.db_frame(i).expect("an index db_index gave");
        Ok(Some((i, db_bytes(self, f)?)))
    }
    fn queries(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        KaptureDataset::queries(self)
            .iter()
            .map(|q| {
                let meta =
                    (&q.name, q.split.as_str(), &q.record_path, &q.sensor, &q.intrinsics, &q.gt_camera_from_world);
                Ok((q.name.clone(), content(format!("kapture query {meta:?}"), &[&q.file])?))
            })
            .collect()
    }
    fn load_scan(&self, i: usize) -> anyhow::Result<Scan> {
        Ok(KaptureDataset::load_scan(self, i)?)
    }
    fn load_db_image(&self, i: usize) -> anyhow::Result<DbImage> {
        Ok(KaptureDataset::load_db_image(self, i)?)
    }
    fn load_query(&self, i: usize) -> anyhow::Result<Query> {
        Ok(KaptureDataset::load_query(self, i)?)
    }
    fn candidates(&self) -> Vec<Candidate> {
        KaptureDataset::candidates(self).to_vec()
    }
}
