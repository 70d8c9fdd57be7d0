//! rp-synth: a seeded, deterministic generator of InLoc-like indoor buildings (two floors of
//! look-alike rooms, RGB-D panoramas, database cut-outs, query photos at another time, simulated
//! localiser candidates) with the ground truth only a generator knows.

pub mod building;
pub mod candidates;
pub mod capture;
pub mod config;
pub mod imresize;
pub mod material;
pub mod noise;
pub mod panorama;
pub mod scene;
pub mod shade;
pub mod sink;
pub mod storage;

pub use config::{ConfigError, SynthConfig};
pub use sink::{
    CandidateKind, Dataset, DatasetSink, MemorySink, ObjectTruth, QueryBundle, QueryPhoto, QueryTruth, ScanTruth,
    SinkError, Summary, SurfaceTruth, Truth,
};

use building::{Building, ObjectState};
use candidates::DbMeta;
use capture::{Sample, ScanCapture};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use noise::{gauss, hash, unit};
use rayon::prelude::*;
use rp_core::dataset::{DbImage, Query, Scan, Split};
use rp_core::{Grid, Intrinsics, Iso3};
use shade::{Response, white_balance};
use std::collections::BTreeMap;

/// Why generation stopped.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("dataset sink failed")]
    Sink(#[source] SinkError),
    #[error(
        "no acceptable pose for query {name} after {attempts} attempts (raise queries.max_attempts or relax limits)"
    )]
    NoQueryPose { name: String, attempts: usize },
}

/// Tags that separate the random streams of the generator.
mod stream {
    pub const SCAN_NOISE: u64 = 0x5CA0;
    pub const DB_LABELS: u64 = 0xDB1A;
    pub const QUERY_POSE: u64 = 0x9E05;
    pub const QUERY_IMAGE: u64 = 0x91AE;
    pub const QUERY_LABELS: u64 = 0x91AB;
    pub const QUERY_NORMALS: u64 = 0x9104;
    pub const CANDIDATES: u64 = 0xCA4D;
}

/// Share of sampled query pixels allowed to see nothing.
const MAX_EMPTY_FRACTION: f64 = 0.05;
/// Distance from which probe surfaces are looked at.
const PROBE_DISTANCE_M: f64 = 1.0;

/// Generates the dataset for `cfg`, streaming every entity to `sink`.
pub fn generate(cfg: &SynthConfig, sink: &mut (dyn DatasetSink + Send)) -> Result<Summary, SynthError> {
    run(cfg, sink).map(|(s, _)| s)
}

/// Generates the dataset in memory, with the ground truth (for tests).
pub fn generate_in_memory(cfg: &SynthConfig) -> Result<(Dataset, Truth), SynthError> {
    let mut sink = MemorySink::default();
    let (_, truth) = run(cfg, &mut sink)?;
    Ok((sink.dataset, truth))
}

/// The name of a database image cut out of `scan`.
pub fn db_image_name(scan: &str, yaw_deg: f64, pitch_deg: f64) -> String {
    format!("{scan}_yaw{:03}_pitch{:+03}", yaw_deg.round() as i64, pitch_deg.round() as i64)
}

/// The scanner's camera at scan time.
pub fn scan_response(cfg: &SynthConfig) -> Response {
    Response { gain: cfg.lighting.scan_gain, gamma: cfg.lighting.scan_gamma, white: [1.0; 3] }
}

/// Renders one panoramic scan of the building (for timing single scans of large presets).
pub fn render_one_scan(cfg: &SynthConfig, building: &Building, index: usize) -> Scan {
    scan_of(building, index, panorama(cfg, building, index))
}

/// Captures scan `index`'s panorama at scan time.
fn panorama(cfg: &SynthConfig, building: &Building, index: usize) -> capture::Panorama {
    let resp = scan_response(cfg);
    let cap = ScanCapture {
        rows: cfg.scans.rows,
        cols: cfg.scans.cols,
        max_range_m: cfg.scans.max_range_m,
        range_noise_m: cfg.scans.range_noise_m,
        response: &resp,
        noise_key: hash(cfg.seed, &[stream::SCAN_NOISE, index as u64]),
    };
    capture::render_scan(building, &building.scans[index], &cap)
}

