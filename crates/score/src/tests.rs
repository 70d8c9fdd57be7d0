//! Known-answer tests of the scores.

use super::*;
use rand::{Rng, SeedableRng};
use rp_core::ade20k::{CHAIR, PERSON, TABLE, WALL};

const W: usize = 96;
const H: usize = 72;

fn textured(seed: u64, shift: usize) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let base: Vec<f32> = (0..(W + 16) * H).map(|_| rng.random::<f32>()).collect();
    // Smooth blobs so dense SIFT sees structure, not pixel noise.
    let mut img = vec![0.0f32; W * H];
    for y in 0..H {
        for x in 0..W {
            let mut s = 0.0;
            for dx in 0..4 {
                s += base[y * (W + 16) + x + shift + dx];
            }
            img[y * W + x] = s / 4.0;
        }
    }
    img
}

fn flat_normals(v: [f32; 3]) -> Grid<f32> {
    Grid::from_vec(W, H, 3, (0..W * H).flat_map(|_| v).collect()).unwrap()
}

struct Fixture {
    gray: Vec<f32>,
    valid: Vec<bool>,
    normals: Grid<f32>,
    labels: Grid<u16>,
}

fn fixture(gray: Vec<f32>) -> Fixture {
    Fixture {
        gray,
        valid: vec![true; W * H],
        normals: flat_normals([0.0, 0.0, -1.0]),
        labels: Grid::filled(W, H, 1, WALL),
    }
}

fn view(f: &Fixture) -> RenderView<'_> {
    RenderView { gray: &f.gray, valid: &f.valid, normals: &f.normals, labels: &f.labels }
}

fn score_of(scores: &[Score], m: Method) -> Score {
    *scores.iter().find(|s| s.method == m).unwrap()
}

fn run(q: &QueryView<'_>, r: &RenderView<'_>) -> Vec<Score> {
    let cfg = ScoreConfig::default();
    score_candidate(q, r, None, &DsiftConfig::default(), &cfg, &SuperclassTable::builtin(), PscLevel::Superclass)
        .unwrap()
        .0
}

#[test]
fn identical_render_beats_shifted_render() {
    let photo = textured(1, 0);
    let qn = flat_normals([0.0, 0.0, -1.0]);
    let q = QueryView { width: W, height: H, gray: &photo, normals: Some(&qn), labels: None, keep: None };
    let same = fixture(photo.clone());
    let shifted = fixture(textured(1, 6));
    let a = score_of(&run(&q, &view(&same)), Method::DensePV);
    let b = score_of(&run(&q, &view(&shifted)), Method::DensePV);
    assert!(a.value.unwrap() > 10.0 * b.value.unwrap(), "{a:?} vs {b:?}");
    assert!((a.valid_fraction - 1.0).abs() < 1e-12);
}

#[test]
fn dense_nv_of_identical_normals_is_one() {
    let photo = textured(2, 0);
    let qn = flat_normals([0.6, 0.0, -0.8]);
    let q = QueryView { width: W, height: H, gray: &photo, normals: Some(&qn), labels: None, keep: None };
    let mut f = fixture(photo.clone());
    f.normals = qn.clone();
    let s = run(&q, &view(&f));
    assert!((score_of(&s, Method::DenseNV).value.unwrap() - 1.0).abs() < 1e-6);
    // Perpendicular normals give 0 and DensePNV halves DensePV's similarities.
    f.normals = flat_normals([0.0, 1.0, 0.0]);
    let s2 = run(&q, &view(&f));
    assert!(score_of(&s2, Method::DenseNV).value.unwrap().abs() < 1e-6);
    let pv = score_of(&s, Method::DensePNV).value.unwrap();
    let pv_half = score_of(&s2, Method::DensePNV).value.unwrap();
    assert!((pv_half - pv / 2.0).abs() < 1e-6 * pv, "{pv} {pv_half}");
}

