//! Simulated localiser output (InLoc's DensePE): right-place candidates with errors from
//! centimetres to metres, look-alike candidates (right relative pose, wrong room) and unrelated
//! ones, scored by a noisy inlier count driven by visual similarity. See the crate README.

use crate::building::Building;
use crate::config::CandidateConfig;
use crate::noise::{gauss, hash, unit};
use crate::sink::CandidateKind;
use nalgebra::{Translation3, Unit, UnitQuaternion, Vector3};
use rp_core::Iso3;
use rp_core::dataset::Candidate;

/// What the generator remembers of each database image.
#[derive(Clone, Debug)]
pub struct DbMeta {
    pub name: String,
    /// Index into `Building::scans`.
    pub scan: usize,
    pub yaw_index: usize,
    pub pitch_index: usize,
    pub camera_from_scan: Iso3,
    /// As stored (through the stored, possibly misregistered, `world_from_scan`).
    pub camera_from_world: Iso3,
}

/// Candidates for one query, in rank order, with their kinds.
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    cfg: &CandidateConfig,
    building: &Building,
    dbs: &[DbMeta],
    query_name: &str,
    gt_camera_from_world: &Iso3,
    overlaps: &[(usize, f64)],
    changed_fraction: f64,
    key: u64,
) -> (Vec<Candidate>, Vec<CandidateKind>) {
    let u = |i: u64, j: u64| unit(hash(key, &[i, j]));
    let g = |i: u64, j: u64| gauss(hash(key, &[i, j]));
    let log_uniform = |r: [f64; 2], x: f64| (r[0].ln() + (r[1].max(r[0]).ln() - r[0].ln()) * x).exp();
    let mut out: Vec<(Option<Iso3>, usize, f64, CandidateKind)> = vec![];
    let true_dbs: Vec<(usize, f64)> =
        overlaps.iter().copied().filter(|(_, o)| *o >= cfg_min(cfg)).take(cfg.right_place_max).collect();
    let camera_from_true_scan = |db: usize| {
        let site = &building.scans[dbs[db].scan];
        gt_camera_from_world * site.true_world_from_scan
    };
    // right place
    for (k, &(db, overlap)) in true_dbs.iter().enumerate() {
        let k = k as u64;
        let e_t = log_uniform(cfg.position_error_m, u(k, 1));
        let e_r = log_uniform(cfg.orientation_error_deg, u(k, 2)).to_radians();
        let site = &building.scans[dbs[db].scan];
        let pose = camera_from_true_scan(db) * site.stored_world_from_scan.inverse();
        let pose = perturb(&pose, e_t, e_r, hash(key, &[k, 3]));
        let sim = overlap * (-e_t / cfg.inlier_error_scale_m).exp() * (1.0 - 0.5 * changed_fraction);
        out.push((Some(pose), db, sim, CandidateKind::RightPlace));
    }
    // look-alikes of the best true image's scan
    if let Some(&(best, best_overlap)) = true_dbs.first() {
        let site = &building.scans[dbs[best].scan];
        let zone = &building.zones[site.zone];
        let mut twins: Vec<usize> = (0..building.scans.len())
            .filter(|&s| {
                let z = &building.zones[building.scans[s].zone];
                z.key == zone.key && building.scans[s].zone != site.zone
            })
            .collect();
        // one scan per twin zone: the same slot, or the nearest slot that exists
        twins.sort_by_key(|&s| {
            let sl = building.scans[s].slot as i64;
            (building.scans[s].zone, (sl - site.slot as i64).abs(), s)
        });
        twins.dedup_by_key(|s| building.scans[*s].zone);
        twins.sort_by_key(|&s| hash(key, &[s as u64, 99]));
        for (j, &twin) in twins.iter().take(cfg.lookalike_max).enumerate() {
            let Some(db) = dbs.iter().position(|d| {
                d.scan == twin && d.yaw_index == dbs[best].yaw_index && d.pitch_index == dbs[best].pitch_index
            }) else {
                continue;
            };
            let j = j as u64 + 100;
            let pose = camera_from_true_scan(best) * building.scans[twin].stored_world_from_scan.inverse();
            let pose =
                perturb(&pose, cfg.wrong_pose_noise_m * u(j, 1), 0.5f64.to_radians() * u(j, 2), hash(key, &[j, 3]));
            let s = cfg.lookalike_similarity;
            let sim = best_overlap * (s[0] + (s[1] - s[0]) * u(j, 4));
            out.push((Some(pose), db, sim, CandidateKind::LookAlike));
        }
    }
    // unrelated places fill the list
    let own_zone = true_dbs.first().map(|(d, _)| building.scans[dbs[*d].scan].zone);
    let mut j = 200u64;
    let mut guard = 0;
    while out.len() < cfg.per_query && guard < 100 * cfg.per_query && !dbs.is_empty() {
        guard += 1;
        j += 1;
        let db = (hash(key, &[j, 1]) % dbs.len() as u64) as usize;
        if Some(building.scans[dbs[db].scan].zone) == own_zone || out.iter().any(|o| o.1 == db) {
            continue;
        }
        let pose = perturb(&dbs[db].camera_from_world, 0.5 + u(j, 2), 5f64.to_radians() * u(j, 3), hash(key, &[j, 4]));
        let s = cfg.unrelated_similarity;
        out.push((Some(pose), db, s[0] + (s[1] - s[0]) * u(j, 5), CandidateKind::Unrelated));
    }
    // scores and failures
    let mut scored: Vec<(f64, String, Option<Iso3>, CandidateKind)> = out
        .into_iter()
        .enumerate()
        .map(|(i, (pose, db, sim, kind))| {
            let i = i as u64 + 1000;
            let score = (cfg.inlier_scale * sim * (cfg.score_log_sigma * g(i, 1)).exp()).round().max(0.0);
            let pose = if u(i, 2) < cfg.failure_probability { None } else { pose };
            (score, dbs[db].name.clone(), pose, kind)
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let kinds = scored.iter().map(|s| s.3).collect();
    let cands = scored
        .into_iter()
        .enumerate()
        .map(|(rank, (score, db_image, pose, _))| Candidate {
            query: query_name.to_string(),
            rank,
            db_image,
            camera_from_world: pose,
            score,
        })
        .collect();
    (cands, kinds)
}

fn cfg_min(cfg: &CandidateConfig) -> f64 {
    cfg.min_overlap
}

/// Moves a camera centre by `e_t` metres in a random direction (mostly horizontal) and turns it by
/// `e_r` radians about a random axis.
pub fn perturb(camera_from_world: &Iso3, e_t: f64, e_r: f64, key: u64) -> Iso3 {
    let mut world_from_camera = camera_from_world.inverse();
    let dir = Vector3::new(gauss(hash(key, &[1])), gauss(hash(key, &[2])), 0.3 * gauss(hash(key, &[3])));
    let dir = dir.try_normalize(1e-12).unwrap_or(Vector3::x());
    world_from_camera.translation = Translation3::from(world_from_camera.translation.vector + dir * e_t);
    let axis = Vector3::new(gauss(hash(key, &[4])), gauss(hash(key, &[5])), gauss(hash(key, &[6])));
    if let Some(a) = Unit::try_new(axis, 1e-12) {
        world_from_camera.rotation *= UnitQuaternion::from_axis_angle(&a, e_r);
    }
    world_from_camera.inverse()
}