/// The dataset's scan `index` from its panorama (which it consumes).
fn scan_of(building: &Building, index: usize, pano: capture::Panorama) -> Scan {
    let site = &building.scans[index];
    Scan {
        name: site.name.clone(),
        floor: building.floors[site.floor].name.clone(),
        world_from_scan: site.stored_world_from_scan,
        xyz: pano.xyz,
        rgb: pano.rgb,
        projection: rp_core::dataset::ScanProjection::Panoramic,
    }
}

/// What the producer hands to the sink, in the sink's call order.
enum Entity {
    Scan(Box<Scan>),
    /// The scan's cut-outs, in order.
    Dbs(Vec<DbImage>),
    /// A batch of queries, in order.
    Queries(Vec<sink::QueryBundle>),
}

/// Queries generated at once (bounds memory on large presets; the order stays the plan's).
const QUERY_BATCH: usize = 16;

/// Generation runs on the calling thread (parallel inside, with rayon, in whatever pool the caller
/// is in) while a second thread feeds the sink, so encoding and writing files overlaps the ray
/// casting. Entities reach the sink in the documented order whatever the thread count.
fn run(cfg: &SynthConfig, sink: &mut (dyn DatasetSink + Send)) -> Result<(Summary, Truth), SynthError> {
    cfg.validate()?;
    let building = building::build(cfg);
    let floor_names: Vec<String> = building.floors.iter().map(|f| f.name.clone()).collect();
    sink.begin(&floor_names).map_err(SynthError::Sink)?;
    // Entities are whole batches (a scan's cut-outs, a batch of queries): two in flight bound
    // the memory while the sink encodes one batch and the producer computes the next.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Entity>(2);
    let (produced, consumed) = std::thread::scope(|scope| {
        let consumer = scope.spawn(|| -> Result<(), SinkError> {
            for entity in rx {
                match entity {
                    Entity::Scan(scan) => sink.scan(*scan)?,
                    Entity::Dbs(images) => sink.db_images(images)?,
                    Entity::Queries(queries) => sink.queries(queries)?,
                }
            }
            Ok(()) // returning early drops the receiver, which stops the producer at its next send
        });
        let produced = produce(cfg, &building, tx);
        (produced, consumer.join().expect("the dataset sink thread panicked"))
    });
    consumed.map_err(SynthError::Sink)?;
    let (summary, mut truth) = match produced {
        Ok(Some(done)) => done,
        Ok(None) => unreachable!("the producer only stops early when the sink failed"),
        Err(e) => return Err(e),
    };
    truth.objects = building
        .objects
        .iter()
        .map(|o| ObjectTruth {
            id: o.id,
            class: o.class,
            zone: building.zones[o.zone].name.clone(),
            label: o.label.clone(),
            state: o.state,
        })
        .collect();
    truth.surfaces = probe_surfaces(cfg, &building);
    for z in &building.zones {
        let twins = building.zones.iter().filter(|o| o.key == z.key && o.name != z.name).map(|o| o.name.clone());
        truth.look_alikes.insert(z.name.clone(), twins.collect());
    }
    sink.finish().map_err(SynthError::Sink)?;
    Ok((summary, truth))
}

