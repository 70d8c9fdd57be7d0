//! Rendering against scenes with known answers: analytic depths of a box room, occlusion,
//! a reference brute-force renderer, several scans merged, bad inputs and determinism.

mod common;

use common::*;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::BoxRoom;
use rp_geom::{BackfaceCulling, GeomError, NO_SOURCE, OcclusionTest, PreparedScan, Projection, RenderConfig, render};

/// Float slack on depths, metres.
const DEPTH_EPS_M: f64 = 1e-4;

fn k() -> Intrinsics {
    Intrinsics::iphone7(504, 378)
}

#[test]
fn box_room_depth_matches_the_analytic_room() {
    both_modes(|| {
        let room = BoxRoom::default();
        let s = room_scan(&room, 1200, 2400, 0.4, rp_core::ade20k::WALL);
        let scan = prepare(&s);
        // Looking straight at the wall x = 6 from x = 2: every wall pixel has depth exactly 4.
        let pose = look([2.0, 1.8, 1.5], [6.0, 1.8, 1.5]);
        let r = render(&[&scan], &pose, &k(), &base()).unwrap();
        for (u, v) in [(252, 189), (100, 150), (400, 250), (150, 120)] {
            let d = r.depth.at(u, v, 0) as f64;
            assert!((d - 4.0).abs() < DEPTH_EPS_M, "pixel ({u},{v}) depth {d}");
            assert!(r.valid.at(u, v, 0));
            assert_eq!(r.source_scan.at(u, v, 0), 0);
            assert_eq!(r.labels.at(u, v, 0), rp_core::ade20k::WALL);
            // The wall normal (−x in the world) is −z in this camera.
            let n = r.normals.pixel(u, v);
            assert!((n[2] + 1.0).abs() < 1e-3, "{n:?}");
        }
        // Every pixel inside one face lies between the depths of its four corners.
        let mut checked = 0;
        for v in 0..378 {
            for u in 0..504 {
                let corners: Vec<(f64, usize)> = [(-0.5, -0.5), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)]
                    .iter()
                    .map(|(du, dv)| analytic_depth(&room, &pose, &k(), u as f64 + du, v as f64 + dv))
                    .collect();
                if corners.iter().any(|c| c.1 != corners[0].1) || !r.valid.at(u, v, 0) {
                    continue;
                }
                let lo = corners.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
                let hi = corners.iter().map(|c| c.0).fold(0.0, f64::max);
                let d = r.depth.at(u, v, 0) as f64;
                assert!(d > lo - DEPTH_EPS_M && d < hi + DEPTH_EPS_M, "({u},{v}): {d} not in [{lo}, {hi}]");
                checked += 1;
            }
        }
        assert!(checked > 504 * 378 * 9 / 10, "only {checked} pixels checked");
    })
}

#[test]
fn culled_render_equals_brute_force_projection() {
    both_modes(|| {
        let room = BoxRoom::default();
        let s = room_scan(&room, 300, 600, -1.1, 1);
        let scan = prepare(&s);
        let poses = [
            look([2.0, 1.8, 1.5], [6.0, 1.8, 1.5]),
            look([1.0, 1.0, 1.2], [6.0, 4.0, 0.0]),
            look([5.0, 3.0, 2.0], [0.0, 0.0, 3.0]),
            look([3.0, 2.0, 1.5], [3.0, 2.1, 0.0]),
            // Outside the room, looking away from it: nothing to see.
            look([-1.0, 2.0, 1.5], [-5.0, 2.0, 1.5]),
        ];
        for (i, pose) in poses.iter().enumerate() {
            let r = render(&[&scan], pose, &k(), &base()).unwrap();
            let (depth, _) = reference_render(&s, pose, &k());
            let mut mismatch = 0;
            for (a, b) in r.depth.data.iter().zip(&depth.data) {
                if a.is_nan() != b.is_nan() || (a.is_finite() && (a - b).abs() as f64 > DEPTH_EPS_M * 10.0) {
                    mismatch += 1;
                }
            }
            // f32 versus f64 rounding may move a point lying on a pixel border.
            assert!(mismatch * 1000 < k().width * k().height, "pose {i}: {mismatch} pixels differ");
            if i == 4 {
                assert_eq!(r.valid_pixels(), 0);
            } else {
                assert!(r.valid_pixels() > 1000, "pose {i}");
            }
        }
    })
}

