//! The import [`Source`] over a kapture dataset (`[dataset] format = "kapture"`, read by
//! rp-kapture): scans are the mapping part's depth frames, database images its colour frames,
//! queries the query part's images.

use std::path::Path;

use rp_core::dataset::{Candidate, DbImage, Query, Scan};
use rp_kapture::{FrameEntry, KaptureDataset, KaptureOptions};

use crate::import::Source;

fn hash_file(path: &Path) -> anyhow::Result<[u8; 32]> {
    let mut h = blake3::Hasher::new();
    let mut f = std::fs::File::open(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    std::io::copy(&mut f, &mut h).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(*h.finalize().as_bytes())
}

/// The entity's metadata (every number in full, the reader options that shape it) and the
/// hashes of its files.
fn content(meta: String, files: &[&Path]) -> anyhow::Result<Vec<u8>> {
    let mut out = meta.into_bytes();
    for f in files {
        out.extend_from_slice(&hash_file(f)?);
    }
    Ok(out)
}

/// Everything but where the dataset folder is (moving it re-imports nothing).
fn frame_meta(kind: &str, f: &FrameEntry, o: &KaptureOptions) -> String {
    let sensors = (&f.depth_sensor, &f.depth_intrinsics, &f.colour_sensor, &f.colour_intrinsics);
    let poses = (&f.depth_from_world, &f.colour_from_world);
    format!(
        "kapture {kind} {} {} {} {sensors:?} {poses:?} floor={:?} uncoloured={:?}",
        f.scan, f.db_image, f.timestamp, o.floor, o.uncoloured_points
    )
}

impl Source for KaptureDataset {
    fn validate(&self) -> anyhow::Result<Vec<String>> {
        Ok(self.validate_all()?.warnings())
    }
    fn scans(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        self.frames()
            .iter()
            .map(|f| {
                let bytes = content(frame_meta("scan", f, self.options()), &[&f.depth_file, &f.colour_file])?;
                Ok((f.scan.clone(), bytes))
            })
            .collect()
    }
    fn db_images(&self) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        (0..self.frames().len())
            .map(|i| {
                let f = self.db_frame(i).expect("one database image per frame");
                let bytes = content(frame_meta("db", f, self.options()), &[&f.colour_file, &f.depth_file])?;
                Ok((f.db_image.clone(), bytes))
            })
            .collect()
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