/// Computes every entity and sends it; `Ok(None)` when the receiver hung up (the sink failed).
fn produce(
    cfg: &SynthConfig,
    building: &Building,
    tx: std::sync::mpsc::SyncSender<Entity>,
) -> Result<Option<(Summary, Truth)>, SynthError> {
    let mut summary = Summary::default();
    let mut truth = Truth::default();
    let mut dbs: Vec<DbMeta> = vec![];
    let k = Intrinsics::from_hfov(cfg.cutouts.width, cfg.cutouts.height, cfg.cutouts.hfov_deg.to_radians());
    let views: Vec<(usize, usize)> =
        (0..cfg.cutouts.pitches_deg.len()).flat_map(|p| (0..cfg.cutouts.yaws).map(move |y| (p, y))).collect();
    for (si, site) in building.scans.iter().enumerate() {
        let mut pano = panorama(cfg, building, si);
        summary.scans += 1;
        summary.scan_points += (pano.xyz.width * pano.xyz.height) as u64;
        truth.scans.push(ScanTruth {
            name: site.name.clone(),
            zone: building.zones[site.zone].name.clone(),
            true_world_from_scan: site.true_world_from_scan,
            misregistered: site.misregistered,
            visible_objects: std::mem::take(&mut pano.seen),
        });
        // database cut-outs, resampled from the panorama as InLoc's are
        let images: Vec<(DbImage, DbMeta)> =
            views.par_iter().map(|&(pi, yi)| cutout(cfg, building, si, pi, yi, &k, &pano)).collect();
        let scan = scan_of(building, si, pano);
        summary.valid_scan_points += scan.valid_points() as u64;
        if tx.send(Entity::Scan(Box::new(scan))).is_err() {
            return Ok(None);
        }
        let mut batch = Vec::with_capacity(images.len());
        for (img, meta) in images {
            dbs.push(meta);
            summary.db_images += 1;
            batch.push(img);
        }
        if tx.send(Entity::Dbs(batch)).is_err() {
            return Ok(None);
        }
    }
    // queries: train on the first floor, test on the others
    let n_floors = building.floors.len();
    let plan: Vec<(Split, usize, usize)> = (0..cfg.queries.train)
        .map(|i| (Split::Train, i, 0))
        .chain((0..cfg.queries.test).map(|i| (Split::Test, i, 1 + i % (n_floors - 1))))
        .collect();
    for batch in plan.chunks(QUERY_BATCH) {
        let made: Vec<_> = batch
            .par_iter()
            .map(|&(split, i, floor)| {
                let name = format!("{}_{i:04}", split.as_str());
                make_query(cfg, building, &dbs, &name, split, floor)
            })
            .collect();
        let mut bundles = Vec::with_capacity(made.len());
        for m in made {
            let (query, photo, qt, cands) = m?;
            summary.queries += 1;
            summary.candidates += cands.len();
            truth.queries.push(qt);
            bundles.push((query, photo, cands));
        }
        if tx.send(Entity::Queries(bundles)).is_err() {
            return Ok(None);
        }
    }
    Ok(Some((summary, truth)))
}

/// A database image cut out of a scan's panorama: every pixel takes the panorama cell nearest to
/// its ray (colour, xyz with the scan's own range noise, what a segmentation would label).
fn cutout(
    cfg: &SynthConfig,
    building: &Building,
    si: usize,
    pi: usize,
    yi: usize,
    k: &Intrinsics,
    pano: &capture::Panorama,
) -> (DbImage, DbMeta) {
    let site = &building.scans[si];
    let yaw_deg = yi as f64 * 360.0 / cfg.cutouts.yaws as f64;
    let pitch_deg = cfg.cutouts.pitches_deg[pi];
    let camera_from_scan = capture::cutout_camera_from_scan(yaw_deg.to_radians(), pitch_deg.to_radians());
    let stored_cfw = camera_from_scan * site.stored_world_from_scan.inverse();
    let name = db_image_name(&site.name, yaw_deg, pitch_deg);
    let key = hash(cfg.seed, &[stream::DB_LABELS, si as u64, (pi * 1000 + yi) as u64]);
    // The cells a reader resamples the cut-out's points from (rp_synth::storage): the pose it
    // composes from the manifest's camera_from_world and world_from_scan.
    let read_camera_from_scan =
        storage::as_read_back(&stored_cfw) * storage::as_read_back(&site.stored_world_from_scan);
    let cells = storage::cutout_cells(&read_camera_from_scan, k, pano.xyz.height, pano.xyz.width);
    let mut xyz = Vec::with_capacity(k.width * k.height * 3);
    let mut samples = Vec::with_capacity(k.width * k.height);
    for cell in cells {
        xyz.extend_from_slice(&pano.xyz.data[3 * cell..3 * cell + 3]);
        samples.push(pano.samples[cell]);
    }
    let labels = capture::predict_labels(&samples, k.width, k.height, &cfg.semantics, key);
    let img = DbImage {
        name: name.clone(),
        scan: site.name.clone(),
        intrinsics: *k,
        camera_from_world: stored_cfw,
        rgb: capture::to_rgb(&samples, k.width, k.height, 0.0, 0.0, 0),
        xyz: Grid { width: k.width, height: k.height, channels: 3, data: xyz },
        labels: Some(labels),
    };
    let meta =
        DbMeta { name, scan: si, yaw_index: yi, pitch_index: pi, camera_from_scan, camera_from_world: stored_cfw };
    (img, meta)
}