#[test]
fn semantic_mask_removes_exactly_people_and_transient_pixels() {
    let photo = textured(3, 0);
    let table = SuperclassTable::builtin();
    // Left third people, middle third chairs, right third table (stable) and wall.
    let labels: Vec<u16> = (0..W * H)
        .map(|i| match (i % W) * 3 / W {
            0 => PERSON,
            1 => CHAIR,
            _ => {
                if i / W < H / 2 {
                    TABLE
                } else {
                    WALL
                }
            }
        })
        .collect();
    let labels = Grid::from_vec(W, H, 1, labels).unwrap();
    let keep_grid = rp_semantics::verification_mask(&labels, &table, rp_semantics::MaskVariant::C).unwrap();
    let keep: Vec<bool> = keep_grid.data.iter().map(|&k| k == 1).collect();
    let qn = flat_normals([0.0, 0.0, -1.0]);
    let q =
        QueryView { width: W, height: H, gray: &photo, normals: Some(&qn), labels: Some(&labels), keep: Some(&keep) };
    let f = fixture(photo.clone());
    let s = run(&q, &view(&f));
    let kept_px = keep.iter().filter(|&&k| k).count() as f64 / (W * H) as f64;
    assert!((score_of(&s, Method::DenseNVS).valid_fraction - kept_px).abs() < 1e-12);
    assert!((score_of(&s, Method::DenseNV).valid_fraction - 1.0).abs() < 1e-12);
    // On the descriptor grid: exactly the descriptors whose centre is kept.
    let d = rp_dsift::dense_sift(&photo, W, H, &DsiftConfig::default());
    let kept_desc = (0..d.len())
        .filter(|&k| {
            let (x, y) = d.centre(k);
            keep[y * W + x]
        })
        .count();
    let expect = kept_desc as f64 / d.len() as f64;
    assert!((score_of(&s, Method::DensePVS).valid_fraction - expect).abs() < 1e-12);
    assert!(expect > 0.2 && expect < 0.5, "{expect}");
}

#[test]
fn psc_prefers_the_right_room() {
    let photo = textured(4, 0);
    let q_labels: Vec<u16> = (0..W * H).map(|i| if (i % W) < W / 2 { WALL } else { TABLE }).collect();
    let q_labels = Grid::from_vec(W, H, 1, q_labels).unwrap();
    let q = QueryView { width: W, height: H, gray: &photo, normals: None, labels: Some(&q_labels), keep: None };
    let mut right = fixture(photo.clone());
    right.labels = q_labels.clone();
    // Another room: furniture where this room has wall, and a wall where it has a table.
    let mut wrong = fixture(photo.clone());
    wrong.labels =
        Grid::from_vec(W, H, 1, (0..W * H).map(|i| if (i % W) < W / 3 { WALL } else { CHAIR }).collect()).unwrap();
    let sr = score_of(&run(&q, &view(&right)), Method::PSC).value.unwrap();
    let sw = score_of(&run(&q, &view(&wrong)), Method::PSC).value.unwrap();
    assert!((sr - 1.0).abs() < 1e-12 && sw < 0.75, "{sr} {sw}");
}

#[test]
fn holes_and_missing_inputs() {
    let photo = textured(5, 0);
    let q = QueryView { width: W, height: H, gray: &photo, normals: None, labels: None, keep: None };
    let mut f = fixture(photo.clone());
    f.valid = vec![false; W * H];
    let s = run(&q, &view(&f));
    assert!(s.iter().all(|s| s.value.is_none()), "{s:?}");
    let short = vec![0.0f32; 10];
    let bad = RenderView { gray: &short, ..view(&f) };
    let e = score_candidate(
        &q,
        &bad,
        None,
        &DsiftConfig::default(),
        &ScoreConfig::default(),
        &SuperclassTable::builtin(),
        PscLevel::Class,
    )
    .unwrap_err();
    assert!(e.to_string().contains("render grey image has 10 values"), "{e}");
}

/// Issue 13, item 2: without predicted normals DenseNV and DensePNV (and +S) give no score —
/// DensePNV is not DensePV's similarities scaled by the weight for missing normals.
#[test]
fn without_query_normals_the_normal_methods_have_no_score() {
    let photo = textured(7, 0);
    let labels = Grid::filled(W, H, 1, WALL);
    let keep = vec![true; W * H];
    let q = QueryView { width: W, height: H, gray: &photo, normals: None, labels: Some(&labels), keep: Some(&keep) };
    let f = fixture(textured(7, 2));
    let s = run(&q, &view(&f));
    for m in [Method::DenseNV, Method::DenseNVS, Method::DensePNV, Method::DensePNVS] {
        assert_eq!(score_of(&s, m).value, None, "{m:?}: {s:?}");
    }
    for m in [Method::DensePV, Method::DensePVS, Method::PSC] {
        assert!(score_of(&s, m).value.is_some(), "{m:?}: {s:?}");
    }
    // With normals DensePNV is defined again.
    let qn = flat_normals([0.0, 0.0, -1.0]);
    let s = run(&QueryView { normals: Some(&qn), ..q }, &view(&f));
    assert!(score_of(&s, Method::DensePNV).value.is_some(), "{s:?}");
}

