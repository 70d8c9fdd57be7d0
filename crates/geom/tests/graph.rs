//! The image-scan graph on two walled-off rooms: a database image links to its own scan with
//! near-full overlap of its covered pixels and to the other room's scan with none.

mod common;

use common::*;
use nalgebra::Point3;
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::BoxRoom;
use rp_geom::{
    DbView, Edge, GeomError, PreparedScan, ScanGraphConfig, build_edges, db_depth_map, nearest_scans, overlap_factor,
    scan_overlap, scan_overlap_counts, scan_overlap_counts_subsampled, subsampled_intrinsics,
};

/// Fraction of a db image's covered pixels its own scan must explain.
const MIN_SELF_CONSISTENT: f64 = 0.99;

fn k() -> Intrinsics {
    // Coarser than the scans, so that, as InLoc's interpolated cutouts, db images have few holes.
    Intrinsics::centered(160, 120, 80.0)
}

struct Db {
    pose: Iso3,
    depth: Grid<f32>,
}

/// A cutout of scan `s` at its scanner looking at `target`: xyz by projecting the scan itself.
fn cutout(s: &RoomScan, target: [f64; 3]) -> Db {
    let pose = look(s.room.scanner, target);
    let (_, xyz) = reference_render(s, &pose, &k());
    let depth = db_depth_map(&xyz, &(pose * s.world_from_scan)).unwrap();
    Db { pose, depth }
}

fn view(d: &Db) -> DbView<'_> {
    DbView { intrinsics: k(), camera_from_world: d.pose, depth: &d.depth }
}

fn rooms() -> (RoomScan, RoomScan) {
    let a = BoxRoom { min: [0.0, 0.0, 0.0], max: [4.0, 4.0, 3.0], scanner: [2.0, 2.0, 1.5] };
    let b = BoxRoom { min: [4.2, 0.0, 0.0], max: [8.2, 4.0, 3.0], scanner: [6.2, 2.0, 1.5] };
    (room_scan(&a, 300, 600, 0.2, 1), room_scan(&b, 300, 600, -0.5, 2))
}

#[test]
fn own_scan_overlaps_fully_walled_off_scan_not_at_all() {
    let (a, b) = rooms();
    let (sa, sb) = (prepare(&a), prepare(&b));
    // db image of A looking at the shared wall (towards B), and one of B looking at it too.
    let da = cutout(&a, [4.0, 2.5, 1.2]);
    let db = cutout(&b, [4.2, 1.5, 1.6]);
    let cfg = ScanGraphConfig::default();
    let own = scan_overlap_counts(&view(&da), &sa, &cfg).unwrap();
    assert!(own.reference > own.image / 10);
    assert!(own.consistent as f64 >= MIN_SELF_CONSISTENT * own.reference as f64, "{own:?}");
    assert!((own.ratio() - own.reference as f64 / own.image as f64).abs() < 0.01);
    let other = scan_overlap_counts(&view(&da), &sb, &cfg).unwrap();
    assert_eq!(other.consistent, 0, "{other:?}");
    assert_eq!(scan_overlap(&view(&db), &sa, &cfg).unwrap(), 0.0);
    // Without the back-face test B's wall (0.2 m behind A's) is still rejected by depth.
    let loose = ScanGraphConfig { max_backface_angle_deg: 180.0, ..cfg.clone() };
    assert_eq!(scan_overlap_counts(&view(&da), &sb, &loose).unwrap().consistent, 0);
    // ... but with a tolerance wider than the wall it would count: the check is live.
    let wide = ScanGraphConfig { depth_tolerance_m: 0.5, ..loose };
    assert!(scan_overlap_counts(&view(&da), &sb, &wide).unwrap().consistent > 0);

    let views = [view(&da), view(&db)];
    let edges = build_edges(&views, &[&sa, &sb], &cfg).unwrap();
    let pairs: Vec<(usize, usize)> = edges.iter().map(|e| (e.db, e.scan)).collect();
    assert_eq!(pairs, vec![(0, 0), (1, 1)]);
    assert!(edges.iter().all(|e| e.overlap > cfg.min_overlap));
}

