//! Scenes with known geometry shared by the integration tests.
#![allow(dead_code)]

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rp_core::{Grid, Intrinsics, Iso3};
use rp_geom::synthetic::{BoxRoom, box_room_normals, box_room_rgb, box_room_scan, hit_box};
use rp_geom::{PreparedScan, Projection, RenderConfig};
use std::cell::Cell;

thread_local! {
    static MODE: Cell<Projection> = const { Cell::new(Projection::F64) };
}

/// The default render config in the projection mode [`both_modes`] is running (this thread).
pub fn base() -> RenderConfig {
    RenderConfig { projection: mode(), ..Default::default() }
}

/// The projection mode [`both_modes`] is running on this thread.
pub fn mode() -> Projection {
    MODE.with(Cell::get)
}

/// Runs `f` with each projection mode.
pub fn both_modes(f: impl Fn()) {
    for m in [Projection::F32, Projection::F64] {
        MODE.with(|c| c.set(m));
        f();
    }
}

/// A room scan with its scan frame turned by `yaw_rad` about world z.
pub struct RoomScan {
    pub room: BoxRoom,
    pub xyz: Grid<f32>,
    pub normals: Grid<f32>,
    pub rgb: Grid<u8>,
    pub labels: Vec<u16>,
    pub world_from_scan: Iso3,
}

pub fn room_scan(room: &BoxRoom, rows: usize, cols: usize, yaw_rad: f64, label: u16) -> RoomScan {
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    let world_from_scan = Iso3::from_parts(Vector3::from(room.scanner).into(), rot);
    let mut xyz = box_room_scan(room, rows, cols);
    let rgb = box_room_rgb(room, &xyz);
    let mut normals = box_room_normals(room, rows, cols);
    for g in [&mut xyz, &mut normals] {
        for p in g.data.chunks_exact_mut(3) {
            let v = rot.inverse() * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            p.copy_from_slice(&[v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    RoomScan { room: room.clone(), xyz, normals, rgb, labels: vec![label; rows * cols], world_from_scan }
}

pub fn prepare(s: &RoomScan) -> PreparedScan {
    PreparedScan::new(&s.xyz, &s.rgb, &s.normals, Some(&s.labels), &s.world_from_scan, &base()).unwrap()
}

/// Depth (camera z) of the room boundary along the ray of image point `(u, v)` and the axis of the
/// face hit.
pub fn analytic_depth(room: &BoxRoom, camera_from_world: &Iso3, k: &Intrinsics, u: f64, v: f64) -> (f64, usize) {
    let c = rp_core::pose::camera_center(camera_from_world);
    let ray_cam = k.ray(u, v);
    let dir = camera_from_world.rotation.inverse() * ray_cam;
    let from_camera = BoxRoom { scanner: [c.x, c.y, c.z], ..room.clone() };
    let (t, axis) = hit_box(&from_camera, &[dir.x, dir.y, dir.z]);
    // The ray has z = 1 in the camera frame, so t is the depth.
    (t, axis)
}

/// Brute-force reference renderer over the raw scan grid in f64: the nearest point per pixel
/// (rounded to the nearest pixel centre) and its scan-frame xyz. No blocks, no culling.
pub fn reference_render(s: &RoomScan, camera_from_world: &Iso3, k: &Intrinsics) -> (Grid<f32>, Grid<f32>) {
    let camera_from_scan = camera_from_world * s.world_from_scan;
    let mut depth = Grid::filled(k.width, k.height, 1, f32::NAN);
    let mut xyz = Grid::filled(k.width, k.height, 3, f32::NAN);
    let mut best = vec![f64::INFINITY; k.pixels()];
    for p in s.xyz.data.chunks_exact(3) {
        let q = camera_from_scan.transform_point(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let Some(uv) = k.project(&q) else { continue };
        let (u, v) = (uv.x.round(), uv.y.round());
        if u < 0.0 || v < 0.0 || u >= k.width as f64 || v >= k.height as f64 {
            continue;
        }
        let i = v as usize * k.width + u as usize;
        if q.z < best[i] {
            best[i] = q.z;
            depth.data[i] = q.z as f32;
            xyz.data[i * 3..i * 3 + 3].copy_from_slice(p);
        }
    }
    (depth, xyz)
}

pub trait Pixels {
    fn pixels(&self) -> usize;
}
impl Pixels for Intrinsics {
    fn pixels(&self) -> usize {
        self.width * self.height
    }
}

pub fn look(eye: [f64; 3], target: [f64; 3]) -> Iso3 {
    rp_core::pose::look_at(&Point3::from(eye), &Point3::from(target), &-Vector3::z())
}