/// Issue 13, item 3: the tie-break statistic is off by default, on request every median method
/// gets one (never PSC), and it does not change the scores.
#[test]
fn tie_break_statistic_only_when_asked_for() {
    let photo = textured(8, 0);
    let qn = flat_normals([0.0, 0.0, -1.0]);
    let labels = Grid::filled(W, H, 1, WALL);
    let keep = vec![true; W * H];
    let q =
        QueryView { width: W, height: H, gray: &photo, normals: Some(&qn), labels: Some(&labels), keep: Some(&keep) };
    let f = fixture(textured(8, 3));
    let off = run(&q, &view(&f));
    assert!(off.iter().all(|s| s.tie_break.is_none()), "{off:?}");
    let cfg = ScoreConfig { tie_break: TieBreak::BetterHalfMean, ..ScoreConfig::default() };
    let on = score_candidate(
        &q,
        &view(&f),
        None,
        &DsiftConfig::default(),
        &cfg,
        &SuperclassTable::builtin(),
        PscLevel::Superclass,
    )
    .unwrap()
    .0;
    for (a, b) in off.iter().zip(&on) {
        assert_eq!(a.value.map(f64::to_bits), b.value.map(f64::to_bits), "{a:?} vs {b:?}");
        assert_eq!(b.tie_break.is_some(), b.method != Method::PSC, "{b:?}");
    }
    // DensePV: 1 / the mean of the smaller half of the distances is at least 1 / their median.
    let pv = score_of(&on, Method::DensePV);
    assert!(pv.tie_break.unwrap() >= pv.value.unwrap(), "{pv:?}");
}

#[test]
fn gray_matches_matlab_rgb2gray() {
    let rgb = Grid::from_vec(3, 1, 3, vec![255, 255, 255, 10, 200, 30, 1, 2, 3]).unwrap();
    let g = rgb_to_gray(&rgb);
    assert_eq!(g[0], 255.0);
    // 0.298936021293775 * 10 + 0.587043074451121 * 200 + 0.114020904255103 * 30 = 123.80
    assert_eq!(g[1], 124.0);
    // 0.2989 + 1.1741 + 0.3421 = 1.815
    assert_eq!(g[2], 2.0);
}

#[test]
fn image_normalization_is_inlocs() {
    // Mask pixels 2, 4, 6, 8: mean 5, centred -3 -1 1 3, N - 1 std = sqrt(20 / 3).
    let img = [2.0f32, 100.0, 4.0, 6.0, -7.0, 8.0];
    let mask = [true, false, true, true, false, true];
    let z = image_normalization(&img, &mask).unwrap();
    let std = (20.0f64 / 3.0).sqrt();
    let want = [-3.0 / std, 0.0, -1.0 / std, 1.0 / std, 0.0, 3.0 / std].map(|v| v as f32);
    assert_eq!(z, want);
    // Undefined: no pixel, one pixel, a constant region.
    assert_eq!(image_normalization(&img, &[false; 6]), None);
    assert_eq!(image_normalization(&img, &[false, true, false, false, false, false]), None);
    assert_eq!(image_normalization(&[3.0, 3.0, 9.0], &[true, true, false]), None);
    assert_eq!(image_normalization(&[f32::NAN, 3.0, 9.0], &[true, true, true]), None);
}

/// The appearance methods of a score list.
fn appearance(s: &[Score]) -> Vec<Option<f64>> {
    [Method::DensePV, Method::DensePVS, Method::DensePNV, Method::DensePNVS]
        .iter()
        .map(|&m| score_of(s, m).value)
        .collect()
}