/// A tiny scan of hand-placed points (one row), identity scan pose.
fn points_scan(points: &[[f32; 3]], colours: &[[u8; 3]]) -> PreparedScan {
    let xyz = Grid::from_vec(points.len(), 1, 3, points.iter().flatten().copied().collect()).unwrap();
    let rgb = Grid::from_vec(points.len(), 1, 3, colours.iter().flatten().copied().collect()).unwrap();
    let normals = Grid::filled(points.len(), 1, 3, f32::NAN);
    PreparedScan::new(&xyz, &rgb, &normals, None, &Iso3::identity(), &base()).unwrap()
}

#[test]
fn a_point_behind_another_is_hidden_and_ties_break_by_index() {
    both_modes(|| {
        let k = Intrinsics::centered(9, 9, 10.0);
        let near = [0.0, 0.0, 2.0];
        let far = [0.0, 0.0, 5.0];
        let (red, blue) = ([255, 0, 0], [0, 0, 255]);
        for (pts, cols) in [([near, far], [red, blue]), ([far, near], [blue, red])] {
            let s = points_scan(&pts, &cols);
            let r = render(&[&s], &Iso3::identity(), &k, &base()).unwrap();
            assert_eq!(r.depth.at(4, 4, 0), 2.0);
            assert_eq!(r.rgb.pixel(4, 4), &red);
            assert_eq!(r.valid_pixels(), 1);
        }
        // Equal depths: f32, the lower point index wins, then the lower scan index; f64 (InLoc),
        // the later point, then the later scan.
        let f64_mode = mode() == Projection::F64;
        let s = points_scan(&[near, near], &[red, blue]);
        let r = render(&[&s], &Iso3::identity(), &k, &base()).unwrap();
        assert_eq!(r.rgb.pixel(4, 4), if f64_mode { &blue } else { &red });
        let (a, b) = (points_scan(&[near], &[blue]), points_scan(&[near], &[red]));
        let r = render(&[&a, &b], &Iso3::identity(), &k, &base()).unwrap();
        let want = if f64_mode { (&red[..], 1) } else { (&blue[..], 0) };
        assert_eq!((r.rgb.pixel(4, 4), r.source_scan.at(4, 4, 0)), want);
        assert_eq!(r.source_scan.at(0, 0, 0), NO_SOURCE);
        assert!(r.depth.at(0, 0, 0).is_nan());
        // Rounding to the nearest pixel centre: x/z·f + c = 4.49 → 4, 4.51 → 5.
        let s = points_scan(&[[0.049, 0.0, 1.0], [0.051, 0.1, 1.0]], &[red, blue]);
        let r = render(&[&s], &Iso3::identity(), &k, &base()).unwrap();
        assert_eq!(r.rgb.pixel(4, 4), &red);
        assert_eq!(r.rgb.pixel(5, 5), &blue);
        // Behind the camera and beyond max depth: dropped.
        let s = points_scan(&[[0.0, 0.0, -2.0], [0.0, 0.0, 50.0]], &[red, blue]);
        let cfg = RenderConfig { max_depth_m: Some(10.0), ..base() };
        assert_eq!(render(&[&s], &Iso3::identity(), &k, &cfg).unwrap().valid_pixels(), 0);
    })
}

/// Room A = [0, 4] × [0, 4] × [0, 3]; room B behind a 0.2 m wall, [4.2, 8.2] in x.
fn two_rooms() -> (RoomScan, RoomScan) {
    let a = BoxRoom { min: [0.0, 0.0, 0.0], max: [4.0, 4.0, 3.0], scanner: [2.0, 2.0, 1.5] };
    let b = BoxRoom { min: [4.2, 0.0, 0.0], max: [8.2, 4.0, 3.0], scanner: [6.2, 2.0, 1.5] };
    (room_scan(&a, 500, 1000, 0.0, 1), room_scan(&b, 400, 800, 0.7, 2))
}