/// Distance from a point to an axis-aligned box.
fn box_distance(p: &Point3<f64>, lo: &Point3<f64>, hi: &Point3<f64>) -> f64 {
    let mut d2 = 0.0;
    for a in 0..3 {
        let e = (lo[a] - p[a]).max(0.0).max(p[a] - hi[a]);
        d2 += e * e;
    }
    d2.sqrt()
}

fn make_query(
    cfg: &SynthConfig,
    building: &Building,
    dbs: &[DbMeta],
    name: &str,
    split: Split,
    floor_index: usize,
) -> Result<(Query, Option<QueryPhoto>, QueryTruth, Vec<rp_core::dataset::Candidate>), SynthError> {
    let qc = &cfg.queries;
    let floor = &building.floors[floor_index];
    let k = Intrinsics::iphone7(qc.width, qc.height);
    let split_tag = match split {
        Split::Train => 1u64,
        Split::Test => 2u64,
    };
    let qindex = name.bytes().fold(0u64, |a, b| noise::mix64(a ^ b as u64));
    let floor_scans: Vec<usize> =
        (0..building.scans.len()).filter(|&s| building.scans[s].floor == floor_index).collect();
    let rooms: Vec<usize> = floor.zones.iter().copied().filter(|&z| !building.zones[z].is_corridor()).collect();
    let corridors: Vec<usize> = floor.zones.iter().copied().filter(|&z| building.zones[z].is_corridor()).collect();
    let [gx, gy] = qc.sample_grid;
    for attempt in 0..qc.max_attempts {
        let key = hash(cfg.seed, &[stream::QUERY_POSE, split_tag, qindex, attempt as u64]);
        let u = |i: u64| unit(hash(key, &[i]));
        let zone_list = if u(0) < qc.corridor_fraction && !corridors.is_empty() { &corridors } else { &rooms };
        if zone_list.is_empty() {
            continue;
        }
        let zone = zone_list[(hash(key, &[1]) % zone_list.len() as u64) as usize];
        let z = &building.zones[zone];
        let c = qc.clearance_m;
        if z.size[0] <= 2.0 * c || z.size[1] <= 2.0 * c {
            continue;
        }
        let lx = c + (z.size[0] - 2.0 * c) * u(2);
        let ly = c + (z.size[1] - 2.0 * c) * u(3);
        let lz = qc.camera_height_m[0] + (qc.camera_height_m[1] - qc.camera_height_m[0]) * u(4);
        let eye = z.to_world([lx, ly, lz]);
        if floor.query_scene.prims.iter().any(|p| {
            let (lo, hi) = p.shape.bounds();
            box_distance(&eye, &lo, &hi) < c
        }) {
            continue;
        }
        let yaw = u(5) * std::f64::consts::TAU;
        let pitch = (qc.pitch_sigma_deg * gauss(hash(key, &[6]))).to_radians();
        let roll = (qc.roll_sigma_deg * gauss(hash(key, &[7]))).to_radians();
        let f = Vector3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin());
        let look = rp_core::pose::look_at(&eye, &(eye + f), &-Vector3::z());
        let gt: Iso3 = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll),
        ) * look;
        // cheap checks on a sample grid
        let world_from_camera = gt.inverse();
        let mut depth_sum = 0.0;
        let mut hits = 0usize;
        let mut statics: Vec<Point3<f64>> = vec![];
        let n_samples = gx * gy;
        for j in 0..gy {
            for i in 0..gx {
                let (px, py) =
                    ((i as f64 + 0.5) * qc.width as f64 / gx as f64, (j as f64 + 0.5) * qc.height as f64 / gy as f64);
                let ray = k.ray(px, py);
                let d = world_from_camera.rotation * ray.normalize();
                if let Some(hit) = floor.query_scene.cast(&eye, &d, capture::FAR_M) {
                    hits += 1;
                    depth_sum += hit.t / ray.norm();
                    let prim = &floor.query_scene.prims[hit.prim as usize];
                    let obj = &building.objects[(prim.object - 1) as usize];
                    let glass = matches!(building.materials[prim.material as usize], material::Material::Window);
                    if obj.state == ObjectState::Static && !glass {
                        statics.push(hit.point);
                    }
                }
            }
        }
        if hits == 0 || (n_samples - hits) as f64 > MAX_EMPTY_FRACTION * n_samples as f64 {
            continue;
        }
        if depth_sum / (hits as f64) < qc.min_mean_depth_m {
            continue;
        }
        let vis: Vec<Vec<bool>> = floor_scans
            .iter()
            .map(|&s| {
                statics
                    .iter()
                    .map(|p| capture::visible_from(building, &building.scans[s], p, cfg.scans.max_range_m))
                    .collect()
            })
            .collect();
        let any = (0..statics.len()).filter(|&i| vis.iter().any(|v| v[i])).count();
        let coverage_any = any as f64 / n_samples as f64;
        if coverage_any < qc.min_scan_coverage {
            continue;
        }
        // overlap of every database image of the floor
        let mut overlaps: Vec<(usize, f64)> = vec![];
        for (di, db) in dbs.iter().enumerate() {
            let Some(fs) = floor_scans.iter().position(|&s| s == db.scan) else { continue };
            let site = &building.scans[db.scan];
            let cfs = db.camera_from_scan * site.true_world_from_scan.inverse();
            let kd = Intrinsics::from_hfov(cfg.cutouts.width, cfg.cutouts.height, cfg.cutouts.hfov_deg.to_radians());
            let count = statics
                .iter()
                .enumerate()
                .filter(|(i, p)| {
                    vis[fs][*i]
                        && kd.project(&(cfs * **p)).is_some_and(|uv| {
                            uv.x >= -0.5
                                && uv.y >= -0.5
                                && uv.x < kd.width as f64 - 0.5
                                && uv.y < kd.height as f64 - 0.5
                        })
                })
                .count();
            if count > 0 {
                overlaps.push((di, count as f64 / n_samples as f64));
            }
        }
        overlaps.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let Some(&(best, _)) = overlaps.first() else { continue };
        if overlaps[0].1 < cfg.candidates.min_overlap {
            continue;
        }
        // accepted: render the photo at query time
        let ik = hash(cfg.seed, &[stream::QUERY_IMAGE, split_tag, qindex]);
        let ui = |i: u64| unit(hash(ik, &[i]));
        let lc = &cfg.lighting;
        let lerp = |r: [f64; 2], t: f64| r[0] + (r[1] - r[0]) * t;
        let response = Response {
            gain: lerp(lc.query_exposure, ui(1)),
            gamma: lerp(lc.query_gamma, ui(2)),
            white: white_balance(lerp(lc.query_colour_temperature, ui(3)), lc.colour_temperature_strength),
        };
        let samples = capture::render_view(building, &floor.query_scene, &building.query_lighting, &response, &k, &gt);
        let render = capture::to_rgb(&samples, k.width, k.height, qc.blur_sigma_px, qc.noise_sigma, ik);
        // The photo InLoc would read is full resolution; the working image is its 1/factor shrink.
        let (rgb, photo) = match qc.full_resolution_factor {
            1 => (render, None),
            f => {
                let full = imresize::replicate(&render, f);
                let scale = 1.0 / f as f64;
                let rgb = imresize::imresize(&full, scale);
                (rgb, Some(QueryPhoto { query: name.to_string(), rgb: full, scale }))
            }
        };
        let lk = hash(cfg.seed, &[stream::QUERY_LABELS, split_tag, qindex]);
        let labels = capture::predict_labels(&samples, k.width, k.height, &cfg.semantics, lk);
        let nk = hash(cfg.seed, &[stream::QUERY_NORMALS, split_tag, qindex]);
        let normals = capture::predict_normals(&samples, k.width, k.height, &gt, &cfg.normals, nk);
        let (visible, people, changed) = object_stats(building, &samples);
        let own = best;
        let own_scan = dbs[own].scan;
        let own_fs = floor_scans.iter().position(|&s| s == own_scan).unwrap_or(0);
        let same_zone: Vec<usize> = floor_scans
            .iter()
            .enumerate()
            .filter(|(_, s)| building.scans[**s].zone == building.scans[own_scan].zone && **s != own_scan)
            .map(|(i, _)| i)
            .collect();
        let own_count = (0..statics.len()).filter(|&i| vis[own_fs][i]).count();
        let filled = (0..statics.len()).filter(|&i| !vis[own_fs][i] && same_zone.iter().any(|&f| vis[f][i])).count();
        let changed_fraction = changed as f64 / samples.len() as f64;
        let ck = hash(cfg.seed, &[stream::CANDIDATES, split_tag, qindex]);
        let (cands, kinds) =
            candidates::simulate(&cfg.candidates, building, dbs, name, &gt, &overlaps, changed_fraction, ck);
        let qt = QueryTruth {
            name: name.to_string(),
            floor: floor.name.clone(),
            zone: z.name.clone(),
            true_db_images: overlaps
                .iter()
                .filter(|(_, o)| *o >= cfg.candidates.min_overlap)
                .map(|(d, o)| (dbs[*d].name.clone(), *o))
                .collect(),
            own_scan: building.scans[own_scan].name.clone(),
            visible_objects: visible,
            people_pixels: people,
            changed_pixels: changed,
            coverage_own_scan: own_count as f64 / n_samples as f64,
            coverage_any_scan: coverage_any,
            filled_by_other_scans: filled,
            candidate_kinds: kinds,
        };
        let query = Query {
            name: name.to_string(),
            split,
            intrinsics: k,
            rgb,
            gt_camera_from_world: Some(gt),
            labels: Some(labels),
            normals: Some(normals),
        };
        return Ok((query, photo, qt, cands));
    }
    Err(SynthError::NoQueryPose { name: name.to_string(), attempts: qc.max_attempts })
}

