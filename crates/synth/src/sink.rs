//! Where generated entities go: the `DatasetSink` trait, an in-memory sink and the ground truth
//! only the generator knows.

use crate::building::ObjectState;
use rp_core::Grid;
use rp_core::Iso3;
use rp_core::dataset::{Candidate, DbImage, Query, Scan};
use std::collections::BTreeMap;

/// A query's full-resolution photo: the query's working image (`Query::rgb`) is
/// `crate::imresize::imresize(&rgb, scale)` (InLoc: the iPhone JPEG shrunk by 1/8).
#[derive(Clone, Debug, PartialEq)]
pub struct QueryPhoto {
    pub query: String,
    pub rgb: Grid<u8>,
    /// Working size over full size, e.g. 0.125.
    pub scale: f64,
}

/// Error a sink reports; the generator wraps it and stops.
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// Receives the dataset entity by entity, so large presets never sit in memory at once. Calls come
/// in this order: `begin`, then per floor each scan followed by its database images, then each
/// query followed by its candidates (in the localiser's rank order), then `finish`.
pub trait DatasetSink {
    fn begin(&mut self, floors: &[String]) -> Result<(), SinkError>;
    fn scan(&mut self, scan: Scan) -> Result<(), SinkError>;
    fn db_image(&mut self, image: DbImage) -> Result<(), SinkError>;
    fn query(&mut self, query: Query) -> Result<(), SinkError>;
    /// A query that has a full-resolution photo (its `rgb` is the photo's shrink); sinks that
    /// cannot store the photo keep the query alone (the default).
    fn query_with_photo(&mut self, query: Query, photo: QueryPhoto) -> Result<(), SinkError> {
        let _ = photo;
        self.query(query)
    }
    fn candidates(&mut self, query: &str, candidates: Vec<Candidate>) -> Result<(), SinkError>;
    fn finish(&mut self) -> Result<(), SinkError>;
    /// A scan's database images, in order (as many `db_image` calls, the default): a sink may
    /// encode them at once.
    fn db_images(&mut self, images: Vec<DbImage>) -> Result<(), SinkError> {
        images.into_iter().try_for_each(|i| self.db_image(i))
    }
    /// Consecutive queries, each with its photo if it has one and its candidates, in order (as
    /// many `query`/`query_with_photo` + `candidates` calls, the default).
    fn queries(&mut self, queries: Vec<QueryBundle>) -> Result<(), SinkError> {
        for (q, photo, cands) in queries {
            let name = q.name.clone();
            match photo {
                Some(p) => self.query_with_photo(q, p)?,
                None => self.query(q)?,
            }
            self.candidates(&name, cands)?;
        }
        Ok(())
    }
}

/// A query as the generator hands it to a sink: the query, its full-resolution photo if it has
/// one, its candidates in rank order.
pub type QueryBundle = (Query, Option<QueryPhoto>, Vec<Candidate>);

/// A whole dataset in memory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    pub floors: Vec<String>,
    pub scans: Vec<Scan>,
    pub db_images: Vec<DbImage>,
    pub queries: Vec<Query>,
    /// All candidates, grouped by query in query order, each group in rank order.
    pub candidates: Vec<Candidate>,
    /// Full-resolution photos of the queries that have one, in query order.
    pub query_photos: Vec<QueryPhoto>,
}

/// A sink that keeps everything.
#[derive(Debug, Default)]
pub struct MemorySink {
    pub dataset: Dataset,
}

impl DatasetSink for MemorySink {
    fn begin(&mut self, floors: &[String]) -> Result<(), SinkError> {
        self.dataset.floors = floors.to_vec();
        Ok(())
    }
    fn scan(&mut self, scan: Scan) -> Result<(), SinkError> {
        self.dataset.scans.push(scan);
        Ok(())
    }
    fn db_image(&mut self, image: DbImage) -> Result<(), SinkError> {
        self.dataset.db_images.push(image);
        Ok(())
    }
    fn query(&mut self, query: Query) -> Result<(), SinkError> {
        self.dataset.queries.push(query);
        Ok(())
    }
    fn query_with_photo(&mut self, query: Query, photo: QueryPhoto) -> Result<(), SinkError> {
        self.dataset.queries.push(query);
        self.dataset.query_photos.push(photo);
        Ok(())
    }
    fn candidates(&mut self, _query: &str, candidates: Vec<Candidate>) -> Result<(), SinkError> {
        self.dataset.candidates.extend(candidates);
        Ok(())
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

/// Counts of what was generated.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    pub scans: usize,
    pub db_images: usize,
    pub queries: usize,
    pub candidates: usize,
    pub scan_points: u64,
    pub valid_scan_points: u64,
}

/// How a candidate was simulated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CandidateKind {
    /// From a database image that sees the query's place; pose near the truth.
    RightPlace,
    /// The query's pose relative to its scan, applied to the corresponding scan of a look-alike.
    LookAlike,
    /// A database image of some other place.
    Unrelated,
}

/// Ground truth of one scan.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanTruth {
    pub name: String,
    pub zone: String,
    pub true_world_from_scan: Iso3,
    pub misregistered: bool,
    /// Object ids with at least one scan point, with their point counts.
    pub visible_objects: BTreeMap<u32, usize>,
}

/// Ground truth of one query.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryTruth {
    pub name: String,
    pub floor: String,
    pub zone: String,
    /// Database images that see the query's view, with the fraction of sampled pixels they see,
    /// best first.
    pub true_db_images: Vec<(String, f64)>,
    /// Scan of the best database image.
    pub own_scan: String,
    /// Object ids visible in the (true) query image with pixel counts.
    pub visible_objects: BTreeMap<u32, usize>,
    /// Pixels showing people.
    pub people_pixels: usize,
    /// Pixels showing objects that appeared, moved or changed since scan time.
    pub changed_pixels: usize,
    /// Sampled static pixels seen by the own scan / by some scan of the floor.
    pub coverage_own_scan: f64,
    pub coverage_any_scan: f64,
    /// Sampled static pixels not seen by the own scan but by another scan of the same zone.
    pub filled_by_other_scans: usize,
    /// Kinds of the candidates, in rank order.
    pub candidate_kinds: Vec<CandidateKind>,
}

/// Colour of a named surface at scan time and in a reference query-time photo.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceTruth {
    pub name: String,
    pub class: u16,
    pub scan_rgb: [u8; 3],
    pub query_rgb: [u8; 3],
}

/// One object of the building.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectTruth {
    pub id: u32,
    pub class: u16,
    pub zone: String,
    pub label: String,
    pub state: ObjectState,
}

/// What only the generator knows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Truth {
    pub scans: Vec<ScanTruth>,
    pub queries: Vec<QueryTruth>,
    pub objects: Vec<ObjectTruth>,
    pub surfaces: Vec<SurfaceTruth>,
    /// Zone name → names of the zones built from the same template.
    pub look_alikes: BTreeMap<String, Vec<String>>,
}
