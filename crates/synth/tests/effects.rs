//! The tiny preset exercises every effect the paper measures, deterministically.

use rp_core::ade20k;
use rp_synth::building::ObjectState;
use rp_synth::{CandidateKind, Dataset, SynthConfig, Truth, generate_in_memory};
use std::collections::BTreeSet;
use std::sync::LazyLock;

static TINY: LazyLock<(Dataset, Truth)> =
    LazyLock::new(|| generate_in_memory(&SynthConfig::preset("tiny").unwrap()).expect("tiny generates"));

/// Smallest channel difference (8-bit levels) that counts as a visible lighting change.
const MIN_VISIBLE_CHANGE: i32 = 12;

#[test]
fn counts_and_shapes_follow_the_config() {
    let cfg = SynthConfig::preset("tiny").unwrap();
    let (ds, truth) = &*TINY;
    assert_eq!(ds.queries.len(), cfg.queries.test + cfg.queries.train);
    assert_eq!(ds.db_images.len(), ds.scans.len() * cfg.cutouts.yaws * cfg.cutouts.pitches_deg.len());
    assert_eq!(ds.candidates.len(), ds.queries.len() * cfg.candidates.per_query);
    for s in &ds.scans {
        assert_eq!(s.xyz.shape(), [cfg.scans.rows, cfg.scans.cols, 3]);
        assert!(s.valid_points() > s.xyz.pixels() / 2, "scan {} is mostly empty", s.name);
        assert!(s.valid_points() < s.xyz.pixels(), "scan {} has no NaN (windows, range)", s.name);
    }
    for q in &ds.queries {
        assert_eq!((q.rgb.width, q.rgb.height), (cfg.queries.width, cfg.queries.height));
        let n = q.normals.as_ref().unwrap();
        for p in n.data.chunks_exact(3) {
            let len = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!(len == 0.0 || (len - 1.0).abs() < 1e-4, "normals must be unit or zero");
        }
        let labels = q.labels.as_ref().unwrap();
        assert!(labels.data.iter().all(|&l| l <= ade20k::NUM_CLASSES));
    }
    // train queries on the first floor, test queries on the others
    for qt in &truth.queries {
        let train = qt.name.starts_with("train");
        assert_eq!(qt.floor == cfg.building.floors[0], train, "{}", qt.name);
    }
}

#[test]
fn every_query_has_a_lookalike_candidate_and_a_right_one() {
    let (_, truth) = &*TINY;
    for qt in &truth.queries {
        assert!(qt.candidate_kinds.contains(&CandidateKind::LookAlike), "{} has no look-alike", qt.name);
        assert!(qt.candidate_kinds.contains(&CandidateKind::RightPlace), "{} has no right-place candidate", qt.name);
        assert!(!qt.true_db_images.is_empty());
    }
}

#[test]
fn localiser_score_is_fooled_for_some_queries_but_not_all() {
    let (ds, truth) = &*TINY;
    let fooled = truth.queries.iter().filter(|q| q.candidate_kinds[0] != CandidateKind::RightPlace).count();
    assert!(fooled > 0, "the localiser is never fooled");
    assert!(fooled < truth.queries.len(), "the localiser is always fooled");
    // the same, measured with ground-truth poses: top-1 far from the truth for some queries only
    let far = ds
        .queries
        .iter()
        .filter(|q| {
            let top = ds.candidates.iter().find(|c| c.query == q.name && c.rank == 0).unwrap();
            top.camera_from_world
                .is_none_or(|p| rp_core::pose::position_error_m(&p, q.gt_camera_from_world.as_ref().unwrap()) > 1.0)
        })
        .count();
    assert!(far > 0 && far < ds.queries.len(), "{far} of {} queries have a wrong top-1", ds.queries.len());
}