#[test]
fn degenerate_inputs_give_no_score_never_nan() {
    let photo = textured(6, 0);
    let labels = Grid::filled(W, H, 1, WALL);
    let keep = vec![true; W * H];
    let qn = flat_normals([0.0, 0.0, -1.0]);
    let q =
        QueryView { width: W, height: H, gray: &photo, normals: Some(&qn), labels: Some(&labels), keep: Some(&keep) };
    let check = |q: &QueryView<'_>, f: &Fixture, what: &str| {
        let s = run(q, &view(f));
        assert!(appearance(&s).iter().all(Option::is_none), "{what}: {s:?}");
        assert!(s.iter().all(|s| s.value.is_none_or(f64::is_finite) && s.valid_fraction.is_finite()), "{what}: {s:?}");
        s
    };
    // A constant render (std 0 over its mask).
    let flat = fixture(vec![0.5; W * H]);
    let s = check(&q, &flat, "constant render");
    // The other methods still score: normals and labels do not depend on grey values.
    assert!(score_of(&s, Method::DenseNV).value.is_some() && score_of(&s, Method::PSC).value.is_some());
    // A constant photo.
    let const_photo = vec![0.25f32; W * H];
    let cq = QueryView { gray: &const_photo, ..q };
    check(&cq, &fixture(photo.clone()), "constant photo");
    // An empty render.
    let mut empty = fixture(photo.clone());
    empty.valid = vec![false; W * H];
    let s = check(&q, &empty, "empty render");
    assert!(s.iter().all(|s| s.value.is_none()), "{s:?}");
    // A single valid pixel (no N - 1 standard deviation).
    let mut one = fixture(photo.clone());
    one.valid = vec![false; W * H];
    one.valid[H / 2 * W + W / 2] = true;
    check(&q, &one, "one valid pixel");
    // Valid pixels, but none at a descriptor centre (centres at 12 + 4k: odd columns only).
    let mut off = fixture(photo.clone());
    off.valid = (0..W * H).map(|i| (i % W) % 2 == 1).collect();
    let s = check(&q, &off, "no descriptor centre");
    assert_eq!(score_of(&s, Method::DensePV).valid_fraction, 0.0);
    // The per-query approximation with a constant photo has no descriptors to share.
    assert!(query_descriptors_once(&cq, &DsiftConfig::default()).unwrap().is_none());
}

#[test]
fn one_evaluated_frame_is_enough_by_default() {
    // InLoc scores any candidate with at least one evaluated frame.
    let photo = textured(7, 0);
    let q = QueryView { width: W, height: H, gray: &photo, normals: None, labels: None, keep: None };
    let mut f = fixture(textured(7, 3));
    // A 3 x 3 valid patch around the descriptor centre (12, 12) and nothing else.
    f.valid = (0..W * H).map(|i| (11..=13).contains(&(i % W)) && (11..=13).contains(&(i / W))).collect();
    let s = run(&q, &view(&f));
    let pv = score_of(&s, Method::DensePV);
    assert!(pv.value.is_some_and(|v| v.is_finite() && v > 0.0), "{pv:?}");
    let d = rp_dsift::dense_sift(&photo, W, H, &DsiftConfig::default());
    assert_eq!(pv.valid_fraction, 1.0 / d.len() as f64);
}

#[test]
fn the_photo_outside_the_render_mask_does_not_matter() {
    // InLoc zeroes the photo outside the render's mask, so what the photo shows there cannot
    // change any appearance score.
    let photo = textured(8, 0);
    let mut other = photo.clone();
    let mut f = fixture(textured(8, 2));
    f.valid = (0..W * H).map(|i| i % W < W / 2).collect();
    for (i, v) in other.iter_mut().enumerate() {
        if i % W >= W / 2 {
            *v = 1.0 - *v * 0.3;
        }
    }
    let qa = QueryView { width: W, height: H, gray: &photo, normals: None, labels: None, keep: None };
    let qb = QueryView { gray: &other, ..qa };
    let (a, b) = (run(&qa, &view(&f)), run(&qb, &view(&f)));
    assert!(score_of(&a, Method::DensePV).value.is_some());
    assert_eq!(appearance(&a), appearance(&b));
}