#[test]
fn a_neighbouring_scan_in_the_same_room_is_linked() {
    let room = BoxRoom::default();
    let s0 = room_scan(&room, 300, 600, 0.0, 1);
    let s1 = room_scan(&BoxRoom { scanner: [4.0, 2.5, 1.2], ..room.clone() }, 300, 600, 1.0, 1);
    let (p0, p1) = (prepare(&s0), prepare(&s1));
    let d = cutout(&s0, [6.0, 1.0, 1.0]);
    let cfg = ScanGraphConfig::default();
    let c = scan_overlap_counts(&view(&d), &p1, &cfg).unwrap();
    let o = c.ratio();
    assert!(o > 0.3, "{o} {c:?}");
    let edges = build_edges(&[view(&d)], &[&p0, &p1], &cfg).unwrap();
    assert_eq!(edges.iter().map(|e| e.scan).collect::<Vec<_>>(), vec![0, 1]);
    // Only the nearest scan considered: one edge.
    let one = ScanGraphConfig { nearest_scans: 1, ..cfg };
    assert_eq!(build_edges(&[view(&d)], &[&p0, &p1], &one).unwrap().len(), 1);
}

#[test]
fn overlap_factor_is_the_smallest_that_fits() {
    assert_eq!(overlap_factor(1024, 768, 49_152), 4); // 256 x 192
    assert_eq!(overlap_factor(1024, 768, 49_151), 5);
    assert_eq!(overlap_factor(160, 120, 49_152), 1);
    assert_eq!(overlap_factor(1024, 768, 0), 1);
    assert_eq!(overlap_factor(640, 480, 49_152), 3); // 214 x 160
}

#[test]
fn a_point_projects_into_the_coarse_pixel_of_its_block() {
    let k = Intrinsics { width: 101, height: 77, fx: 90.0, fy: 91.0, cx: 50.3, cy: 37.8 };
    for f in [2usize, 3, 4] {
        let kc = subsampled_intrinsics(&k, f);
        assert_eq!((kc.width, kc.height), (101usize.div_ceil(f), 77usize.div_ceil(f)));
        // a point landing anywhere in fine pixel (u, v) (centre ± 0.49) lands in coarse pixel
        // (u / f, v / f) under the same nearest-centre rounding
        for (u, v) in [(0usize, 0usize), (f - 1, f), (37, 22), (100, 76)] {
            for (du, dv) in [(-0.49, -0.49), (0.0, 0.0), (0.49, 0.49)] {
                let p = Point3::from(k.ray(u as f64 + du, v as f64 + dv));
                let c = kc.project(&p).unwrap();
                assert_eq!(
                    ((c.x + 0.5).floor() as usize, (c.y + 0.5).floor() as usize),
                    (u / f, v / f),
                    "f {f} ({u}, {v})"
                );
            }
        }
    }
    assert_eq!(subsampled_intrinsics(&k, 1), k);
}

/// The prepared scan of every `step`-th cell of every `step`-th row of `s`.
fn prepare_subsampled(s: &RoomScan, step: usize) -> PreparedScan {
    let labels = Grid::from_vec(s.xyz.width, s.xyz.height, 1, s.labels.clone()).unwrap().subsampled(step);
    PreparedScan::new(
        &s.xyz.subsampled(step),
        &s.rgb.subsampled(step),
        &s.normals.subsampled(step),
        Some(&labels.data),
        &s.world_from_scan,
        &base(),
    )
    .unwrap()
}

#[test]
fn subsampled_overlap_is_close_to_the_full_size_one() {
    // A database image with about as many pixels as scan points in its view (as InLoc's 1024 x 768
    // cut-outs of 2048 x 4096 panoramas) and a depth at every pixel (as a cut-out's XYZcut),
    // tested at full size and on 4 x 4 blocks against the scans subsampled by 4.
    let room = BoxRoom::default();
    let s0 = room_scan(&room, 600, 1200, 0.0, 1);
    let s1 = room_scan(&BoxRoom { scanner: [4.0, 2.5, 1.2], ..room.clone() }, 600, 1200, 1.0, 1);
    let k = Intrinsics::from_hfov(320, 240, 60f64.to_radians());
    let cfg = ScanGraphConfig::default();
    for target in [[6.0, 1.0, 1.0], [0.0, 4.0, 2.0], [3.0, 0.0, 0.5]] {
        let pose = look(s0.room.scanner, target);
        let depth = (0..k.width * k.height)
            .map(|i| analytic_depth(&room, &pose, &k, (i % k.width) as f64, (i / k.width) as f64).0 as f32);
        let depth = Grid::from_vec(k.width, k.height, 1, depth.collect()).unwrap();
        let f = overlap_factor(k.width, k.height, 5_000);
        assert_eq!(f, 4);
        let view = DbView { intrinsics: k, camera_from_world: pose, depth: &depth };
        for s in [&s0, &s1] {
            let a = scan_overlap(&view, &prepare(s), &cfg).unwrap();
            let b = scan_overlap_counts_subsampled(&view, &prepare_subsampled(s, f), &cfg, f).unwrap().ratio();
            let one = scan_overlap_counts_subsampled(&view, &prepare(s), &cfg, 1).unwrap().ratio();
            assert_eq!(a, one);
            assert!(a > 0.1, "{target:?}: {a}");
            // measured: within 0.002 on all six
            assert!((a - b).abs() < 0.01, "{target:?}: full {a}, subsampled {b}");
        }
    }
}