#[test]
fn people_and_new_objects_are_in_queries_but_not_in_scans() {
    let (ds, truth) = &*TINY;
    let query_only: BTreeSet<u32> = truth
        .objects
        .iter()
        .filter(|o| matches!(o.state, ObjectState::Person | ObjectState::Appeared))
        .map(|o| o.id)
        .collect();
    assert!(!query_only.is_empty());
    for s in &truth.scans {
        assert!(
            s.visible_objects.keys().all(|id| !query_only.contains(id)),
            "scan {} sees a query-time object",
            s.name
        );
    }
    let people_queries = truth.queries.iter().filter(|q| q.people_pixels > 0).count();
    assert!(people_queries > 0, "no query shows a person");
    let seen_new = truth.queries.iter().any(|q| q.visible_objects.keys().any(|id| query_only.contains(id)));
    assert!(seen_new);
    // the predicted label maps show people too
    let labelled_people =
        ds.queries.iter().filter(|q| q.labels.as_ref().unwrap().data.contains(&ade20k::PERSON)).count();
    assert!(labelled_people > 0);
    // vanished objects are in some scan
    let vanished: BTreeSet<u32> =
        truth.objects.iter().filter(|o| o.state == ObjectState::Vanished).map(|o| o.id).collect();
    assert!(truth.scans.iter().any(|s| s.visible_objects.keys().any(|id| vanished.contains(id))));
    assert!(truth.queries.iter().any(|q| q.changed_pixels > 0));
}

#[test]
fn a_single_scan_has_holes_that_a_neighbouring_scan_fills() {
    let (_, truth) = &*TINY;
    assert!(
        truth.queries.iter().any(|q| q.filled_by_other_scans > 0),
        "no query view has a point seen by another scan of its room but not by its own scan"
    );
    assert!(truth.queries.iter().any(|q| q.coverage_own_scan < q.coverage_any_scan));
}

#[test]
fn lighting_differs_between_scan_and_query_time() {
    let (_, truth) = &*TINY;
    assert!(!truth.surfaces.is_empty());
    let diff = |s: &rp_synth::SurfaceTruth| {
        (0..3).map(|c| (s.scan_rgb[c] as i32 - s.query_rgb[c] as i32).abs()).max().unwrap()
    };
    assert!(truth.surfaces.iter().all(|s| diff(s) > 0), "some surface looks the same at both times");
    assert!(truth.surfaces.iter().any(|s| diff(s) >= MIN_VISIBLE_CHANGE), "no clearly visible lighting change");
}

#[test]
fn look_alike_rooms_exist_and_some_scans_are_misregistered() {
    let (_, truth) = &*TINY;
    assert!(truth.look_alikes.values().all(|t| !t.is_empty()), "every zone has a look-alike twin");
    let cfg = SynthConfig::preset("tiny").unwrap();
    if cfg.scans.misregistered_fraction > 0.0 {
        assert!(truth.scans.iter().any(|s| s.misregistered));
    }
}

fn digest(ds: &Dataset) -> blake3::Hash {
    let mut h = blake3::Hasher::new();
    for s in &ds.scans {
        h.update(s.name.as_bytes());
        for v in &s.xyz.data {
            h.update(&v.to_bits().to_le_bytes());
        }
        h.update(&s.rgb.data);
        h.update(format!("{:?}", s.world_from_scan).as_bytes());
    }
    for d in &ds.db_images {
        h.update(d.name.as_bytes());
        h.update(&d.rgb.data);
        for v in &d.xyz.data {
            h.update(&v.to_bits().to_le_bytes());
        }
        for v in d.labels.as_ref().unwrap().data.iter() {
            h.update(&v.to_le_bytes());
        }
    }
    for q in &ds.queries {
        h.update(q.name.as_bytes());
        h.update(&q.rgb.data);
        for v in q.normals.as_ref().unwrap().data.iter() {
            h.update(&v.to_bits().to_le_bytes());
        }
        for v in q.labels.as_ref().unwrap().data.iter() {
            h.update(&v.to_le_bytes());
        }
        h.update(format!("{:?}", q.gt_camera_from_world).as_bytes());
    }
    h.update(format!("{:?}", ds.candidates).as_bytes());
    h.finalize()
}

#[test]
fn same_seed_same_bytes_on_any_thread_count_and_other_seed_differs() {
    let cfg = SynthConfig::preset("tiny").unwrap();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let a = one.install(|| generate_in_memory(&cfg).unwrap().0);
    let b = three.install(|| generate_in_memory(&cfg).unwrap().0);
    assert_eq!(digest(&a), digest(&b));
    assert_eq!(digest(&a), digest(&TINY.0));
    let mut other = cfg.clone();
    other.seed += 1;
    let c = generate_in_memory(&other).unwrap().0;
    assert_ne!(digest(&a), digest(&c));
    // a different building, not only different noise: some scan colours differ widely
    let differing = a.scans.iter().zip(&c.scans).filter(|(x, y)| x.rgb != y.rgb).count();
    assert!(differing > 0);
}