/// Bitwise equality of two score lists and their maps.
fn assert_same_bits(a: &(Vec<Score>, Option<SimilarityMaps>), b: &(Vec<Score>, Option<SimilarityMaps>), what: &str) {
    assert_eq!(a.0.len(), b.0.len(), "{what}");
    for (x, y) in a.0.iter().zip(&b.0) {
        assert_eq!(x.method, y.method, "{what}");
        assert_eq!(x.value.map(f64::to_bits), y.value.map(f64::to_bits), "{what}: {x:?} vs {y:?}");
        assert_eq!(x.valid_fraction.to_bits(), y.valid_fraction.to_bits(), "{what}: {x:?} vs {y:?}");
        assert_eq!(x.tie_break.map(f64::to_bits), y.tie_break.map(f64::to_bits), "{what}: {x:?} vs {y:?}");
    }
    match (&a.1, &b.1) {
        (None, None) => {}
        (Some(p), Some(q)) => {
            assert_eq!(p.grid, q.grid, "{what}: descriptor grids differ");
            for (g, h) in [(&p.descriptor, &q.descriptor), (&p.cosine, &q.cosine), (&p.normal, &q.normal)] {
                assert_eq!((g.width, g.height, g.channels), (h.width, h.height, h.channels), "{what}");
                assert!(g.data.iter().zip(&h.data).all(|(x, y)| x.to_bits() == y.to_bits()), "{what}: maps differ");
            }
        }
        _ => panic!("{what}: maps kept by one implementation only"),
    }
}

/// A random scene of an odd size (neither the pixel nor the descriptor count a multiple of 8):
/// photo, render (shifted photo + noise, with holes), normals with missing, zero and huge
/// vectors, labels with unlabelled and unknown ids, a semantic mask.
struct RandomScene {
    w: usize,
    h: usize,
    photo: Vec<f32>,
    render: Vec<f32>,
    valid: Vec<bool>,
    qn: Grid<f32>,
    rn: Grid<f32>,
    ql: Grid<u16>,
    rl: Grid<u16>,
    keep: Vec<bool>,
}

fn random_scene(seed: u64, w: usize, h: usize) -> RandomScene {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let n = w * h;
    let base: Vec<f32> = (0..(w + 8) * h).map(|_| rng.random::<f32>()).collect();
    let smooth = |x: usize, y: usize| (0..4).map(|d| base[y * (w + 8) + x + d]).sum::<f32>() / 4.0;
    let photo: Vec<f32> = (0..n).map(|i| smooth(i % w, i / w)).collect();
    let render: Vec<f32> =
        (0..n).map(|i| (smooth(i % w + 2, i / w) + 0.05 * rng.random::<f32>()).clamp(0.0, 1.0)).collect();
    // Holes: a few rectangles and scattered pixels.
    let mut valid = vec![true; n];
    for _ in 0..4 {
        let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
        let (dx, dy) = (rng.random_range(1..w / 3), rng.random_range(1..h / 3));
        for y in y0..(y0 + dy).min(h) {
            for x in x0..(x0 + dx).min(w) {
                valid[y * w + x] = false;
            }
        }
    }
    for v in valid.iter_mut() {
        if rng.random::<f32>() < 0.05 {
            *v = false;
        }
    }
    let normal = |rng: &mut rand_chacha::ChaCha8Rng| -> [f32; 3] {
        match rng.random_range(0..40) {
            0 => [0.0, 0.0, 0.0],
            1 => [f32::NAN, 0.0, 1.0],
            2 => [3e19, 3e19, -3e19],
            3 => [1e-7, 0.0, 0.0],
            _ => {
                let v = [rng.random::<f32>() - 0.5, rng.random::<f32>() - 0.5, -rng.random::<f32>()];
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                [v[0] / l, v[1] / l, v[2] / l]
            }
        }
    };
    let qn: Vec<f32> = (0..n).flat_map(|_| normal(&mut rng)).collect();
    let rn: Vec<f32> = (0..n).flat_map(|_| normal(&mut rng)).collect();
    let label = |rng: &mut rand_chacha::ChaCha8Rng| [0, WALL, WALL, TABLE, CHAIR, PERSON, 200][rng.random_range(0..7)];
    let ql: Vec<u16> = (0..n).map(|_| label(&mut rng)).collect();
    let rl: Vec<u16> = (0..n).map(|_| label(&mut rng)).collect();
    let keep: Vec<bool> = (0..n).map(|i| !((i % w) < w / 4 && (i / w) > h / 3) && ql[i] != PERSON).collect();
    RandomScene {
        w,
        h,
        photo,
        render,
        valid,
        qn: Grid::from_vec(w, h, 3, qn).unwrap(),
        rn: Grid::from_vec(w, h, 3, rn).unwrap(),
        ql: Grid::from_vec(w, h, 1, ql).unwrap(),
        rl: Grid::from_vec(w, h, 1, rl).unwrap(),
        keep,
    }
}

