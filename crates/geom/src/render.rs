//! Candidate rendering: scan points projected one pixel each into a z-buffer (InLoc's reference
//! mode), several scans merged by depth with back-facing points dropped and points hidden behind another
//! surface's splats dropped (the scan-graph mode).

use nalgebra::{Point3, Vector3};
use rp_core::{Grid, Intrinsics, Iso3};

use crate::prepared::{Block, NORMAL_SCALE, PreparedScan};
pub use crate::render_config::{BackfaceCulling, MergeRule, OcclusionTest, Projection, RenderConfig};
use crate::{GeomError, check_pose};

/// `source_scan` of a pixel no point landed in.
pub const NO_SOURCE: u16 = u16::MAX;
/// Largest image (in pixels) a render accepts; beyond it the intrinsics are taken for a mistake.
pub const MAX_RENDER_PIXELS: usize = 1 << 28;
/// Slack, in pixels, of the frustum planes used to cull blocks (culling must stay conservative).
const CULL_MARGIN_PX: f64 = 1.0;
/// Relative and absolute (metres) slack of the block box test, see [`Frustum::box_visible`].
const BOX_SLACK_REL: f64 = 4e-6;
const BOX_SLACK_M: f64 = 1e-6;
/// An empty z-buffer cell.
pub(crate) const EMPTY_KEY: u64 = u64::MAX;

/// A rendered candidate view, all grids `height × width`.
#[derive(Clone, Debug, PartialEq)]
pub struct Render {
    /// Camera z of the winning point, metres; NaN where no point.
    pub depth: Grid<f32>,
    pub rgb: Grid<u8>,
    /// Unit normals in the camera frame (×3); NaN where no point or the point has no normal.
    pub normals: Grid<f32>,
    /// ADE20K label of the winning point; 0 where none.
    pub labels: Grid<u16>,
    /// Index into the rendered scans of the winning point; [`NO_SOURCE`] where none.
    pub source_scan: Grid<u16>,
    pub valid: Grid<bool>,
}

impl Render {
    /// Number of pixels some point landed in.
    pub fn valid_pixels(&self) -> usize {
        self.valid.data.iter().filter(|v| **v).count()
    }
}

/// What the projection pass needs besides the scans.
pub(crate) struct RasterOptions {
    pub min_depth_m: f64,
    pub max_depth_m: Option<f64>,
    /// Cosine of the largest accepted angle between normal and direction to the camera, or `None`
    /// for no back-face culling.
    pub backface_cos: Option<f64>,
    pub keep_points_without_normal: bool,
    pub projection: Projection,
}

/// A z-buffer over the image: per pixel `(depth bits << 32) | global point id`, [`EMPTY_KEY`] where
/// empty. Positive f32 depths order like their bit patterns, so the smallest key is the nearest
/// point, ties broken by the lower id (lower scan index, then earlier in storage order): the result
/// does not depend on the order points are visited.
pub(crate) struct ZBuffer {
    pub width: usize,
    pub height: usize,
    pub keys: Vec<u64>,
    /// First global id of each scan.
    pub offsets: Vec<u32>,
}

impl ZBuffer {
    /// `(scan index, point index in the scan, depth)` of pixel `i`.
    #[inline]
    pub fn winner(&self, i: usize) -> Option<(usize, usize, f32)> {
        let key = self.keys[i];
        if key == EMPTY_KEY {
            return None;
        }
        let id = key as u32;
        let scan = self.offsets.partition_point(|&o| o <= id) - 1;
        Some((scan, (id - self.offsets[scan]) as usize, f32::from_bits((key >> 32) as u32)))
    }
}

/// Projects every point of `scans` visible from `camera_from_world` into a z-buffer.
pub(crate) fn rasterize(
    scans: &[&PreparedScan],
    camera_from_world: &Iso3,
    k: &Intrinsics,
    opts: &RasterOptions,
) -> Result<ZBuffer, GeomError> {
    Ok(rasterize_scans(scans, camera_from_world, k, opts, false)?.0)
}

/// [`rasterize`], and with `per_scan` also each scan's own z-buffer (keys with global ids). The
/// merged buffer is the same either way: the per-pixel winner over the scans in order (`f32`: the
/// smaller key; `f64`: the later of equal depths) is the winner of the one pass over all points.
fn rasterize_scans(
    scans: &[&PreparedScan],
    camera_from_world: &Iso3,
    k: &Intrinsics,
    opts: &RasterOptions,
    per_scan: bool,
) -> Result<(ZBuffer, Vec<Vec<u64>>), GeomError> {
    check_pose(camera_from_world)?;
    k.validate()?;
    if scans.is_empty() {
        return Err(GeomError::NoScans);
    }
    if scans.len() >= NO_SOURCE as usize {
        return Err(GeomError::TooManyScans(scans.len()));
    }
    let pixels = k.width.checked_mul(k.height).filter(|&p| p <= MAX_RENDER_PIXELS).ok_or_else(|| {
        GeomError::BadConfig(format!("image {}x{} exceeds {MAX_RENDER_PIXELS} pixels", k.width, k.height))
    })?;
    let mut offsets = Vec::with_capacity(scans.len());
    let mut total: u64 = 0;
    for s in scans {
        offsets.push(total as u32);
        total += s.len() as u64;
        if total >= u32::MAX as u64 {
            return Err(GeomError::TooManyPoints(total as usize));
        }
    }
    let mut zb = ZBuffer { width: k.width, height: k.height, keys: vec![EMPTY_KEY; pixels], offsets };
    let frustum = Frustum::new(camera_from_world, k, opts);
    let mut own: Vec<Vec<u64>> = Vec::new();
    match opts.projection {
        Projection::F32 => {
            for (s, scan) in scans.iter().enumerate() {
                if per_scan {
                    let mut keys = vec![EMPTY_KEY; pixels];
                    project_scan(scan, zb.offsets[s], &frustum, &mut keys);
                    for (m, &key) in zb.keys.iter_mut().zip(&keys) {
                        *m = (*m).min(key);
                    }
                    own.push(keys);
                } else {
                    project_scan(scan, zb.offsets[s], &frustum, &mut zb.keys);
                }
            }
        }
        Projection::F64 => {
            if scans.iter().any(|s| !s.holds_scan_frame()) {
                return Err(GeomError::BadConfig(
                    "render: projection = \"f64\" needs scans prepared with it (scan-frame coordinates)".into(),
                ));
            }
            let mut depth = vec![f64::INFINITY; pixels];
            let mut ids = vec![u32::MAX; pixels];
            let (mut sd, mut si) = (Vec::new(), Vec::new());
            for (s, scan) in scans.iter().enumerate() {
                if per_scan {
                    sd.clear();
                    sd.resize(pixels, f64::INFINITY);
                    si.clear();
                    si.resize(pixels, u32::MAX);
                    project_scan_f64(scan, zb.offsets[s], &frustum, camera_from_world, k, &mut sd, &mut si);
                    for (((d, id), &ds), &is) in depth.iter_mut().zip(ids.iter_mut()).zip(&sd).zip(&si) {
                        // The later of equal depths wins, as in one pass over every point.
                        if is != u32::MAX && ds <= *d {
                            (*d, *id) = (ds, is);
                        }
                    }
                    own.push(f64_keys(&sd, &si));
                } else {
                    project_scan_f64(scan, zb.offsets[s], &frustum, camera_from_world, k, &mut depth, &mut ids);
                }
            }
            zb.keys = f64_keys(&depth, &ids);
        }
    }
    Ok((zb, own))
}