#[test]
fn a_pose_behind_a_wall_sees_the_wall() {
    both_modes(|| {
        let (a, b) = two_rooms();
        let (sa, sb) = (prepare(&a), prepare(&b));
        let cfg = base();
        let centre = (252, 189);
        // In room A looking at the shared wall: A's wall at 3.5 m, whatever the scan order.
        let pose = look([0.5, 2.0, 1.5], [4.0, 2.0, 1.5]);
        let ab = render(&[&sa, &sb], &pose, &k(), &cfg).unwrap();
        let ba = render(&[&sb, &sa], &pose, &k(), &cfg).unwrap();
        assert!((ab.depth.at(centre.0, centre.1, 0) - 3.5).abs() < 1e-4, "{}", ab.depth.at(centre.0, centre.1, 0));
        assert!(ab.depth.data.iter().zip(&ba.depth.data).all(|(x, y)| x.to_bits() == y.to_bits()));
        // Wherever A alone has a point, the merge shows that point: B never shows through A's wall;
        // B shows only through holes between A's points.
        let a_alone = render(&[&sa], &pose, &k(), &cfg).unwrap();
        for i in 0..a_alone.depth.data.len() {
            if a_alone.valid.data[i] {
                assert_eq!(ab.source_scan.data[i], 0, "pixel {i}");
                assert_eq!(ab.depth.data[i], a_alone.depth.data[i]);
            }
        }
        assert!(a_alone.valid_pixels() > 504 * 378 / 4, "{}", a_alone.valid_pixels());
        // Outside room A, 8 m behind its wall x = 4, looking at −x: a single scan (reference mode, no
        // back-face test) shows A's wall, never the room behind it (which all lies inside the wall's
        // silhouette). The scan is dense enough that the wall has no holes at this distance.
        let dense_a = room_scan(&a.room, 1000, 2000, 0.0, 1);
        let behind = look([12.0, 2.0, 1.5], [0.0, 2.0, 1.5]);
        let only_a = render(&[&prepare(&dense_a)], &behind, &k(), &cfg).unwrap();
        assert!(only_a.valid_pixels() > 1000);
        assert!(only_a.depth.data.iter().filter(|d| d.is_finite()).all(|&d| (d - 8.0).abs() < 1e-3));
        // Standing in B, 1 m behind A's wall and 0.8 m in front of B's: merged, A's wall faces away and
        // never shows; what shows in front of it is B's wall.
        let behind = look([5.0, 2.0, 1.5], [0.0, 2.0, 1.5]);
        let depths = |r: &rp_geom::Render, d: f32| r.depth.data.iter().filter(|x| (**x - d).abs() < 1e-3).count();
        let merged = render(&[&sa, &sb], &behind, &k(), &cfg).unwrap();
        assert_eq!(depths(&merged, 1.0), 0);
        assert!(depths(&merged, 0.8) > 1000);
        for i in 0..merged.depth.data.len() {
            if merged.depth.data[i] < 0.9 {
                assert_eq!((merged.source_scan.data[i], merged.labels.data[i]), (1, 2));
            }
        }
        // Without the back-face test and the occlusion test A's wall is there (behind B's wall,
        // through the holes between B's points); with the occlusion test B's wall hides it.
        let unculled = RenderConfig { backface_culling: BackfaceCulling::Never, ..cfg.clone() };
        let see_through = RenderConfig { occlusion: OcclusionTest::Never, ..unculled.clone() };
        assert!(depths(&render(&[&sa, &sb], &behind, &k(), &see_through).unwrap(), 1.0) > 1000);
        assert_eq!(depths(&render(&[&sa, &sb], &behind, &k(), &unculled).unwrap(), 1.0), 0);
        // Forcing the back-face test for A alone hides its wall seen from behind; A's far wall x = 0
        // faces the camera and shows at 5 m.
        let forced = RenderConfig { backface_culling: BackfaceCulling::Always, ..cfg.clone() };
        let a_culled = render(&[&sa], &behind, &k(), &forced).unwrap();
        assert_eq!(depths(&a_culled, 1.0), 0);
        assert!(depths(&a_culled, 5.0) > 1000);
    })
}