#[test]
fn edges_are_the_same_on_one_and_two_threads() {
    let (a, b) = rooms();
    let (sa, sb) = (prepare(&a), prepare(&b));
    let dbs: Vec<Db> = [[4.0, 2.5, 1.2], [0.0, 0.0, 1.0], [2.0, 4.0, 0.0]]
        .iter()
        .map(|t| cutout(&a, *t))
        .chain([[4.2, 1.5, 1.6], [8.2, 4.0, 3.0]].iter().map(|t| cutout(&b, *t)))
        .collect();
    let views: Vec<DbView> = dbs.iter().map(view).collect();
    let run = |threads| -> Vec<Edge> {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| build_edges(&views, &[&sa, &sb], &ScanGraphConfig::default()).unwrap())
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one, two);
    assert_eq!(one.iter().map(|e| (e.db, e.scan)).collect::<Vec<_>>(), vec![(0, 0), (1, 0), (2, 0), (3, 1), (4, 1)]);
}

#[test]
fn nearest_scans_by_distance_ties_by_index() {
    let centres: Vec<Point3<f64>> =
        [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [3.0, 0.0, 0.0]]
            .iter()
            .map(|c| Point3::from(*c))
            .collect();
    assert_eq!(nearest_scans(&Point3::new(0.1, 0.0, 0.0), &centres, 3).unwrap(), vec![0, 2, 3]);
    // Exactly between 2 (x = 1) and 3 (x = −1) from the origin point 0... query at 0: 0, then 2 and 3 tie.
    assert_eq!(nearest_scans(&Point3::origin(), &centres, 2).unwrap(), vec![0, 2]);
    assert_eq!(nearest_scans(&Point3::origin(), &centres, 10).unwrap(), vec![0, 2, 3, 4, 1]);
    // Many scans at one position (more than a kiddo leaf holds) neither panic nor lose order.
    let same: Vec<Point3<f64>> = (0..100).map(|_| Point3::new(1.0, 2.0, 3.0)).collect();
    assert_eq!(nearest_scans(&Point3::origin(), &same, 4).unwrap(), vec![0, 1, 2, 3]);
    let bad = vec![Point3::new(f64::NAN, 0.0, 0.0)];
    assert_eq!(nearest_scans(&Point3::origin(), &bad, 1).unwrap_err(), GeomError::BadScanCenter(0));
}

#[test]
fn bad_graph_inputs_are_errors() {
    let (a, _) = rooms();
    let sa = prepare(&a);
    let d = cutout(&a, [4.0, 2.0, 1.5]);
    let cfg = ScanGraphConfig::default();
    let mut v = view(&d);
    v.camera_from_world.translation.vector.z = f64::NAN;
    assert_eq!(scan_overlap(&v, &sa, &cfg).unwrap_err(), GeomError::NonFinitePose);
    assert!(build_edges(&[v], &[&sa], &cfg).is_err());
    let small = Grid::filled(10, 10, 1, 1.0f32);
    let v = DbView { intrinsics: k(), camera_from_world: d.pose, depth: &small };
    assert!(matches!(scan_overlap(&v, &sa, &cfg), Err(GeomError::Shape { .. })));
    let bad = ScanGraphConfig { min_overlap: 2.0, ..cfg };
    assert!(matches!(scan_overlap(&view(&d), &sa, &bad), Err(GeomError::BadConfig(_))));
}