/// Z-buffer keys of `f64` depths and global ids (`u32::MAX` = empty).
fn f64_keys(depth: &[f64], ids: &[u32]) -> Vec<u64> {
    depth
        .iter()
        .zip(ids)
        // d > 0, so its f32 rounding orders like its bits (0 at worst).
        .map(|(&d, &id)| if id == u32::MAX { EMPTY_KEY } else { (((d as f32).to_bits() as u64) << 32) | id as u64 })
        .collect()
}

/// The camera as the inner loop sees it, in f32, plus the culling planes in f64.
struct Frustum {
    r: [f32; 9],
    t: [f32; 3],
    fx: f32,
    fy: f32,
    cx_half: f32,
    cy_half: f32,
    width: usize,
    width_f: f32,
    height_f: f32,
    near: f32,
    far: f32,
    camera_center_world: [f32; 3],
    backface_cos: Option<f32>,
    keep_without_normal: bool,
    camera_from_world: Iso3,
    /// Inward unit normals of the four side planes through the camera centre (camera frame).
    planes: [Vector3<f64>; 4],
    /// The side planes' normals and the camera z axis in the world frame, component-wise absolute
    /// values: how far a box's half-extents reach along each.
    planes_abs_world: [Vector3<f64>; 4],
    z_abs_world: Vector3<f64>,
    /// |translation|₁ of `camera_from_world`, for the rounding slack of the box test.
    t_norm1: f64,
    near_f64: f64,
    far_f64: f64,
}

impl Frustum {
    fn new(camera_from_world: &Iso3, k: &Intrinsics, opts: &RasterOptions) -> Frustum {
        Frustum::with_margin(camera_from_world, k, opts, CULL_MARGIN_PX)
    }

    /// The frustum with its side planes `margin_px` pixels outside the image.
    fn with_margin(camera_from_world: &Iso3, k: &Intrinsics, opts: &RasterOptions, margin_px: f64) -> Frustum {
        let m = camera_from_world.to_homogeneous();
        let mut r = [0f32; 9];
        for i in 0..3 {
            for j in 0..3 {
                r[i * 3 + j] = m[(i, j)] as f32;
            }
        }
        let c = rp_core::pose::camera_center(camera_from_world);
        // A point lands in the image iff 0 < u + 0.5 < width (and alike for v), with u = fx·x/z + cx.
        let left = -(k.cx + 0.5 + margin_px) / k.fx;
        let right = (k.width as f64 - 0.5 - k.cx + margin_px) / k.fx;
        let top = -(k.cy + 0.5 + margin_px) / k.fy;
        let bottom = (k.height as f64 - 0.5 - k.cy + margin_px) / k.fy;
        let planes = [
            Vector3::new(1.0, 0.0, -left).normalize(),
            Vector3::new(-1.0, 0.0, right).normalize(),
            Vector3::new(0.0, 1.0, -top).normalize(),
            Vector3::new(0.0, -1.0, bottom).normalize(),
        ];
        let world_from_camera_rot = camera_from_world.rotation.inverse();
        let planes_abs_world = planes.map(|n| (world_from_camera_rot * n).abs());
        let z_abs_world = (world_from_camera_rot * Vector3::z()).abs();
        Frustum {
            planes_abs_world,
            z_abs_world,
            t_norm1: camera_from_world.translation.vector.lp_norm(1),
            r,
            t: [m[(0, 3)] as f32, m[(1, 3)] as f32, m[(2, 3)] as f32],
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx_half: (k.cx + 0.5) as f32,
            cy_half: (k.cy + 0.5) as f32,
            width: k.width,
            width_f: k.width as f32,
            height_f: k.height as f32,
            near: opts.min_depth_m as f32,
            far: opts.max_depth_m.map_or(f32::INFINITY, |d| d as f32),
            camera_center_world: [c.x as f32, c.y as f32, c.z as f32],
            backface_cos: opts.backface_cos.map(|c| c as f32),
            keep_without_normal: opts.keep_points_without_normal,
            camera_from_world: *camera_from_world,
            planes,
            near_f64: opts.min_depth_m,
            far_f64: opts.max_depth_m.unwrap_or(f64::INFINITY),
        }
    }

    /// False when no point of the block can land in the image: neither its sphere nor its box
    /// reach into the frustum.
    fn block_visible(&self, b: &Block) -> bool {
        self.sphere_visible(&b.center, b.radius) && self.box_visible(&b.lo, &b.hi)
    }

    /// False when no point inside the box `lo..=hi` (world frame) can pass the projection pass's
    /// `f32` tests. The slack covers the `f32` rounding of the camera-frame coordinates (a few ulps
    /// of |p|₁ + |t|₁, taken 20× over); the side planes' pixel margin covers the rounding of the
    /// perspective division.
    fn box_visible(&self, lo: &[f32; 3], hi: &[f32; 3]) -> bool {
        let lo = Vector3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64);
        let hi = Vector3::new(hi[0] as f64, hi[1] as f64, hi[2] as f64);
        let mid = (lo + hi) / 2.0;
        let half = (hi - lo) / 2.0;
        let slack = BOX_SLACK_REL * (mid.abs().sum() + half.sum() + self.t_norm1) + BOX_SLACK_M;
        let c = self.camera_from_world.transform_point(&Point3::from(mid));
        let reach_z = self.z_abs_world.dot(&half);
        if c.z + reach_z + slack <= self.near_f64 || c.z - reach_z - slack > self.far_f64 {
            return false;
        }
        self.planes.iter().zip(&self.planes_abs_world).all(|(n, a)| n.dot(&c.coords) + a.dot(&half) + slack >= 0.0)
    }

    /// True when the occluder pass would skip every point of the block (see [`occluder_depth`]):
    /// the lowest occlusion limit any of its splats can have is at least the deepest winner of
    /// the tiles its splats can reach. Bounds from the block's box: its nearest camera depth less
    /// its largest splat radius and rounding slack, and its image rectangle widened by the largest
    /// splat and a pixel. Never true for a box that comes within [`BLOCK_SPLAT_MIN_DEPTH_M`] of
    /// the camera plane, where the perspective bounds would need more care.
    fn block_splats_skipped(&self, b: &Block, sp: &SplatParams, tiles: &WinnerTiles) -> bool {
        let (lo, hi) = (b.lo.map(f64::from), b.hi.map(f64::from));
        let (mut z_lo, mut z_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut u_lo, mut u_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut v_lo, mut v_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (fx, fy) = (self.fx as f64, self.fy as f64);
        let (cu, cv) = (self.cx_half as f64, self.cy_half as f64);
        for corner in 0..8 {
            let p = Point3::new(
                if corner & 1 == 0 { lo[0] } else { hi[0] },
                if corner & 2 == 0 { lo[1] } else { hi[1] },
                if corner & 4 == 0 { lo[2] } else { hi[2] },
            );
            let c = self.camera_from_world.transform_point(&p);
            if c.z.is_nan() || c.z <= BLOCK_SPLAT_MIN_DEPTH_M {
                return false;
            }
            (z_lo, z_hi) = (z_lo.min(c.z), z_hi.max(c.z));
            let (u, v) = (fx * c.x / c.z + cu, fy * c.y / c.z + cv);
            (u_lo, u_hi, v_lo, v_hi) = (u_lo.min(u), u_hi.max(u), v_lo.min(v), v_hi.max(v));
        }
        let reach = sp.max_half as f64 + 1.0;
        let a0 = (u_lo - reach).floor().max(0.0) as i64;
        let a1 = (u_hi + reach).floor().min(self.width_f as f64 - 1.0) as i64;
        let b0 = (v_lo - reach).floor().max(0.0) as i64;
        let b1 = (v_hi + reach).floor().min(self.height_f as f64 - 1.0) as i64;
        if a0 > a1 || b0 > b1 {
            // No splat of the block reaches the image.
            return true;
        }
        let r_max = (sp.radius_scale * b.max_spacing) as f64;
        let extent: f64 = (0..3).map(|a| ((lo[a] + hi[a]) / 2.0).abs() + (hi[a] - lo[a]) / 2.0).sum();
        // The f32 camera depth of a point is within the box test's slack of the exact one; each
        // point's own bound takes SPLAT_DEPTH_SLACK off, allowed for twice over here.
        let slack = BOX_SLACK_REL * (extent + self.t_norm1)
            + BOX_SLACK_M
            + 2.0 * (SPLAT_DEPTH_SLACK_REL as f64 * (z_hi.abs() + r_max) + SPLAT_DEPTH_SLACK_M as f64);
        let t_lb = (z_lo - r_max - slack) as f32;
        // Rounding to f32 may have gone up by half an ulp.
        let t_lb = t_lb - t_lb.abs() * 1e-6 - f32::MIN_POSITIVE;
        occlusion_limit(t_lb, sp.tolerance_m, sp.tolerance_rel) >= tiles.max_depth(a0, a1, b0, b1)
    }

    /// False when no point of the sphere can land in the image.
    fn sphere_visible(&self, center: &[f32; 3], radius: f32) -> bool {
        let c =
            self.camera_from_world.transform_point(&Point3::new(center[0] as f64, center[1] as f64, center[2] as f64));
        let r = radius as f64;
        if c.z + r <= self.near_f64 || c.z - r > self.far_f64 {
            return false;
        }
        self.planes.iter().all(|n| n.dot(&c.coords) >= -r)
    }
}

