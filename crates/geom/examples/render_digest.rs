//! A digest of many renders, overlaps and normal maps over synthetic rooms (single scan, merged
//! scans with back faces and occlusion, depth limits, holes, scan-graph overlaps, baked normals),
//! to check that an optimisation leaves every output bit-identical: run it before and after and
//! compare the printed lines. `cargo run --release -p rp-geom --example render_digest`.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_rgb, box_room_scan};
use rp_geom::{
    BackfaceCulling, DbView, MergeRule, NormalsConfig, OcclusionTest, PreparedScan, Projection, Render, RenderConfig,
    ScanGraphConfig, bake_image_normals, bake_scan_normals, db_depth_map, render, scan_overlap_counts,
};

/// FNV-1a over bytes.
#[derive(Clone, Copy)]
struct Digest(u64);

impl Digest {
    fn new() -> Digest {
        Digest(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 = (self.0 ^ x as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    fn render(&mut self, r: &Render) {
        self.f32s(&r.depth.data);
        self.bytes(&r.rgb.data);
        self.f32s(&r.normals.data);
        for l in r.labels.data.iter().chain(&r.source_scan.data) {
            self.bytes(&l.to_le_bytes());
        }
        self.bytes(&r.valid.data.iter().map(|v| *v as u8).collect::<Vec<_>>());
    }
}

/// Deterministic pseudo-random numbers in [0, 1).
fn unit(i: u64) -> f64 {
    let mut x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 53) as f64
}

struct Scan {
    xyz: Grid<f32>,
    normals: Grid<f32>,
    rgb: Grid<u8>,
    labels: Vec<u16>,
    world_from_scan: Iso3,
}

/// A box-room scan turned by `yaw` with range noise, holes and varied labels.
fn scan(room: &BoxRoom, rows: usize, cols: usize, yaw: f64, seed: u64) -> Scan {
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    let world_from_scan = Iso3::from_parts(Vector3::from(room.scanner).into(), rot);
    let mut xyz = box_room_scan(room, rows, cols);
    let rgb = box_room_rgb(room, &xyz);
    let mut normals = box_room_normals(room, rows, cols);
    for (i, p) in xyz.data.chunks_exact_mut(3).enumerate() {
        let h = unit(seed ^ (i as u64) << 8);
        if h < 0.02 {
            p.fill(f32::NAN);
        } else {
            let s = 1.0 + (h as f32 - 0.5) * 0.004;
            p.iter_mut().for_each(|v| *v *= s);
        }
    }
    for (i, n) in normals.data.chunks_exact_mut(3).enumerate() {
        if unit(seed ^ 0x77 ^ (i as u64) << 8) < 0.03 {
            n.fill(f32::NAN);
        }
    }
    for g in [&mut xyz, &mut normals] {
        for p in g.data.chunks_exact_mut(3) {
            let v = rot.inverse() * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            p.copy_from_slice(&[v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    let labels = (0..rows * cols).map(|i| (i / 97 % 150) as u16).collect();
    Scan { xyz, normals, rgb, labels, world_from_scan }
}

fn prepare(s: &Scan, cfg: &RenderConfig) -> PreparedScan {
    PreparedScan::new(&s.xyz, &s.rgb, &s.normals, Some(&s.labels), &s.world_from_scan, cfg).unwrap()
}

fn poses(n: usize, seed: u64, lo: [f64; 3], hi: [f64; 3]) -> Vec<Iso3> {
    (0..n as u64)
        .map(|i| {
            let r = |k: u64| unit(seed ^ (i << 4) ^ k);
            let eye = Point3::new(
                lo[0] + (hi[0] - lo[0]) * r(1),
                lo[1] + (hi[1] - lo[1]) * r(2),
                lo[2] + (hi[2] - lo[2]) * r(3),
            );
            let yaw = r(4) * std::f64::consts::TAU;
            let pitch = (r(5) - 0.5) * 1.6;
            let dir = Vector3::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), pitch.sin());
            let roll = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), (r(6) - 0.5) * 0.4);
            roll * rp_core::pose::look_at(&eye, &(eye + dir), &-Vector3::z())
        })
        .collect()
}

fn main() {
    let a = BoxRoom { min: [0.0, 0.0, 0.0], max: [4.0, 4.0, 3.0], scanner: [2.0, 2.0, 1.5] };
    let b = BoxRoom { min: [4.2, 0.0, 0.0], max: [8.2, 4.0, 3.0], scanner: [6.2, 2.1, 1.4] };
    let c = BoxRoom { min: [0.0, 4.2, 0.0], max: [8.2, 7.0, 3.0], scanner: [3.0, 5.5, 1.6] };
    let (sa, sb, sc) = (scan(&a, 700, 1400, 0.0, 1), scan(&b, 400, 800, 0.7, 2), scan(&c, 500, 1000, -1.1, 3));
    let k = Intrinsics::iphone7(504, 378);
    let k_small = Intrinsics::from_hfov(160, 120, 1.2);
    // `--projection f64` digests the f64 projection; the f32 projection by default, so the output
    // stays comparable with digests taken before the f64 projection existed.
    let args: Vec<String> = std::env::args().collect();
    let projection = match args.iter().position(|a| a == "--projection").map(|i| args.get(i + 1).map(String::as_str)) {
        None | Some(Some("f32")) => Projection::F32,
        Some(Some("f64")) => Projection::F64,
        _ => panic!("usage: render_digest [--projection f32|f64]"),
    };
    let default_cfg = RenderConfig { projection, ..Default::default() };
    let base = default_cfg.clone();
    let configs = [
        ("default", base.clone()),
        ("block7", RenderConfig { block_size_cells: 7, ..base.clone() }),
        ("depth_limits", RenderConfig { min_depth_m: 0.8, max_depth_m: Some(3.5), ..base.clone() }),
        (
            "always",
            RenderConfig {
                backface_culling: BackfaceCulling::Always,
                occlusion: OcclusionTest::Always,
                max_backface_angle_deg: 75.0,
                keep_points_without_normal: false,
                ..base.clone()
            },
        ),
        (
            "never",
            RenderConfig { backface_culling: BackfaceCulling::Never, occlusion: OcclusionTest::Never, ..base.clone() },
        ),
        // Issue 21's merge rules with hole filling (the splat pass also writes the fill ids).
        (
            "own_first_fill",
            RenderConfig { merge: MergeRule::OwnFirst, fill_holes: OcclusionTest::MultiScan, ..base.clone() },
        ),
        ("best_view_fill", RenderConfig { merge: MergeRule::BestView, fill_holes: OcclusionTest::Always, ..base }),
    ];
    let views =
        [poses(24, 11, [-1.0, -1.0, 0.2], [9.0, 8.0, 3.5]), poses(8, 12, [0.5, 0.5, 1.0], [3.5, 3.5, 2.0])].concat();
    let mut all = Digest::new();
    for (name, cfg) in &configs {
        let (pa, pb, pc) = (prepare(&sa, cfg), prepare(&sb, cfg), prepare(&sc, cfg));
        let mut d = Digest::new();
        let mut valid = 0;
        for (i, pose) in views.iter().enumerate() {
            let kk = if i % 5 == 4 { &k_small } else { &k };
            for scans in [vec![&pa], vec![&pb], vec![&pa, &pb, &pc], vec![&pc, &pa]] {
                let r = render(&scans, pose, kk, cfg).unwrap();
                valid += r.valid_pixels();
                d.render(&r);
            }
        }
        println!("render {name}: {:016x} ({valid} valid pixels)", d.0);
        all.bytes(&d.0.to_le_bytes());
    }
    // Scan-graph overlaps: database views from scan A's centre against every scan.
    let (pa, pb, pc) = (prepare(&sa, &default_cfg), prepare(&sb, &default_cfg), prepare(&sc, &default_cfg));
    let gcfg = ScanGraphConfig::default();
    let mut d = Digest::new();
    let db_views = poses(12, 21, [1.9, 1.9, 1.4], [2.1, 2.1, 1.6]);
    let kd = Intrinsics::from_hfov(256, 192, 60f64.to_radians());
    for pose in &db_views {
        let depth = render(&[&pa], pose, &kd, &default_cfg).unwrap().depth;
        let xyz_db = Grid::filled(kd.width, kd.height, 3, 1.0f32);
        let dm = db_depth_map(&xyz_db, &(pose * sa.world_from_scan)).unwrap();
        d.f32s(&dm.data);
        let view = DbView { intrinsics: kd, camera_from_world: *pose, depth: &depth };
        for s in [&pa, &pb, &pc] {
            let o = scan_overlap_counts(&view, s, &gcfg).unwrap();
            d.bytes(
                &[o.consistent, o.projected, o.reference, o.image]
                    .map(|v| v as u64)
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect::<Vec<_>>(),
            );
        }
    }
    println!("overlaps: {:016x}", d.0);
    all.bytes(&d.0.to_le_bytes());
    // Normals.
    let mut d = Digest::new();
    for (cfg, s) in [
        (NormalsConfig::default(), &sa),
        (NormalsConfig { window_size: 3, reject_discontinuities: false, ..Default::default() }, &sb),
    ] {
        d.f32s(&bake_scan_normals(&s.xyz, &cfg).unwrap().data);
        let cut = render(&[&prepare(s, &default_cfg)], &db_views[0], &kd, &default_cfg).unwrap();
        // The cut-out's xyz in the scan frame: back-project its depth.
        let scan_from_camera = (db_views[0] * s.world_from_scan).inverse();
        let mut xyz = Grid::filled(kd.width, kd.height, 3, f32::NAN);
        for (i, p) in xyz.data.chunks_exact_mut(3).enumerate() {
            let z = cut.depth.data[i];
            if z.is_finite() {
                let q = scan_from_camera
                    .transform_point(&Point3::from(kd.ray((i % kd.width) as f64, (i / kd.width) as f64) * z as f64));
                p.copy_from_slice(&[q.x as f32, q.y as f32, q.z as f32]);
            }
        }
        d.f32s(&bake_image_normals(&xyz, &(db_views[0] * s.world_from_scan), &cfg).unwrap().data);
    }
    // Exact planes (no noise), where covariance entries are exact zeros.
    let clean = box_room_scan(&a, 300, 600);
    d.f32s(&bake_scan_normals(&clean, &NormalsConfig::default()).unwrap().data);
    d.f32s(
        &bake_scan_normals(&clean, &NormalsConfig { wrap_columns: false, min_neighbors: 3, ..Default::default() })
            .unwrap()
            .data,
    );
    println!("normals: {:016x}", d.0);
    all.bytes(&d.0.to_le_bytes());
    println!("all: {:016x}", all.0);
}
