//! Scans whose points are a range image's are kept as ranges (4 bytes of coordinates a point
//! instead of 12): every render equals the one from the same scan kept as `f32` coordinates, bit
//! for bit, whatever the renderer's options; anything else is kept as coordinates.

mod common;

use common::*;
use rp_geom::synthetic::{BoxRoom, to_range_grid};
use rp_geom::{
    BackfaceCulling, MergeRule, OcclusionTest, PointStorage, PreparedScan, Projection, Render, RenderConfig, render,
};

/// `s` with its points moved onto its grid's range-image points (ranges rounded to millimetres)
/// and every `hole`-th cell without a point.
fn on_range_grid(mut s: RoomScan, hole: usize) -> RoomScan {
    for (i, p) in s.xyz.data.chunks_exact_mut(3).enumerate() {
        if i % hole == 3 {
            p.fill(f32::NAN);
        }
    }
    to_range_grid(&mut s.xyz);
    s
}

fn prepared(s: &RoomScan, cfg: &RenderConfig, storage: PointStorage) -> PreparedScan {
    PreparedScan::with_storage(&s.xyz, &s.rgb, &s.normals, Some(&s.labels), &s.world_from_scan, cfg, storage).unwrap()
}

/// Every output of a render as bits, one number each.
fn bits(r: &Render) -> Vec<u32> {
    let mut out: Vec<u32> = r.depth.data.iter().chain(&r.normals.data).map(|d| d.to_bits()).collect();
    out.extend(r.rgb.data.iter().map(|&v| v as u32));
    out.extend(r.labels.data.iter().chain(&r.source_scan.data).map(|&v| v as u32));
    out.extend(r.valid.data.iter().map(|&v| v as u32));
    out
}

#[test]
fn range_scans_render_the_same_bits_as_coordinates() {
    let room = BoxRoom::default();
    let other = BoxRoom { scanner: [4.5, 1.0, 1.2], ..room.clone() };
    let scans =
        [on_range_grid(room_scan(&room, 150, 300, 0.4, 1), 7), on_range_grid(room_scan(&other, 96, 190, 1.0, 2), 5)];
    let poses = [
        look([2.0, 1.8, 1.5], [6.0, 1.8, 1.5]),
        look([1.0, 1.0, 1.2], [6.0, 4.0, 0.0]),
        look([5.0, 3.0, 2.0], [0.0, 0.0, 3.0]),
        look([3.0, 2.0, 1.5], [3.0, 2.1, 0.0]),
    ];
    let base = RenderConfig { projection: Projection::F64, block_size_cells: 32, ..Default::default() };
    let configs = [
        base.clone(),
        RenderConfig { fill_holes: OcclusionTest::MultiScan, ..base.clone() },
        RenderConfig { merge: MergeRule::OwnFirst, ..base.clone() },
        RenderConfig { merge: MergeRule::BestView, fill_holes: OcclusionTest::Always, ..base.clone() },
        RenderConfig { backface_culling: BackfaceCulling::Always, occlusion: OcclusionTest::Always, ..base.clone() },
        RenderConfig { block_size_cells: 13, occlusion: OcclusionTest::Never, ..base.clone() },
    ];
    let mut renders = 0;
    for cfg in &configs {
        let compact: Vec<PreparedScan> = scans.iter().map(|s| prepared(s, cfg, PointStorage::Auto)).collect();
        let plain: Vec<PreparedScan> = scans.iter().map(|s| prepared(s, cfg, PointStorage::Xyz)).collect();
        for (c, p) in compact.iter().zip(&plain) {
            assert!(c.holds_ranges() && !p.holds_ranges());
            assert_eq!(c.len(), p.len());
            assert_eq!(c.blocks(), p.blocks());
            assert_eq!(c.spacing(), p.spacing());
            let world = |s: &PreparedScan| s.points_world().map(|q| q.map(f32::to_bits)).collect::<Vec<_>>();
            assert_eq!(world(c), world(p));
            let scan = |s: &PreparedScan| {
                s.coordinates_scan().unwrap().map(|a| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
            };
            assert_eq!(scan(c), scan(p));
            assert_eq!(c.point_bytes() * 3, p.point_bytes());
            // The same block index; 18 bytes a point (and the grid's angles) against 26.
            let (rows, cols) = c.grid_shape();
            assert_eq!(
                c.heap_bytes() - c.len() * PreparedScan::RANGE_BYTES_PER_POINT - (rows + cols) * 16,
                p.heap_bytes() - p.len() * PreparedScan::BYTES_PER_POINT
            );
        }
        for pose in &poses {
            for set in [vec![0], vec![1], vec![0, 1], vec![1, 0]] {
                let a: Vec<&PreparedScan> = set.iter().map(|&i| &compact[i]).collect();
                let b: Vec<&PreparedScan> = set.iter().map(|&i| &plain[i]).collect();
                let (ra, rb) = (render(&a, pose, &k(), cfg).unwrap(), render(&b, pose, &k(), cfg).unwrap());
                assert!(rb.valid_pixels() > 0 || set.len() == 1);
                assert!(bits(&ra) == bits(&rb), "{cfg:?} scans {set:?}");
                renders += 1;
            }
        }
    }
    assert_eq!(renders, configs.len() * poses.len() * 4);
    assert_eq!(PreparedScan::RANGE_BYTES_PER_POINT, 18);
}

#[test]
fn only_exact_range_images_in_the_scan_frame_are_kept_as_ranges() {
    let room = BoxRoom::default();
    let exact = on_range_grid(room_scan(&room, 60, 120, 0.2, 1), 11);
    let f64_cfg = RenderConfig { projection: Projection::F64, ..Default::default() };
    assert!(prepared(&exact, &f64_cfg, PointStorage::Auto).holds_ranges());
    // The f32 projection keeps world-frame points: no ranges.
    let f32_cfg = RenderConfig { projection: Projection::F32, ..f64_cfg.clone() };
    assert!(!prepared(&exact, &f32_cfg, PointStorage::Auto).holds_ranges());
    // Blocks wider than a byte of cells: no ranges.
    let wide = RenderConfig { block_size_cells: 300, ..f64_cfg.clone() };
    assert!(!prepared(&exact, &wide, PointStorage::Auto).holds_ranges());
    // One point an ulp off its range-image point: the whole scan keeps coordinates.
    let mut off = on_range_grid(room_scan(&room, 60, 120, 0.2, 1), 11);
    let i = off.xyz.data.iter().position(|v| v.is_finite()).unwrap();
    off.xyz.data[i] = f32::from_bits(off.xyz.data[i].to_bits() + 1);
    assert!(!prepared(&off, &f64_cfg, PointStorage::Auto).holds_ranges());
    // A scan that was never a range image (the room's exact corners) keeps coordinates too.
    assert!(!prepared(&room_scan(&room, 60, 120, 0.2, 1), &f64_cfg, PointStorage::Auto).holds_ranges());
}

fn k() -> rp_core::Intrinsics {
    rp_core::Intrinsics::iphone7(504, 378)
}