/// Number of points in the blocks of `scan` that a render from `camera_from_world` would visit
/// (the rest is culled), for diagnostics and benchmarks.
pub fn points_in_visible_blocks(
    scan: &PreparedScan,
    camera_from_world: &Iso3,
    k: &Intrinsics,
    cfg: &RenderConfig,
) -> Result<usize, GeomError> {
    cfg.validate()?;
    check_pose(camera_from_world)?;
    k.validate()?;
    let opts = RasterOptions {
        min_depth_m: cfg.min_depth_m,
        max_depth_m: cfg.max_depth_m,
        backface_cos: None,
        keep_points_without_normal: true,
        projection: cfg.projection,
    };
    let f = Frustum::new(camera_from_world, k, &opts);
    Ok(scan.blocks.iter().filter(|b| f.block_visible(b)).map(|b| (b.end - b.start) as usize).sum())
}

/// Points projected per chunk of the hot loop: a vectorised pass over a chunk computes pixels and
/// depths into small stack buffers, a scalar pass scatters them into the z-buffer.
const CHUNK: usize = 64;
/// Pixel of a point that misses the image (real pixels are below [`MAX_RENDER_PIXELS`]).
const NO_PIXEL: u32 = u32::MAX;

/// The hot loop: one scan's visible blocks into the z-buffer.
fn project_scan(scan: &PreparedScan, first_id: u32, f: &Frustum, keys: &mut [u64]) {
    let mut world: [Vec<f32>; 3] = Default::default();
    let mut pixels = [NO_PIXEL; CHUNK];
    let mut depths = [0u32; CHUNK];
    for block in &scan.blocks {
        if !f.block_visible(block) {
            continue;
        }
        let (start, end) = (block.start as usize, block.end as usize);
        for c0 in (start..end).step_by(CHUNK) {
            let c1 = (c0 + CHUNK).min(end);
            let (pixels, depths) = (&mut pixels[..c1 - c0], &mut depths[..c1 - c0]);
            let [xs, ys, zs] = scan.world_coordinates_in(block, c0..c1, &mut world);
            if !project_chunk(xs, ys, zs, f, pixels, depths) {
                continue;
            }
            for (j, (&pixel, &depth)) in pixels.iter().zip(depths.iter()).enumerate() {
                if pixel == NO_PIXEL {
                    continue;
                }
                let i = c0 + j;
                let key = ((depth as u64) << 32) | (first_id + i as u32) as u64;
                let Some(cell) = keys.get_mut(pixel as usize) else { continue };
                if f.backface_cos.is_none() {
                    // Branch-free: which point wins a dense pixel is unpredictable.
                    *cell = (*cell).min(key);
                } else if key < *cell && faces_camera(scan, i, &[xs[j], ys[j], zs[j]], f) {
                    *cell = key;
                }
            }
        }
    }
}

/// Pixel index (or [`NO_PIXEL`]) and depth bits of each point of a chunk, and whether any point
/// landed in the image. Branch-free so that it
/// vectorises; the arithmetic is the reference's, operation for operation: camera z, x, y in
/// `f32`, `u = fx·x·(1/z) + cx + ½` (alike for v), kept iff `near < z ≤ far`, `0 < u < width`,
/// `0 < v < height`, pixel = ⌊v⌋·width + ⌊u⌋.
#[inline(always)]
fn project_chunk(xs: &[f32], ys: &[f32], zs: &[f32], f: &Frustum, pixels: &mut [u32], depths: &mut [u32]) -> bool {
    let [r0, r1, r2, r3, r4, r5, r6, r7, r8] = f.r;
    let [t0, t1, t2] = f.t;
    let (fx, fy, cxh, cyh, wf, hf, near, far) =
        (f.fx, f.fy, f.cx_half, f.cy_half, f.width_f, f.height_f, f.near, f.far);
    let width = f.width as u32;
    let n = xs.len().min(ys.len()).min(zs.len()).min(pixels.len()).min(depths.len());
    let mut any = false;
    for j in 0..n {
        let (px, py, pz) = (xs[j], ys[j], zs[j]);
        let z = r6 * px + r7 * py + r8 * pz + t2;
        let inv_z = 1.0 / z;
        let x = r0 * px + r1 * py + r2 * pz + t0;
        let u = fx * x * inv_z + cxh;
        let y = r3 * px + r4 * py + r5 * pz + t1;
        let v = fy * y * inv_z + cyh;
        let inside = (z > near) & (z <= far) & (u > 0.0) & (u < wf) & (v > 0.0) & (v < hf);
        let (u, v) = if inside { (u, v) } else { (0.0, 0.0) };
        // SAFETY: u and v are 0 or in (0, width) and (0, height), so they truncate to an i32
        // (`as` would saturate instead, which does not vectorise).
        let (ui, vi) = unsafe { (u.to_int_unchecked::<i32>(), v.to_int_unchecked::<i32>()) };
        // u, v > 0: truncation is floor(u' + 0.5), i.e. rounding to the nearest pixel centre.
        let pixel = (vi as u32).wrapping_mul(width).wrapping_add(ui as u32);
        pixels[j] = if inside { pixel } else { NO_PIXEL };
        depths[j] = z.to_bits();
        any |= inside;
    }
    any
}