fn object_stats(building: &Building, samples: &[Sample]) -> (BTreeMap<u32, usize>, usize, usize) {
    let mut visible = BTreeMap::new();
    let (mut people, mut changed) = (0, 0);
    for s in samples.iter().filter(|s| s.is_hit()) {
        *visible.entry(s.object).or_insert(0) += 1;
        let state = building.objects[(s.object - 1) as usize].state;
        if state == ObjectState::Person {
            people += 1;
        }
        if state.changed_at_query_time() {
            changed += 1;
        }
    }
    (visible, people, changed)
}

fn probe_surfaces(cfg: &SynthConfig, building: &Building) -> Vec<SurfaceTruth> {
    let lc = &cfg.lighting;
    let mid = |r: [f64; 2]| 0.5 * (r[0] + r[1]);
    let reference = Response {
        gain: mid(lc.query_exposure),
        gamma: mid(lc.query_gamma),
        white: white_balance(mid(lc.query_colour_temperature), lc.colour_temperature_strength),
    };
    let scan = scan_response(cfg);
    let mut out = vec![];
    for (name, zone, point, normal) in &building.probes {
        let floor = &building.floors[building.zones[*zone].floor];
        let eye = point + normal * PROBE_DISTANCE_M;
        let a = capture::shade_ray(building, &floor.scan_scene, &building.scan_lighting, &scan, &eye, &-normal);
        let b = capture::shade_ray(building, &floor.query_scene, &building.query_lighting, &reference, &eye, &-normal);
        let round = |c: [f64; 3]| c.map(|v| v.round().clamp(0.0, 255.0) as u8);
        out.push(SurfaceTruth { name: name.clone(), class: a.class, scan_rgb: round(a.rgb), query_rgb: round(b.rgb) });
    }
    out
}