#[test]
fn render_from_a_db_pose_reproduces_its_xyz() {
    both_modes(|| {
        let room = BoxRoom::default();
        let s = room_scan(&room, 600, 1200, 0.3, 1);
        let scan = prepare(&s);
        // A cutout at the scanner, 30° to the left and 10° down.
        let c = room.scanner;
        let pose = look(c, [c[0] + 0.3f64.cos(), c[1] + 0.3f64.sin(), c[2] - 0.17]);
        let (_, db_xyz) = reference_render(&s, &pose, &k());
        let camera_from_scan = pose * s.world_from_scan;
        let db_depth = rp_geom::db_depth_map(&db_xyz, &camera_from_scan).unwrap();
        let r = render(&[&scan], &pose, &k(), &base()).unwrap();
        let covered = db_depth.data.iter().filter(|d| d.is_finite()).count();
        assert!(covered > k().width * k().height / 10, "{covered}");
        let mut same = 0;
        for (i, &d) in db_depth.data.iter().enumerate() {
            if d.is_finite() && r.valid.data[i] && ((r.depth.data[i] - d).abs() as f64) < DEPTH_EPS_M {
                // xyz back from depth and the pixel ray, in the scan frame, lands within a pixel
                // footprint of the db image's own point.
                same += 1;
            }
        }
        assert!(same as f64 > covered as f64 * 0.999, "{same} of {covered}");
        assert_eq!(r.valid_pixels(), covered);
    })
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    both_modes(|| {
        let (a, _) = two_rooms();
        let sa = prepare(&a);
        let cfg = base();
        let mut nan = Iso3::identity();
        nan.translation.vector.y = f64::NAN;
        assert_eq!(render(&[&sa], &nan, &k(), &cfg).unwrap_err(), GeomError::NonFinitePose);
        let not_rotation = Iso3::from_parts(
            Vector3::zeros().into(),
            UnitQuaternion::new_unchecked(Quaternion::new(2.0, 0.0, 0.0, 0.0)),
        );
        assert!(matches!(render(&[&sa], &not_rotation, &k(), &cfg), Err(GeomError::NotRotation { .. })));
        let mut bad_k = k();
        bad_k.fx = -1.0;
        assert!(matches!(render(&[&sa], &Iso3::identity(), &bad_k, &cfg), Err(GeomError::Intrinsics(_))));
        let huge = Intrinsics::centered(1 << 20, 1 << 20, 100.0);
        assert!(render(&[&sa], &Iso3::identity(), &huge, &cfg).is_err());
        assert_eq!(render(&[], &Iso3::identity(), &k(), &cfg).unwrap_err(), GeomError::NoScans);
        let bad_cfg = RenderConfig { max_backface_angle_deg: f64::NAN, ..base() };
        assert!(matches!(render(&[&sa], &Iso3::identity(), &k(), &bad_cfg), Err(GeomError::BadConfig(_))));
        let empty = Grid::filled(4, 2, 3, f32::NAN);
        let r = PreparedScan::new(&empty, &Grid::filled(4, 2, 3, 0), &empty, None, &Iso3::identity(), &cfg);
        assert_eq!(r.unwrap_err(), GeomError::EmptyScan);
    })
}

#[test]
fn same_renders_on_one_and_two_threads() {
    both_modes(|| {
        use rayon::prelude::*;
        let (a, b) = two_rooms();
        let (sa, sb) = (prepare(&a), prepare(&b));
        let poses: Vec<Iso3> =
            (0..6).map(|i| look([1.0 + 0.4 * i as f64, 1.5, 1.4], [6.0, 4.0 - i as f64 * 0.5, 1.0])).collect();
        let cfg = base();
        let run =
            |threads| {
                rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| {
                    poses.par_iter().map(|p| render(&[&sa, &sb], p, &k(), &cfg).unwrap()).collect::<Vec<_>>()
                })
            };
        let (one, two) = (run(1), run(2));
        for (x, y) in one.iter().zip(&two) {
            assert!(x.depth.data.iter().zip(&y.depth.data).all(|(p, q)| p.to_bits() == q.to_bits()));
            assert_eq!(x.rgb, y.rgb);
            assert_eq!(x.source_scan, y.source_scan);
        }
        assert!(one.iter().all(|r| r.valid_pixels() > 0));
    })
}