/// `a · b` for a 3 × 4 row-major `a` and a 3 × 4 `b` taken as 4 × 4 with the row `[0 0 0 1]`,
/// each entry summed in index order (a plain matrix product).
fn mul_3x4(a: &[[f64; 4]; 3], b: &[[f64; 4]; 3]) -> [[f64; 4]; 3] {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let s = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            if j == 3 { s + a[i][3] } else { s }
        })
    })
}

/// `m · [p; 1]` for a 3 × 4 `m`, each row summed in index order.
#[inline(always)]
fn apply_3x4(m: &[[f64; 4]; 3], p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3])
}

/// The top three rows of an isometry's homogeneous matrix.
fn rows_3x4(iso: &Iso3) -> [[f64; 4]; 3] {
    let m = iso.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// [`Projection::F64`]'s pass over one scan's visible blocks, in storage order, into per-pixel
/// `f64` depths and global ids: a point replaces the pixel's when its depth is not larger (the
/// later of equal depths wins). The arithmetic, per point: `X = A·[s; 1]` with `s` the scan-frame
/// `f32` coordinates as `f64` and `A = world_from_scan`; `h = P·[X; 1]` with
/// `P = K·[R t]` (`K = [fx 0 cx+½; 0 fy cy+½; 0 0 1]`) multiplied out first; kept iff
/// `near < h₂ ≤ far`, `0 ≤ h₀/h₂ < width`, `0 ≤ h₁/h₂ < height`.
///
/// Block culling stays conservative: the blocks' boxes bound the `f32` roundings of the same world
/// points (from `f64`, within half an `f32` ulp, far inside the box test's slack) and their spheres
/// the `f64` points themselves, and the side planes lie a pixel outside the image.
fn project_scan_f64(
    scan: &PreparedScan,
    first_id: u32,
    f: &Frustum,
    camera_from_world: &Iso3,
    k: &Intrinsics,
    depth: &mut [f64],
    ids: &mut [u32],
) {
    let mut buf: [Vec<f32>; 3] = Default::default();
    let a = rows_3x4(scan.world_from_scan());
    let kmat = [[k.fx, 0.0, k.cx + 0.5, 0.0], [0.0, k.fy, k.cy + 0.5, 0.0], [0.0, 0.0, 1.0, 0.0]];
    let p = mul_3x4(&kmat, &rows_3x4(camera_from_world));
    let (wf, hf) = (k.width as f64, k.height as f64);
    let (near, far) = (f.near_f64, f.far_f64);
    let width = f.width as u32;
    let mut pixels = [NO_PIXEL; CHUNK];
    let mut depths = [0f64; CHUNK];
    for block in &scan.blocks {
        if !f.block_visible(block) {
            continue;
        }
        let (start, end) = (block.start as usize, block.end as usize);
        for c0 in (start..end).step_by(CHUNK) {
            let c1 = (c0 + CHUNK).min(end);
            let n = c1 - c0;
            let Some(pts) = scan.scan_coordinates_in(block, c0..c1, &mut buf) else { return };
            let any = project_chunk_f64(pts, &a, &p, [near, far, wf, hf], width, &mut pixels[..n], &mut depths[..n]);
            if !any {
                continue;
            }
            for j in 0..n {
                let pixel = pixels[j];
                if pixel == NO_PIXEL {
                    continue;
                }
                let (i, d) = (c0 + j, depths[j]);
                let (Some(cell), Some(id)) = (depth.get_mut(pixel as usize), ids.get_mut(pixel as usize)) else {
                    continue;
                };
                if f.backface_cos.is_none() {
                    // Branch-free: which point wins a dense pixel is unpredictable.
                    let take = d <= *cell;
                    *cell = if take { d } else { *cell };
                    *id = if take { first_id + i as u32 } else { *id };
                } else if d <= *cell
                    && faces_camera(scan, i, &scan.world_of_stored([pts[0][j], pts[1][j], pts[2][j]]), f)
                {
                    *cell = d;
                    *id = first_id + i as u32;
                }
            }
        }
    }
}

/// [`project_scan_f64`]'s arithmetic over one chunk: pixel index (or [`NO_PIXEL`]) and depth of each
/// point, and whether any landed in the image. With AVX2 where the CPU has it (the same IEEE
/// operations, no fused multiply-adds: the same bits), baseline SIMD otherwise.
#[inline(always)]
fn project_chunk_f64(
    pts: [&[f32]; 3],
    a: &[[f64; 4]; 3],
    p: &[[f64; 4]; 3],
    limits: [f64; 4],
    width: u32,
    pixels: &mut [u32],
    depths: &mut [f64],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { project_chunk_f64_avx2(pts, a, p, limits, width, pixels, depths) };
    }
    project_chunk_f64_body(pts, a, p, limits, width, pixels, depths)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn project_chunk_f64_avx2(
    pts: [&[f32]; 3],
    a: &[[f64; 4]; 3],
    p: &[[f64; 4]; 3],
    limits: [f64; 4],
    width: u32,
    pixels: &mut [u32],
    depths: &mut [f64],
) -> bool {
    project_chunk_f64_body(pts, a, p, limits, width, pixels, depths)
}

/// Branch-free so that it vectorises: `X = A·[s; 1]`, `h = P·[X; 1]`, `u = h₀/h₂`, `v = h₁/h₂`,
/// kept iff `near < h₂ ≤ far`, `0 ≤ u < width`, `0 ≤ v < height`.
#[inline(always)]
fn project_chunk_f64_body(
    pts: [&[f32]; 3],
    a: &[[f64; 4]; 3],
    p: &[[f64; 4]; 3],
    limits: [f64; 4],
    width: u32,
    pixels: &mut [u32],
    depths: &mut [f64],
) -> bool {
    let [sx, sy, sz] = pts;
    let [near, far, wf, hf] = limits;
    let n = sx.len().min(sy.len()).min(sz.len()).min(pixels.len()).min(depths.len());
    let mut any = false;
    for j in 0..n {
        let w = apply_3x4(a, [sx[j] as f64, sy[j] as f64, sz[j] as f64]);
        let h = apply_3x4(p, w);
        let (u, v) = (h[0] / h[2], h[1] / h[2]);
        let inside = (h[2] > near) & (h[2] <= far) & (u >= 0.0) & (u < wf) & (v >= 0.0) & (v < hf);
        let (u, v) = if inside { (u, v) } else { (0.0, 0.0) };
        // SAFETY: u and v are in [0, width) and [0, height), so they truncate (= floor) to an i32.
        let (ui, vi) = unsafe { (u.to_int_unchecked::<i32>(), v.to_int_unchecked::<i32>()) };
        let pixel = (vi as u32).wrapping_mul(width).wrapping_add(ui as u32);
        pixels[j] = if inside { pixel } else { NO_PIXEL };
        depths[j] = h[2];
        any |= inside;
    }
    any
}

/// Whether point `i` (at world position `p`) faces the camera closely enough.
#[inline]
fn faces_camera(scan: &PreparedScan, i: usize, p: &[f32; 3], f: &Frustum) -> bool {
    let n = scan.attrs[i].normal;
    if n == [0, 0, 0] {
        return f.keep_without_normal;
    }
    let c = f.camera_center_world;
    let to_camera = [c[0] - p[0], c[1] - p[1], c[2] - p[2]];
    let dot = n[0] as f32 * to_camera[0] + n[1] as f32 * to_camera[1] + n[2] as f32 * to_camera[2];
    let cos = f.backface_cos.unwrap_or(0.0);
    if cos == 0.0 {
        return dot > 0.0;
    }
    let dist = (to_camera[0] * to_camera[0] + to_camera[1] * to_camera[1] + to_camera[2] * to_camera[2]).sqrt();
    dot > cos * dist * NORMAL_SCALE
}

/// Renders `scans` from `camera_from_world`: one pixel per point, nearest depth wins, holes stay
/// invalid. With more than one scan (or [`BackfaceCulling::Always`]) back-facing points are dropped
/// first, and (per [`RenderConfig::occlusion`]) winners hidden behind another point's surface
/// splat are dropped. Single-threaded; render many candidates in parallel.
pub fn render(
    scans: &[&PreparedScan],
    camera_from_world: &Iso3,
    k: &Intrinsics,
    cfg: &RenderConfig,
) -> Result<Render, GeomError> {
    cfg.validate()?;
    let cull = match cfg.backface_culling {
        BackfaceCulling::Never => false,
        BackfaceCulling::MultiScan => scans.len() > 1,
        BackfaceCulling::Always => true,
    };
    let opts = RasterOptions {
        min_depth_m: cfg.min_depth_m,
        max_depth_m: cfg.max_depth_m,
        backface_cos: cull.then(|| cfg.max_backface_angle_deg.to_radians().cos()),
        keep_points_without_normal: cfg.keep_points_without_normal,
        projection: cfg.projection,
    };
    let per_scan = scans.len() > 1 && cfg.merge != MergeRule::Nearest;
    let (mut zb, own) = rasterize_scans(scans, camera_from_world, k, &opts, per_scan)?;
    let (occlude, fill) = (cfg.occlusion.applies(scans.len()), cfg.fill_holes.applies(scans.len()));
    let splats = (occlude || fill).then(|| occluder_depth(scans, camera_from_world, k, &opts, cfg, &zb, fill));
    if let Some((occluders, _)) = splats.as_ref().filter(|_| occlude) {
        drop_occluded(&mut zb, occluders, cfg);
    }
    if per_scan {
        choose_merged(&mut zb, &own, scans, cfg);
    }
    if let Some((occluders, splat_ids)) = splats.as_ref().filter(|_| fill) {
        for ((key, &d), &id) in zb.keys.iter_mut().zip(occluders).zip(splat_ids) {
            if *key == EMPTY_KEY && id != u32::MAX && d.is_finite() && d > 0.0 {
                *key = ((d.to_bits() as u64) << 32) | id as u64;
            }
        }
    }
    Ok(resolve(&zb, scans, camera_from_world))
}

/// Where the merged z-buffer `zb` shows a front surface, hands the pixel to the scan that
/// [`RenderConfig::merge`] prefers among those whose own nearest point (`own[s]`) lies within the
/// merge margin of it.
fn choose_merged(zb: &mut ZBuffer, own: &[Vec<u64>], scans: &[&PreparedScan], cfg: &RenderConfig) {
    let (mm, mr) = (cfg.merge_margin_m as f32, cfg.merge_margin_rel as f32);
    let centres: Vec<[f32; 3]> = scans.iter().map(|s| s.center().coords.map(|c| c as f32).into()).collect();
    for (i, key) in zb.keys.iter_mut().enumerate() {
        if *key == EMPTY_KEY {
            continue;
        }
        let front = f32::from_bits((*key >> 32) as u32);
        let limit = occlusion_limit(front, mm, mr);
        let sees = |s: usize| {
            let k = own[s][i];
            k != EMPTY_KEY && f32::from_bits((k >> 32) as u32) <= limit
        };
        match cfg.merge {
            MergeRule::Nearest => {}
            MergeRule::OwnFirst => {
                if sees(0) {
                    *key = own[0][i];
                }
            }
            MergeRule::BestView => {
                let mut best: Option<(f32, u64)> = None;
                for s in (0..scans.len()).filter(|&s| sees(s)) {
                    let k = own[s][i];
                    let j = (k as u32 - zb.offsets[s]) as usize;
                    let q = sampling_density(scans[s], j, &centres[s]);
                    if best.is_none_or(|(b, _)| q > b) {
                        best = Some((q, k));
                    }
                }
                if let Some((_, k)) = best {
                    *key = k;
                }
            }
        }
    }
}

/// How densely scan `scan`'s scanner (at `centre`) samples the surface at its point `i`:
/// `cos θ / ρ²`, θ between the point's normal and its direction to the scanner, ρ the distance;
/// 0 for a point without normal or seen from behind.
fn sampling_density(scan: &PreparedScan, i: usize, centre: &[f32; 3]) -> f32 {
    let n = scan.attrs[i].normal;
    if n == [0, 0, 0] {
        return 0.0;
    }
    let p = scan.point_world(i);
    let d = [centre[0] - p[0], centre[1] - p[1], centre[2] - p[2]];
    let rho2 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).max(1e-12);
    let cos = (n[0] as f32 * d[0] + n[1] as f32 * d[1] + n[2] as f32 * d[2]) / (NORMAL_SCALE * rho2.sqrt());
    cos.max(0.0) / rho2
}