#[test]
fn optimised_scores_are_bit_identical_to_the_reference_implementation() {
    use crate::reference::{query_descriptors_once_reference, score_candidate_reference};
    let table = SuperclassTable::builtin();
    let dsift = DsiftConfig::default();
    for (seed, (w, h)) in [(1u64, (101usize, 77usize)), (2, (96, 72)), (3, (57, 131))] {
        let mut sc = random_scene(seed, w, h);
        if seed == 3 {
            // Every pixel valid and kept: the +S lists equal the full ones.
            sc.valid.fill(true);
            sc.keep.fill(true);
        }
        let rv = RenderView { gray: &sc.render, valid: &sc.valid, normals: &sc.rn, labels: &sc.rl };
        for variant in 0..8 {
            let mut q = QueryView {
                width: sc.w,
                height: sc.h,
                gray: &sc.photo,
                normals: Some(&sc.qn),
                labels: Some(&sc.ql),
                keep: Some(&sc.keep),
            };
            let mut cfg = ScoreConfig { keep_maps: true, ..ScoreConfig::default() };
            let mut level = PscLevel::Superclass;
            match variant {
                1 => {
                    cfg.min_valid = 0;
                    level = PscLevel::Class;
                }
                2 => cfg.query_descriptors = QueryDescriptors::PerQuery,
                3 => {
                    q.normals = None;
                    q.keep = None;
                    cfg.keep_maps = false;
                }
                4 => {
                    q.labels = None;
                    cfg.min_valid = 3000;
                }
                5 => {
                    cfg.min_descriptor_distance = 0.3;
                    cfg.pnv_weight_without_normals = 0.25;
                }
                6 => cfg.tie_break = TieBreak::BetterHalfMean,
                7 => {
                    cfg.tie_break = TieBreak::BetterHalfMean;
                    cfg.query_descriptors = QueryDescriptors::PerQuery;
                    q.normals = None;
                }
                _ => {}
            }
            let once = query_descriptors_once(&q, &dsift).unwrap().unwrap();
            let once_ref = query_descriptors_once_reference(&q, &dsift).unwrap().unwrap();
            for with_once in [false, true] {
                let what = format!("seed {seed}, variant {variant}, once {with_once}");
                let got = score_candidate(&q, &rv, with_once.then_some(&once), &dsift, &cfg, &table, level).unwrap();
                let want =
                    score_candidate_reference(&q, &rv, with_once.then_some(&once_ref), &dsift, &cfg, &table, level)
                        .unwrap();
                assert_same_bits(&got, &want, &what);
                if variant == 0 {
                    assert!(got.0.iter().all(|s| s.value.is_some()), "{what}: {:?}", got.0);
                }
            }
        }
        // No valid pixel at all.
        let none = vec![false; sc.w * sc.h];
        let rv = RenderView { valid: &none, ..rv };
        let q = QueryView {
            width: sc.w,
            height: sc.h,
            gray: &sc.photo,
            normals: Some(&sc.qn),
            labels: Some(&sc.ql),
            keep: Some(&sc.keep),
        };
        let cfg = ScoreConfig { keep_maps: true, ..ScoreConfig::default() };
        let got = score_candidate(&q, &rv, None, &dsift, &cfg, &table, PscLevel::Superclass).unwrap();
        let want = score_candidate_reference(&q, &rv, None, &dsift, &cfg, &table, PscLevel::Superclass).unwrap();
        assert_same_bits(&got, &want, &format!("seed {seed}, no valid pixel"));
    }
}

#[test]
fn gray_lookup_equals_the_formula_for_every_colour() {
    let [wr, wg, wb] = RGB2GRAY_WEIGHTS;
    let formula = |r: u8, g: u8, b: u8| (wr * r as f64 + wg * g as f64 + wb * b as f64).round() as f32;
    for r in 0..=255u8 {
        let data: Vec<u8> = (0..=255u8).flat_map(|g| (0..=255u8).flat_map(move |b| [r, g, b])).collect();
        let gray = rgb_to_gray(&Grid::from_vec(256, 256, 3, data.clone()).unwrap());
        for (p, &v) in data.chunks_exact(3).zip(&gray) {
            assert_eq!(v.to_bits(), formula(p[0], p[1], p[2]).to_bits(), "{p:?}");
        }
    }
}