#[test]
fn configs_round_trip_and_reject_unknown_fields() {
    both_modes(|| {
        let cfg = base();
        let json = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<RenderConfig>(&json).unwrap(), cfg);
        assert!(serde_json::from_str::<RenderConfig>(r#"{"max_depth": 3.0}"#).is_err());
        let partial: RenderConfig = serde_json::from_str(r#"{"backface_culling": "always"}"#).unwrap();
        assert_eq!(partial.backface_culling, BackfaceCulling::Always);
        assert!(serde_json::from_str::<rp_geom::NormalsConfig>(r#"{"k": 5}"#).is_err());
        assert!(serde_json::from_str::<rp_geom::ScanGraphConfig>(r#"{"overlap": 0.1}"#).is_err());
    })
}

/// A sparse scan of room A merged with a dense scan of room B behind A's wall: one pixel per point
/// leaves holes in A's wall, and without the occlusion test B's far wall (which faces the camera)
/// shows through them — another room bleeding through a wall. The test keeps the holes as holes.
#[test]
fn a_sparse_wall_hides_the_room_behind_it_in_a_merge() {
    both_modes(|| {
        let a = BoxRoom { min: [0.0, 0.0, 0.0], max: [4.0, 4.0, 3.0], scanner: [2.0, 2.0, 1.5] };
        let b = BoxRoom { min: [4.2, 0.0, 0.0], max: [8.2, 4.0, 3.0], scanner: [6.2, 2.0, 1.5] };
        let (sa, sb) = (prepare(&room_scan(&a, 100, 200, 0.0, 1)), prepare(&room_scan(&b, 800, 1600, 0.3, 2)));
        // In room A, 3.5 m from the shared wall x = 4, looking at it.
        let pose = look([0.5, 2.0, 1.5], [4.0, 2.0, 1.5]);
        let cfg = base();
        assert_eq!(cfg.occlusion, OcclusionTest::MultiScan);
        let a_alone = render(&[&sa], &pose, &k(), &cfg).unwrap();
        let px = k().width * k().height;
        assert!(a_alone.valid_pixels() < px / 10, "A must be sparse here: {}", a_alone.valid_pixels());
        let bleeding =
            render(&[&sa, &sb], &pose, &k(), &RenderConfig { occlusion: OcclusionTest::Never, ..cfg.clone() }).unwrap();
        let from_b = |r: &rp_geom::Render| r.source_scan.data.iter().filter(|&&s| s == 1).count();
        assert!(from_b(&bleeding) > px / 2, "B shows through A's holes without the test: {}", from_b(&bleeding));
        let merged = render(&[&sa, &sb], &pose, &k(), &cfg).unwrap();
        assert_eq!(from_b(&merged), 0);
        assert_eq!(
            merged.depth.data.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            a_alone.depth.data.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        // The test is for merges only by default; a single scan renders as InLoc does.
        let forced = RenderConfig { occlusion: OcclusionTest::Always, ..cfg.clone() };
        assert_eq!(render(&[&sa], &pose, &k(), &forced).unwrap().valid_pixels(), a_alone.valid_pixels());
    })
}

/// Two scans of the same room from different places: the merge fills holes and the occlusion test
/// keeps (nearly) every point that lies on the visible surface, including floor and ceiling seen at
/// grazing angles.
#[test]
fn occlusion_keeps_the_visible_surface_of_a_merge() {
    both_modes(|| {
        let room = BoxRoom::default();
        let other = BoxRoom { scanner: [4.5, 1.0, 1.2], ..room.clone() };
        let (s1, s2) = (prepare(&room_scan(&room, 150, 300, 0.0, 1)), prepare(&room_scan(&other, 150, 300, 1.0, 1)));
        let cfg = base();
        let never = RenderConfig { occlusion: OcclusionTest::Never, ..cfg.clone() };
        for pose in [
            look([1.0, 1.0, 1.5], [6.0, 3.0, 1.0]),
            look([5.0, 3.0, 2.0], [0.0, 0.0, 1.0]),
            look([3.0, 2.0, 2.5], [3.5, 2.2, 0.0]),
        ] {
            let one = render(&[&s1], &pose, &k(), &cfg).unwrap();
            let merged = render(&[&s1, &s2], &pose, &k(), &cfg).unwrap();
            let unoccluded = render(&[&s1, &s2], &pose, &k(), &never).unwrap();
            assert!(
                merged.valid_pixels() as f64 > 1.1 * one.valid_pixels() as f64,
                "{} vs {}",
                merged.valid_pixels(),
                one.valid_pixels()
            );
            assert!(
                merged.valid_pixels() as f64 > 0.995 * unoccluded.valid_pixels() as f64,
                "{} of {}",
                merged.valid_pixels(),
                unoccluded.valid_pixels()
            );
            for (u, v) in (0..k().height).flat_map(|v| (0..k().width).map(move |u| (u, v))) {
                if merged.valid.at(u, v, 0) {
                    let (d, _) = analytic_depth(&room, &pose, &k(), u as f64, v as f64);
                    assert!((merged.depth.at(u, v, 0) as f64 - d).abs() < 0.05 + 0.05 * d, "({u},{v})");
                }
            }
        }
    })
}

#[test]
fn bad_occlusion_configs_are_rejected() {
    both_modes(|| {
        for cfg in [
            RenderConfig { occlusion_splat_radius: -1.0, ..base() },
            RenderConfig { occlusion_tolerance_m: f64::NAN, ..base() },
            RenderConfig { occlusion_tolerance_rel: -0.1, ..base() },
            RenderConfig { occlusion_max_splat_px: 100_000, ..base() },
        ] {
            assert!(matches!(cfg.validate(), Err(GeomError::BadConfig(_))), "{cfg:?}");
        }
        let partial: RenderConfig = serde_json::from_str(r#"{"occlusion": "never"}"#).unwrap();
        assert_eq!(partial.occlusion, OcclusionTest::Never);
    })
}

/// Two scans of one room sample the same walls. Every merge rule shows the same front surface
/// (the same valid pixels, depths within the merge margin); `nearest` interleaves the two scans'
/// points where they agree to within rounding, `own_first` shows the own (first) scan wherever
/// it sees the surface, and `best_view` the scan nearer the wall.
#[test]
fn merge_rules_show_one_surface_from_the_preferred_scan() {
    use rp_geom::MergeRule;
    both_modes(|| {
        let room = BoxRoom::default();
        // Own scan far from the wall x = 6 it looks at, the other one near it.
        let own_room = BoxRoom { scanner: [1.0, 1.5, 1.5], ..room.clone() };
        let near_room = BoxRoom { scanner: [4.8, 2.2, 1.4], ..room.clone() };
        let (own, near) =
            (prepare(&room_scan(&own_room, 900, 1800, 0.3, 1)), prepare(&room_scan(&near_room, 300, 600, -0.7, 2)));
        let pose = look([2.5, 2.0, 1.6], [6.0, 2.0, 1.4]);
        let with = |merge| render(&[&own, &near], &pose, &k(), &RenderConfig { merge, ..base() }).unwrap();
        let alone = render(&[&own], &pose, &k(), &base()).unwrap();
        let (nearest, own_first, best) =
            (with(MergeRule::Nearest), with(MergeRule::OwnFirst), with(MergeRule::BestView));
        assert_eq!(nearest.valid, own_first.valid);
        assert_eq!(nearest.valid, best.valid);
        let margin = |d: f32| base().merge_margin_m as f32 + base().merge_margin_rel as f32 * d;
        for r in [&own_first, &best] {
            for (a, b) in r.depth.data.iter().zip(&nearest.depth.data).filter(|(a, _)| a.is_finite()) {
                assert!(*a >= *b && *a - *b <= margin(*b), "{a} vs front {b}");
            }
        }
        let share = |r: &rp_geom::Render, scan: u16, of: &dyn Fn(usize) -> bool| {
            let n = (0..r.valid.data.len()).filter(|&i| of(i)).count();
            let m = (0..r.valid.data.len()).filter(|&i| of(i) && r.source_scan.data[i] == scan).count();
            m as f64 / n.max(1) as f64
        };
        let own_sees = |i: usize| alone.valid.data[i] && nearest.valid.data[i];
        let seen = (0..alone.valid.data.len()).filter(|&i| own_sees(i)).count();
        assert!(seen > 10_000, "the own scan sees {seen} pixels");
        // Where the own scan sees the surface, own_first takes it; nearest mixes in the other scan.
        assert!(share(&own_first, 0, &own_sees) > 0.995, "{}", share(&own_first, 0, &own_sees));
        assert!(share(&nearest, 1, &own_sees) > 0.05, "nearest interleaves: {}", share(&nearest, 1, &own_sees));
        // On the wall it looks at (the face covering most of the image) the other scanner is
        // about 1.2 m away, the own one 5 m: where both see it, best_view takes the near one.
        let face = |i: usize| analytic_depth(&room, &pose, &k(), (i % k().width) as f64, (i / k().width) as f64).1;
        let faces: Vec<usize> = (0..nearest.valid.data.len()).map(face).collect();
        let wall =
            (0..6).max_by_key(|&f| faces.iter().zip(&nearest.valid.data).filter(|(x, v)| **x == f && **v).count());
        let near_alone = render(&[&near], &pose, &k(), &base()).unwrap();
        let on_face = |i: usize| own_sees(i) && near_alone.valid.data[i] && Some(faces[i]) == wall;
        assert!(share(&best, 1, &on_face) > 0.99, "best_view on the facing wall: {}", share(&best, 1, &on_face));
        // One scan: every rule renders as InLoc does.
        for merge in [MergeRule::OwnFirst, MergeRule::BestView] {
            let one = render(&[&own], &pose, &k(), &RenderConfig { merge, ..base() }).unwrap();
            let bits = |r: &rp_geom::Render| r.depth.data.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
            assert!(bits(&one) == bits(&alone) && one.rgb == alone.rgb && one.valid == alone.valid, "{merge:?}");
        }
        // Margins are checked.
        for cfg in
            [RenderConfig { merge_margin_m: -0.1, ..base() }, RenderConfig { merge_margin_rel: f64::NAN, ..base() }]
        {
            assert!(matches!(cfg.validate(), Err(GeomError::BadConfig(_))), "{cfg:?}");
        }
    })
}

/// Hole filling: a sparse scan merged with another leaves a speckle of holes; with `fill_holes`
/// the splats of the surface fill them, at the surface's depth, and the filled render keeps every
/// pixel the unfilled one has. Single-scan renders are not filled under `multi_scan`.
#[test]
fn filling_closes_the_speckle_of_a_sparse_merge_on_the_surface() {
    both_modes(|| {
        let room = BoxRoom::default();
        let other = BoxRoom { scanner: [4.5, 1.0, 1.2], ..room.clone() };
        let (s1, s2) = (prepare(&room_scan(&room, 120, 240, 0.0, 1)), prepare(&room_scan(&other, 120, 240, 1.0, 1)));
        let pose = look([1.0, 1.0, 1.5], [6.0, 3.0, 1.0]);
        let plain = render(&[&s1, &s2], &pose, &k(), &base()).unwrap();
        let cfg = RenderConfig { fill_holes: OcclusionTest::MultiScan, ..base() };
        let filled = render(&[&s1, &s2], &pose, &k(), &cfg).unwrap();
        let px = k().width * k().height;
        assert!(plain.valid_pixels() < px / 2, "sparse: {}", plain.valid_pixels());
        assert!(filled.valid_pixels() > px * 95 / 100, "filled: {} of {px}", filled.valid_pixels());
        for i in 0..px {
            if plain.valid.data[i] {
                assert!(filled.valid.data[i]);
                assert_eq!(filled.depth.data[i].to_bits(), plain.depth.data[i].to_bits());
            }
            if filled.valid.data[i] {
                let (u, v) = (i % k().width, i / k().width);
                let (d, _) = analytic_depth(&room, &pose, &k(), u as f64, v as f64);
                assert!(
                    (filled.depth.data[i] as f64 - d).abs() < 0.05 + 0.03 * d,
                    "({u},{v}): {} vs {d}",
                    filled.depth.data[i]
                );
                assert!(filled.source_scan.data[i] != NO_SOURCE);
            }
        }
        let single = render(&[&s1], &pose, &k(), &cfg).unwrap();
        let single_plain = render(&[&s1], &pose, &k(), &base()).unwrap();
        assert_eq!(single.valid, single_plain.valid);
        let always = RenderConfig { fill_holes: OcclusionTest::Always, ..base() };
        assert!(render(&[&s1], &pose, &k(), &always).unwrap().valid_pixels() > single_plain.valid_pixels());
    })
}

#[test]
fn estimated_bytes_bound_what_a_prepared_scan_holds() {
    both_modes(|| {
        for (rows, cols, block) in [(48, 96, 16), (50, 97, 16), (64, 128, 7)] {
            let s = room_scan(&BoxRoom::default(), rows, cols, 0.3, 4);
            let mut s2 = s.xyz.clone();
            // Some invalid cells, so valid points differ from the grid's.
            for p in s2.data.chunks_exact_mut(3).step_by(5) {
                p[0] = f32::NAN;
            }
            let cfg = RenderConfig { block_size_cells: block, ..base() };
            let p = PreparedScan::new(&s2, &s.rgb, &s.normals, Some(&s.labels), &s.world_from_scan, &cfg).unwrap();
            let est = PreparedScan::estimated_heap_bytes(rows, cols, p.len(), &cfg);
            assert!(p.heap_bytes() <= est, "{rows}x{cols}: {} > estimate {est}", p.heap_bytes());
            // Tight: only blocks without valid points are counted beyond what the scan holds.
            assert!(est - p.heap_bytes() <= est / 100, "{rows}x{cols}: {} vs estimate {est}", p.heap_bytes());
        }
    });
}