/// A chunk of points as the occluder pass sees them, computed branch-free so that it vectorises,
/// with the pass's arithmetic operation for operation: camera-frame x, y, z; `u = fx·x / z + cx + ½`
/// (alike for v); the splat radius r; its half-extents in pixels `⌈f·r/(z − r)⌉` capped at
/// `max_half` (the cap where z ≤ 2r); the point's pixel ⌊u⌋, ⌊v⌋; and the occlusion limit of the
/// nearest depth its splat can write (see [`occluder_depth`]).
struct SplatChunk {
    x: [f32; CHUNK],
    y: [f32; CHUNK],
    z: [f32; CHUNK],
    r: [f32; CHUNK],
    limit: [f32; CHUNK],
    /// Half-extents of the splat in pixels.
    hu: [i32; CHUNK],
    hv: [i32; CHUNK],
    /// The point's pixel.
    pu: [i32; CHUNK],
    pv: [i32; CHUNK],
    /// In the depth range and within `max_half` pixels of the image.
    inside: [bool; CHUNK],
}

impl Default for SplatChunk {
    fn default() -> Self {
        SplatChunk {
            x: [0.0; CHUNK],
            y: [0.0; CHUNK],
            z: [0.0; CHUNK],
            r: [0.0; CHUNK],
            limit: [0.0; CHUNK],
            hu: [0; CHUNK],
            hv: [0; CHUNK],
            pu: [0; CHUNK],
            pv: [0; CHUNK],
            inside: [false; CHUNK],
        }
    }
}

/// What [`SplatChunk::project`] needs besides the frustum.
struct SplatParams {
    max_half: f32,
    radius_scale: f32,
    tolerance_m: f32,
    tolerance_rel: f32,
}

impl SplatChunk {
    /// Fills the chunk from up to [`CHUNK`] points (`spacing` theirs); false when none is inside.
    /// With AVX2 where the CPU has it (the same IEEE operations lane by lane, no fused
    /// multiply-adds: the same bits), baseline SIMD otherwise.
    #[inline(always)]
    fn project(&mut self, pts: [&[f32]; 4], f: &Frustum, sp: &SplatParams) -> bool {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.project_avx2(pts, f, sp) };
        }
        self.project_body(pts, f, sp)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn project_avx2(&mut self, pts: [&[f32]; 4], f: &Frustum, sp: &SplatParams) -> bool {
        self.project_body(pts, f, sp)
    }

    /// Branch-free over structure-of-arrays outputs, so that it vectorises.
    #[inline(always)]
    fn project_body(&mut self, pts: [&[f32]; 4], f: &Frustum, sp: &SplatParams) -> bool {
        let [xs, ys, zs, spacing] = pts;
        let [r0, r1, r2, r3, r4, r5, r6, r7, r8] = f.r;
        let [t0, t1, t2] = f.t;
        let max_half = sp.max_half;
        let (u_hi, v_hi) = (f.width_f + max_half, f.height_f + max_half);
        let n = xs.len().min(ys.len()).min(zs.len()).min(spacing.len()).min(CHUNK);
        let mut any = false;
        for j in 0..n {
            let (px, py, pz) = (xs[j], ys[j], zs[j]);
            let z = r6 * px + r7 * py + r8 * pz + t2;
            let x = r0 * px + r1 * py + r2 * pz + t0;
            let y = r3 * px + r4 * py + r5 * pz + t1;
            let u = f.fx * x / z + f.cx_half;
            let v = f.fy * y / z + f.cy_half;
            let inside = (z > f.near) & (z <= f.far) & (u > -max_half) & (u < u_hi) & (v > -max_half) & (v < v_hi);
            let r = sp.radius_scale * spacing[j];
            // The disc's image lies within f·r/(z − r) of the point's (the nearest it can come).
            let reach = if z > 2.0 * r { r / (z - r) } else { f32::INFINITY };
            let (hu, hv) = (ceil_capped(f.fx * reach, max_half), ceil_capped(f.fy * reach, max_half));
            // Only inside points' pixels are used; the others are kept in range for the
            // conversion.
            let (u, v) = if inside { (u, v) } else { (0.0, 0.0) };
            // Every depth the splat writes is at least z − r (|t − z| ≤ |X − P| ≤ r), less a
            // generous allowance for the f32 rounding of t and of the distance test.
            let t_min = (z - r) - (SPLAT_DEPTH_SLACK_REL * (z.abs() + r) + SPLAT_DEPTH_SLACK_M);
            self.limit[j] = occlusion_limit(t_min, sp.tolerance_m, sp.tolerance_rel);
            (self.x[j], self.y[j], self.z[j], self.r[j], self.inside[j]) = (x, y, z, r, inside);
            (self.hu[j], self.hv[j], self.pu[j], self.pv[j]) = (hu, hv, floor_small(u), floor_small(v));
            any |= inside;
        }
        any
    }
}

/// Largest magnitude [`ceil_capped`] and [`floor_small`] convert exactly (2²⁴).
const SMALL_INT_F32: f32 = 16_777_216.0;

/// `x.ceil().min(cap) as i32` for a whole `cap` in 0..2²⁴ and `x ≥ −2²⁴`, branch-free and without
/// a libm call. NaN gives the cap, as `f32::min` does.
#[inline(always)]
fn ceil_capped(x: f32, cap: f32) -> i32 {
    let below = x < cap;
    let x = if below { x.max(-SMALL_INT_F32) } else { 0.0 };
    // SAFETY: x is finite and in [−2²⁴, 2²⁴), which an i32 holds.
    let t = unsafe { x.to_int_unchecked::<i32>() };
    let c = t + ((t as f32) < x) as i32;
    if below { c } else { cap as i32 }
}

/// `x.floor() as i32` for |x| ≤ 2²⁴ (pixel coordinates), branch-free and without a libm call.
#[inline(always)]
fn floor_small(x: f32) -> i32 {
    let x = if x.is_nan() { 0.0 } else { x.clamp(-SMALL_INT_F32, SMALL_INT_F32) };
    // SAFETY: x is finite and within ±2²⁴, which an i32 holds.
    let t = unsafe { x.to_int_unchecked::<i32>() };
    t - ((t as f32) > x) as i32
}

/// Per pixel, the nearest depth of any point's surface splat: a disc of radius
/// `occlusion_splat_radius · spacing` around the point in its tangent plane (in the view plane
/// where it has no normal), rasterised exactly within at most `occlusion_max_splat_px` pixels of
/// the point. Points are filtered as in the projection pass (frustum, depth range, back faces);
/// `INFINITY` where no splat lands.
///
/// Only what [`drop_occluded`] decides from it is computed exactly: a point whose splat cannot
/// hide any winner of the z-buffer `zb` under it (the nearest depth its disc can write still
/// leaves every winner in its splat's tiles within the tolerance) is skipped. Since the tolerance
/// test is monotone in the occluder depth, the decisions, and so the render, are the same as with
/// every point splatted; the depths of pixels no decision depends on may stay larger.
///
/// With `fill`, empty pixels count as having a winner infinitely deep (so every splat reaching
/// them is drawn) and the second result holds, per pixel, the global id of the point whose splat
/// wrote the depth (`u32::MAX` where none); without, it is empty.
fn occluder_depth(
    scans: &[&PreparedScan],
    camera_from_world: &Iso3,
    k: &Intrinsics,
    opts: &RasterOptions,
    cfg: &RenderConfig,
    zb: &ZBuffer,
    fill: bool,
) -> (Vec<f32>, Vec<u32>) {
    let (tm, tr) = (cfg.occlusion_tolerance_m as f32, cfg.occlusion_tolerance_rel as f32);
    let tiles = WinnerTiles::new(zb, fill, cfg.occlusion_max_splat_px);
    let mut ids = if fill { vec![u32::MAX; k.width * k.height] } else { Vec::new() };
    // Points up to a largest splat outside the image still cover pixels inside.
    let f = Frustum::with_margin(camera_from_world, k, opts, cfg.occlusion_max_splat_px as f64 + CULL_MARGIN_PX);
    let (w, h) = (k.width as i64, k.height as i64);
    let mut out = vec![f32::INFINITY; k.width * k.height];
    let [r0, r1, r2, r3, r4, r5, r6, r7, r8] = f.r;
    let _ = f.t;
    let (cx, cy) = (k.cx as f32, k.cy as f32);
    let radius_scale = cfg.occlusion_splat_radius as f32;
    let max_half = cfg.occlusion_max_splat_px as f32;
    let mut cam = SplatChunk::default();
    let sp = SplatParams { max_half, radius_scale, tolerance_m: tm, tolerance_rel: tr };
    for (s, scan) in scans.iter().enumerate() {
        let first_id = zb.offsets[s];
        let mut world: [Vec<f32>; 3] = Default::default();
        for block in &scan.blocks {
            if !f.block_visible(block) || f.block_splats_skipped(block, &sp, &tiles) {
                continue;
            }
            let (start, end) = (block.start as usize, block.end as usize);
            for c0 in (start..end).step_by(CHUNK) {
                let c1 = (c0 + CHUNK).min(end);
                let [xs, ys, zs] = scan.world_coordinates_in(block, c0..c1, &mut world);
                if !cam.project([xs, ys, zs, &scan.spacing[c0..c1]], &f, &sp) {
                    continue;
                }
                for j in 0..c1 - c0 {
                    if !cam.inside[j] {
                        continue;
                    }
                    let i = c0 + j;
                    let (x, y, z, r, limit) = (cam.x[j], cam.y[j], cam.z[j], cam.r[j], cam.limit[j]);
                    let [hu, hv, pu, pv] = [cam.hu[j], cam.hv[j], cam.pu[j], cam.pv[j]].map(i64::from);
                    let (b0, b1) = ((pv - hv).max(0), (pv + hv).min(h - 1));
                    let (a0, a1) = ((pu - hu).max(0), (pu + hu).min(w - 1));
                    if b0 > b1 || a0 > a1 {
                        continue;
                    }
                    // The disc of radius r around the point in its tangent plane n·X = n·P (camera
                    // frame; the view plane z = const where the point has no normal). Along the ray
                    // of pixel (a, b), X = t·d with d = ((a − cx)/fx, (b − cy)/fy, 1); the pixel is
                    // covered where t > near and |X − P| ≤ r. Skipped when nothing it writes can
                    // hide a winner of its tiles.
                    if limit >= tiles.max_depth(a0, a1, b0, b1) {
                        continue;
                    }
                    if f.backface_cos.is_some() && !faces_camera(scan, i, &[xs[j], ys[j], zs[j]], &f) {
                        continue;
                    }
                    let n = scan.attrs[i].normal;
                    let nc = if n == [0, 0, 0] {
                        [0.0, 0.0, 1.0]
                    } else {
                        let n = n.map(|c| c as f32);
                        [
                            r0 * n[0] + r1 * n[1] + r2 * n[2],
                            r3 * n[0] + r4 * n[1] + r5 * n[2],
                            r6 * n[0] + r7 * n[1] + r8 * n[2],
                        ]
                    };
                    let np = nc[0] * x + nc[1] * y + nc[2] * z;
                    let r2 = r * r;
                    for b in b0..=b1 {
                        // A row whose every pixel the test below skips: skipped as a whole (a
                        // branch-free scan of its winners first).
                        let row = &tiles.winner_depth[(b * w + a0) as usize..=(b * w + a1) as usize];
                        if row.iter().fold(true, |all, &d| all & (limit >= d)) {
                            continue;
                        }
                        let dy = (b as f32 - cy) / f.fy;
                        for a in a0..=a1 {
                            let pixel = (b * w + a) as usize;
                            // Nothing this splat writes here can hide the pixel's winner (or it has
                            // none): no decision depends on the write.
                            if limit >= tiles.winner_depth[pixel] {
                                continue;
                            }
                            let cell = &mut out[pixel];
                            if a == pu && b == pv {
                                // The point's own pixel: its own depth, whatever the disc.
                                if fill && z < *cell {
                                    ids[pixel] = first_id + i as u32;
                                }
                                *cell = cell.min(z);
                                continue;
                            }
                            let dx = (a as f32 - cx) / f.fx;
                            let t = np / (nc[0] * dx + nc[1] * dy + nc[2]);
                            if !(t > f.near && t < *cell) {
                                continue;
                            }
                            let e = [t * dx - x, t * dy - y, t - z];
                            if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] <= r2 {
                                *cell = t;
                                if fill {
                                    ids[pixel] = first_id + i as u32;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    (out, ids)
}

/// Empties the z-buffer cells whose winner lies deeper than the occluder depth allows (every other
/// point of such a cell is deeper still).
fn drop_occluded(zb: &mut ZBuffer, occluders: &[f32], cfg: &RenderConfig) {
    let (tm, tr) = (cfg.occlusion_tolerance_m as f32, cfg.occlusion_tolerance_rel as f32);
    for (key, &d) in zb.keys.iter_mut().zip(occluders) {
        if *key == EMPTY_KEY {
            continue;
        }
        let z = f32::from_bits((*key >> 32) as u32);
        if z > occlusion_limit(d, tm, tr) {
            *key = EMPTY_KEY;
        }
    }
}

/// The deepest a winner may lie behind occluder depth `d` and stay: `d + tm + tr·d` in f32, in
/// this order. Non-decreasing in `d` (every f32 operation rounds monotonically and tm, tr ≥ 0),
/// which lets [`occluder_depth`] skip splats that cannot lower it below any winner.
#[inline]
fn occlusion_limit(d: f32, tm: f32, tr: f32) -> f32 {
    d + tm + tr * d
}

/// Relative and absolute (metres) allowance for f32 rounding in the lower bound of a splat's
/// depths (see [`occluder_depth`]); a hundred times the rounding, and tiny next to any tolerance.
const SPLAT_DEPTH_SLACK_REL: f32 = 1e-5;
const SPLAT_DEPTH_SLACK_M: f32 = 1e-6;

/// Nearest camera depth (metres) of a block's box for [`Frustum::block_splats_skipped`] to bound
/// its splats.
const BLOCK_SPLAT_MIN_DEPTH_M: f64 = 0.1;

/// Side, in pixels, of the square tiles of [`WinnerTiles`].
const WINNER_TILE: usize = 8;

/// The z-buffer winners' depths per pixel and the deepest per square tile of the image (−∞ where
/// a pixel or tile has none), with the deepest over every run of 2^kx × 2^ky tiles (a sparse table,
/// kx, ky up to what a splat's rectangle spans), so the deepest over a splat's tiles takes four
/// lookups. The depths are never NaN, so the maximum of a set is one value whatever the order or
/// overlap of the runs it is taken over.
struct WinnerTiles {
    winner_depth: Vec<f32>,
    tiles_w: usize,
    tiles_h: usize,
    /// Largest kx and ky stored.
    levels: usize,
    /// `runs[ky * (levels + 1) + kx][ty * tiles_w + tx]`: the deepest winner of tiles
    /// `tx..tx + 2^kx` × `ty..ty + 2^ky` (entries whose run leaves the tile grid unused).
    runs: Vec<Vec<f32>>,
}

impl WinnerTiles {
    /// `empty_deepest`: an empty pixel counts as a winner at +∞ (every splat there matters, for
    /// hole filling) instead of −∞ (none does). `max_half`: the largest splat half-width, pixels.
    fn new(zb: &ZBuffer, empty_deepest: bool, max_half: usize) -> WinnerTiles {
        let empty = if empty_deepest { f32::INFINITY } else { f32::NEG_INFINITY };
        let winner_depth: Vec<f32> = zb
            .keys
            .iter()
            .map(|&key| if key == EMPTY_KEY { empty } else { f32::from_bits((key >> 32) as u32) })
            .collect();
        let tiles_w = zb.width.div_ceil(WINNER_TILE);
        let tiles_h = zb.height.div_ceil(WINNER_TILE);
        let mut max = vec![f32::NEG_INFINITY; tiles_w * tiles_h];
        for (y, row) in winner_depth.chunks_exact(zb.width).enumerate() {
            let tile_row = &mut max[y / WINNER_TILE * tiles_w..(y / WINNER_TILE + 1) * tiles_w];
            for (x, &d) in row.iter().enumerate() {
                let m = &mut tile_row[x / WINNER_TILE];
                *m = m.max(d);
            }
        }
        // A splat's rectangle spans at most this many tiles along either axis.
        let span = (2 * max_half + 1).div_ceil(WINNER_TILE) + 1;
        let levels = span.min(tiles_w.max(tiles_h)).ilog2() as usize;
        let n = levels + 1;
        let mut runs: Vec<Vec<f32>> = Vec::with_capacity(n * n);
        for ky in 0..n {
            for kx in 0..n {
                let level = if ky == 0 && kx == 0 {
                    std::mem::take(&mut max)
                } else if ky == 0 {
                    // Two runs of 2^(kx−1) tiles side by side.
                    let (prev, half) = (&runs[kx - 1], 1 << (kx - 1));
                    let mut level = vec![f32::NEG_INFINITY; tiles_w * tiles_h];
                    for ty in 0..tiles_h {
                        for tx in 0..tiles_w.saturating_sub(2 * half - 1) {
                            let i = ty * tiles_w + tx;
                            level[i] = prev[i].max(prev[i + half]);
                        }
                    }
                    level
                } else {
                    // Two runs of 2^(ky−1) tile rows one above the other.
                    let (prev, half) = (&runs[(ky - 1) * n + kx], 1 << (ky - 1));
                    let mut level = vec![f32::NEG_INFINITY; tiles_w * tiles_h];
                    for ty in 0..tiles_h.saturating_sub(2 * half - 1) {
                        for tx in 0..tiles_w {
                            let i = ty * tiles_w + tx;
                            level[i] = prev[i].max(prev[i + half * tiles_w]);
                        }
                    }
                    level
                };
                runs.push(level);
            }
        }
        WinnerTiles { winner_depth, tiles_w, tiles_h, levels, runs }
    }

    /// The deepest winner of the tiles meeting pixels `a0..=a1` × `b0..=b1` (all in the image).
    fn max_depth(&self, a0: i64, a1: i64, b0: i64, b1: i64) -> f32 {
        let (tx0, tx1) = (a0 as usize / WINNER_TILE, a1 as usize / WINNER_TILE);
        let (ty0, ty1) = (b0 as usize / WINNER_TILE, b1 as usize / WINNER_TILE);
        debug_assert!(tx1 < self.tiles_w && ty1 < self.tiles_h);
        // Runs of 2^k tiles covering `t0..=t1`: from t0 on by 2^k, and one ending at t1.
        let starts = |t0: usize, t1: usize| {
            let k = ((t1 - t0 + 1).ilog2() as usize).min(self.levels);
            let last = t1 + 1 - (1 << k);
            (k, (t0..last).step_by(1 << k).chain(std::iter::once(last)))
        };
        let (kx, xs) = starts(tx0, tx1);
        let (ky, ys) = starts(ty0, ty1);
        let level = &self.runs[ky * (self.levels + 1) + kx];
        let mut m = f32::NEG_INFINITY;
        for ty in ys {
            for tx in xs.clone() {
                m = m.max(level[ty * self.tiles_w + tx]);
            }
        }
        m
    }
}

/// How many pixels ahead [`resolve`] prefetches a winner's attributes.
const PREFETCH_PIXELS: usize = 32;

/// A hint to bring `x` into the cache; no effect on results.
#[inline(always)]
fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults nor changes memory, whatever the address; SSE is part of the
    // x86-64 baseline.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>((x as *const T).cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Gathers the winners' attributes into the output grids.
fn resolve(zb: &ZBuffer, scans: &[&PreparedScan], camera_from_world: &Iso3) -> Render {
    let (w, h) = (zb.width, zb.height);
    let mut out = Render {
        depth: Grid::filled(w, h, 1, f32::NAN),
        rgb: Grid::filled(w, h, 3, 0u8),
        normals: Grid::filled(w, h, 3, f32::NAN),
        labels: Grid::filled(w, h, 1, 0u16),
        source_scan: Grid::filled(w, h, 1, NO_SOURCE),
        valid: Grid::filled(w, h, 1, false),
    };
    let m = camera_from_world.rotation.to_rotation_matrix();
    // Dequantise with the rotation: a rotated fixed-point unit normal keeps its length (to 1e-4).
    let r: [f32; 9] = std::array::from_fn(|i| m[(i / 3, i % 3)] as f32 / NORMAL_SCALE);
    let locate = |id: u32| {
        let s = if zb.offsets.len() == 1 { 0 } else { zb.offsets.partition_point(|&o| o <= id) - 1 };
        (s, (id - zb.offsets[s]) as usize)
    };
    for (i, &key) in zb.keys.iter().enumerate() {
        if let Some(&ahead) = zb.keys.get(i + PREFETCH_PIXELS)
            && ahead != EMPTY_KEY
        {
            let (s, j) = locate(ahead as u32);
            if let Some(a) = scans[s].attrs.get(j) {
                prefetch(a);
            }
        }
        if key == EMPTY_KEY {
            continue;
        }
        let (s, j) = locate(key as u32);
        let scan = scans[s];
        out.depth.data[i] = f32::from_bits((key >> 32) as u32);
        out.valid.data[i] = true;
        out.source_scan.data[i] = s as u16;
        let a = &scan.attrs[j];
        out.rgb.data[i * 3..i * 3 + 3].copy_from_slice(&a.rgb);
        out.labels.data[i] = a.label as u16;
        if a.normal != [0, 0, 0] {
            let n = a.normal.map(|c| c as f32);
            let v: [f32; 3] = std::array::from_fn(|a| r[a * 3] * n[0] + r[a * 3 + 1] * n[1] + r[a * 3 + 2] * n[2]);
            out.normals.data[i * 3..i * 3 + 3].copy_from_slice(&v);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_roundings_match_std() {
        let mut values = vec![0.0f32, -0.0, 0.5, 1.0, 1.5, -0.5, -1.0, -1.5, 15.999, 16.0, 16.001, 503.999, 1e-30];
        values.extend((0..20_000).map(|i| (i as f32 - 10_000.0) * 0.0137));
        for &x in &values {
            assert_eq!(floor_small(x), x.floor() as i32, "floor {x}");
            if x >= -SMALL_INT_F32 {
                assert_eq!(ceil_capped(x, 16.0), x.ceil().min(16.0) as i32, "ceil {x}");
            }
        }
        for x in [f32::INFINITY, f32::NAN, 1e30] {
            assert_eq!(ceil_capped(x, 16.0), x.ceil().min(16.0) as i32, "ceil {x}");
        }
    }

    #[test]
    fn occlusion_limit_is_monotone() {
        let (tm, tr) = (0.05f32, 0.03f32);
        let mut prev = f32::NEG_INFINITY;
        for i in 0..100_000 {
            let d = i as f32 * 1e-4;
            let l = occlusion_limit(d, tm, tr);
            assert!(l >= prev);
            prev = l;
        }
    }
}
