//! Scans prepared for rendering: points moved to the world frame once, grouped in blocks of the
//! scanner grid with a bounding sphere and box each, so a render culls whole blocks outside its
//! frustum.

use nalgebra::{Point3, Vector3};
use rp_core::{Grid, Iso3};

use crate::render_config::{Projection, RenderConfig};
use crate::{GeomError, check_pose, xyz_channels};

/// Scale of the signed 16-bit fixed-point normals (`n · NORMAL_SCALE`, rounded).
pub const NORMAL_SCALE: f32 = i16::MAX as f32;

/// What a render reads of a winning point (12 bytes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PointAttrs {
    /// World-frame unit normal in fixed point; `[0, 0, 0]` where the scan has no normal.
    pub normal: [i16; 3],
    /// ADE20K label, 0 where the scan has none.
    pub label: u16,
    pub rgb: [u8; 3],
}

/// A rectangle of the scanner grid: its points are `start..end` of the prepared arrays, all inside
/// the sphere of `radius` around `center` and inside the axis-aligned box `lo..=hi` (world frame,
/// metres; the box is the exact bounds of the stored `f32` coordinates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    pub start: u32,
    pub end: u32,
    pub center: [f32; 3],
    pub radius: f32,
    pub lo: [f32; 3],
    pub hi: [f32; 3],
    /// The largest sampling spacing of its points (see [`PreparedScan::spacing`]).
    pub max_spacing: f32,
}

/// A scan ready to be rendered many times. Valid points only, in block-major scanner order (blocks
/// row by row over the grid, points row by row inside a block); structure-of-arrays (one array per
/// coordinate) so the hot projection loop streams 12 bytes per point in vector registers and
/// touches attributes only for z-buffer candidates.
#[derive(Clone, Debug)]
pub struct PreparedScan {
    world_from_scan: Iso3,
    rows: usize,
    cols: usize,
    block_size: usize,
    /// World-frame coordinates `[x, y, z]`, one array each.
    pub(crate) xyz_world: [Vec<f32>; 3],
    /// Scan-frame coordinates `[x, y, z]` in the same order, kept only for
    /// [`Projection::F64`], which recomputes the world points from them in `f64`.
    pub(crate) xyz_scan: Option<[Vec<f32>; 3]>,
    /// Per-point attributes, packed so a z-buffer winner costs one cache access.
    pub(crate) attrs: Vec<PointAttrs>,
    /// Per-point sampling spacing on the surface, metres (distance to the nearest grid neighbours,
    /// see [`grid_spacing`]); 0 where the point has no valid neighbour. Sizes the occlusion splats.
    pub(crate) spacing: Vec<f32>,
    pub(crate) blocks: Vec<Block>,
}

impl PreparedScan {
    /// Prepares a scan: `xyz` and `normals` are `rows × cols × 3` in the scan frame (NaN = none),
    /// `rgb` the same shape in `u8`, `labels` one ADE20K id per grid cell if any.
    pub fn new(
        xyz: &Grid<f32>,
        rgb: &Grid<u8>,
        normals: &Grid<f32>,
        labels: Option<&[u16]>,
        world_from_scan: &Iso3,
        cfg: &RenderConfig,
    ) -> Result<PreparedScan, GeomError> {
        cfg.validate()?;
        check_pose(world_from_scan)?;
        xyz_channels(xyz, "scan xyz")?;
        let (rows, cols) = (xyz.height, xyz.width);
        let shape = |what, w: usize, h: usize, c: usize, len: usize| {
            if w != cols || h != rows || c != 3 || len != rows * cols * 3 {
                return Err(GeomError::Shape {
                    what,
                    expected: format!("{rows}x{cols}x3"),
                    got: format!("{h}x{w}x{c} ({len} values)"),
                });
            }
            Ok(())
        };
        shape("scan rgb", rgb.width, rgb.height, rgb.channels, rgb.data.len())?;
        shape("scan normals", normals.width, normals.height, normals.channels, normals.data.len())?;
        if let Some(l) = labels
            && l.len() != rows * cols
        {
            return Err(GeomError::Shape {
                what: "scan labels",
                expected: format!("{} labels", rows * cols),
                got: format!("{}", l.len()),
            });
        }
        let valid = xyz.data.chunks_exact(3).filter(|p| p.iter().all(|v| v.is_finite())).count();
        if valid == 0 {
            return Err(GeomError::EmptyScan);
        }
        if valid >= u32::MAX as usize {
            return Err(GeomError::TooManyPoints(valid));
        }
        let m = world_from_scan.to_homogeneous();
        let rot = m.fixed_view::<3, 3>(0, 0).into_owned();
        let t = m.fixed_view::<3, 1>(0, 3).into_owned();
        let bs = cfg.block_size_cells;
        let spacing = grid_spacing(xyz);
        let mut out = PreparedScan {
            world_from_scan: *world_from_scan,
            rows,
            cols,
            block_size: bs,
            xyz_world: std::array::from_fn(|_| Vec::with_capacity(valid)),
            xyz_scan: (cfg.projection == Projection::F64).then(|| std::array::from_fn(|_| Vec::with_capacity(valid))),
            attrs: Vec::with_capacity(valid),
            spacing: Vec::with_capacity(valid),
            blocks: Vec::with_capacity(rows.div_ceil(bs) * cols.div_ceil(bs)),
        };
        let mut block_points: Vec<Vector3<f64>> = Vec::with_capacity(bs.min(rows) * bs.min(cols));
        for r0 in (0..rows).step_by(bs) {
            for c0 in (0..cols).step_by(bs) {
                block_points.clear();
                let start = out.len();
                for r in r0..(r0 + bs).min(rows) {
                    for c in c0..(c0 + bs).min(cols) {
                        let i = r * cols + c;
                        let p = &xyz.data[i * 3..i * 3 + 3];
                        if !p.iter().all(|v| v.is_finite()) {
                            continue;
                        }
                        let pw = rot * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + t;
                        block_points.push(pw);
                        for (a, v) in out.xyz_world.iter_mut().zip([pw.x, pw.y, pw.z]) {
                            a.push(v as f32);
                        }
                        if let Some(scan) = &mut out.xyz_scan {
                            for (a, &v) in scan.iter_mut().zip(p) {
                                a.push(v);
                            }
                        }
                        out.spacing.push(spacing[i]);
                        let n = &normals.data[i * 3..i * 3 + 3];
                        out.attrs.push(PointAttrs {
                            normal: quantize_normal(&rot, n),
                            label: labels.map_or(rp_core::ade20k::UNLABELLED, |l| l[i]),
                            rgb: [rgb.data[i * 3], rgb.data[i * 3 + 1], rgb.data[i * 3 + 2]],
                        });
                    }
                }
                if block_points.is_empty() {
                    continue;
                }
                let end = out.len();
                let mut block = bounding_block(&block_points, start as u32, end as u32);
                for a in 0..3 {
                    let c = &out.xyz_world[a][start..end];
                    block.lo[a] = c.iter().copied().fold(f32::INFINITY, f32::min);
                    block.hi[a] = c.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                }
                block.max_spacing = out.spacing[start..end].iter().copied().fold(0.0, f32::max);
                out.blocks.push(block);
            }
        }
        Ok(out)
    }

    /// Scan frame → world frame.
    pub fn world_from_scan(&self) -> &Iso3 {
        &self.world_from_scan
    }

    /// The scanner position in the world frame.
    pub fn center(&self) -> Point3<f64> {
        self.world_from_scan.transform_point(&Point3::origin())
    }

    /// Number of valid points.
    pub fn len(&self) -> usize {
        self.xyz_world[0].len()
    }

    /// Never true: a prepared scan has at least one point.
    pub fn is_empty(&self) -> bool {
        self.xyz_world[0].is_empty()
    }

    /// `(rows, cols)` of the scanner grid.
    pub fn grid_shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Side of the square grid blocks.
    pub fn block_size(&self) -> usize {
        self.block_size
    }

    /// The non-empty blocks, in grid order.
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// World-frame point `i` (storage order).
    pub fn point_world(&self, i: usize) -> [f32; 3] {
        [self.xyz_world[0][i], self.xyz_world[1][i], self.xyz_world[2][i]]
    }

    /// World-frame points in storage (block-major) order.
    pub fn points_world(&self) -> impl ExactSizeIterator<Item = [f32; 3]> + '_ {
        (0..self.len()).map(|i| self.point_world(i))
    }

    /// The world-frame coordinate arrays `[x, y, z]` in storage order.
    pub fn coordinates_world(&self) -> [&[f32]; 3] {
        [&self.xyz_world[0], &self.xyz_world[1], &self.xyz_world[2]]
    }

    /// The scan-frame coordinate arrays `[x, y, z]` in storage order, if the scan was prepared for
    /// [`Projection::F64`].
    pub fn coordinates_scan(&self) -> Option<[&[f32]; 3]> {
        self.xyz_scan.as_ref().map(|[x, y, z]| [x.as_slice(), y.as_slice(), z.as_slice()])
    }

    /// Per-point surface sampling spacing (metres) in storage order, 0 where unknown.
    pub fn spacing(&self) -> &[f32] {
        &self.spacing
    }

    /// Bytes the prepared scan holds on the heap (what a cache of prepared scans counts).
    pub fn heap_bytes(&self) -> usize {
        let f = std::mem::size_of::<f32>();
        let coords = self.xyz_world.iter().map(|c| c.capacity() * f).sum::<usize>()
            + self.xyz_scan.as_ref().map_or(0, |s| s.iter().map(|c| c.capacity() * f).sum());
        coords
            + self.attrs.capacity() * std::mem::size_of::<PointAttrs>()
            + self.spacing.capacity() * f
            + self.blocks.capacity() * std::mem::size_of::<Block>()
    }

    /// An upper bound of [`PreparedScan::heap_bytes`] for a scan of `valid_points` valid points on
    /// a `rows × cols` grid prepared with `cfg` (step 1), known before anything is loaded, so a
    /// stage can tell whether its cache holds what one item needs.
    pub fn estimated_heap_bytes(rows: usize, cols: usize, valid_points: usize, cfg: &RenderConfig) -> usize {
        let f = std::mem::size_of::<f32>();
        let per_point =
            3 * f + if cfg.projection == Projection::F64 { 3 * f } else { 0 } + std::mem::size_of::<PointAttrs>() + f;
        let bs = cfg.block_size_cells.max(1);
        let blocks = rows.div_ceil(bs) * cols.div_ceil(bs);
        valid_points * per_point + blocks * std::mem::size_of::<Block>()
    }

    /// Bytes of point coordinates a full projection pass streams (the same for either projection).
    pub fn point_bytes(&self) -> usize {
        self.len() * std::mem::size_of::<[f32; 3]>()
    }
}

/// Largest accepted ratio of a point's spacing to the scan's median spacing at the same range:
/// beyond it the neighbours are across a depth discontinuity (or the surface is seen at a grazing
/// angle) and the spacing is clamped, so one stray point cannot make a huge occluder.
const MAX_SPACING_OVER_MEDIAN: f32 = 8.0;

/// Per grid cell of a scan (`rows × cols × 3`, NaN = none): the spacing of the surface samples
/// around the point, `max(horizontal, vertical)` where each is the distance to the nearer of the
/// two grid neighbours in that direction (the nearer one, so a depth discontinuity on one side does
/// not count). Clamped to [`MAX_SPACING_OVER_MEDIAN`] times the scan's median spacing-over-range
/// times the point's range. 0 for cells without a point or without a valid neighbour.
pub(crate) fn grid_spacing(xyz: &Grid<f32>) -> Vec<f32> {
    let (w, h) = (xyz.width, xyz.height);
    let at = |r: usize, c: usize| -> Option<[f32; 3]> {
        let p = &xyz.data[(r * w + c) * 3..(r * w + c) * 3 + 3];
        p.iter().all(|v| v.is_finite()).then(|| [p[0], p[1], p[2]])
    };
    let dist = |a: &[f32; 3], b: Option<[f32; 3]>| {
        b.map(|b| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
    };
    let nearer = |x: Option<f32>, y: Option<f32>| match (x, y) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, y) => x.or(y),
    };
    let mut out = vec![0f32; w * h];
    let mut ratios = Vec::new();
    for r in 0..h {
        for c in 0..w {
            let Some(p) = at(r, c) else { continue };
            let horizontal = nearer(
                (c > 0).then(|| dist(&p, at(r, c - 1))).flatten(),
                (c + 1 < w).then(|| dist(&p, at(r, c + 1))).flatten(),
            );
            let vertical = nearer(
                (r > 0).then(|| dist(&p, at(r - 1, c))).flatten(),
                (r + 1 < h).then(|| dist(&p, at(r + 1, c))).flatten(),
            );
            let s = horizontal.unwrap_or(0.0).max(vertical.unwrap_or(0.0));
            out[r * w + c] = s;
            let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            if s > 0.0 && range > 0.0 {
                ratios.push(s / range);
            }
        }
    }
    if ratios.is_empty() {
        return out;
    }
    let mid = ratios.len() / 2;
    let median = *ratios.select_nth_unstable_by(mid, f32::total_cmp).1;
    for r in 0..h {
        for c in 0..w {
            if let Some(p) = at(r, c) {
                let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                let cap = MAX_SPACING_OVER_MEDIAN * median * range;
                let s = &mut out[r * w + c];
                *s = s.min(cap);
            }
        }
    }
    out
}

/// A scan-frame normal turned into the world frame in 16-bit fixed point; `[0, 0, 0]` if it is not a
/// finite non-zero vector.
fn quantize_normal(rot: &nalgebra::Matrix3<f64>, n: &[f32]) -> [i16; 3] {
    let v = Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
    let len = v.norm();
    if !(len.is_finite() && len > 0.0) {
        return [0; 3];
    }
    let w = rot * v / len * NORMAL_SCALE as f64;
    [w.x.round() as i16, w.y.round() as i16, w.z.round() as i16]
}

/// Sphere around the axis-aligned box of the points; the radius is padded so f32 rounding of
/// the stored points cannot leave them outside.
fn bounding_block(points: &[Vector3<f64>], start: u32, end: u32) -> Block {
    let mut lo = points[0];
    let mut hi = points[0];
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let c = (lo + hi) / 2.0;
    let r = points.iter().map(|p| (p - c).norm()).fold(0.0f64, f64::max);
    let pad = SPHERE_PAD_REL * (c.norm() + r) + SPHERE_PAD_M;
    Block {
        start,
        end,
        center: [c.x as f32, c.y as f32, c.z as f32],
        radius: (r + pad) as f32,
        lo: [0.0; 3],
        hi: [0.0; 3],
        max_spacing: 0.0,
    }
}

/// Relative padding of block spheres (a few f32 ulps of the coordinates).
const SPHERE_PAD_REL: f64 = 1e-6;
/// Absolute padding of block spheres, metres.
const SPHERE_PAD_M: f64 = 1e-6;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{BoxRoom, box_room_normals, box_room_rgb, box_room_scan};

    #[test]
    fn blocks_cover_every_valid_point_inside_their_spheres() {
        let room = BoxRoom::default();
        let mut xyz = box_room_scan(&room, 50, 100);
        // Knock out a few points.
        for i in (0..xyz.data.len()).step_by(37) {
            xyz.data[i] = f32::NAN;
        }
        let normals = box_room_normals(&room, 50, 100);
        let rgb = box_room_rgb(&room, &xyz);
        let pose = Iso3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, 0.2, 0.3));
        let cfg = RenderConfig { block_size_cells: 16, ..Default::default() };
        let s = PreparedScan::new(&xyz, &rgb, &normals, None, &pose, &cfg).unwrap();
        let valid = xyz.data.chunks_exact(3).filter(|p| p.iter().all(|v| v.is_finite())).count();
        assert_eq!(s.len(), valid);
        assert_eq!(s.blocks().len(), 4 * 7);
        let mut next = 0;
        for b in s.blocks() {
            assert_eq!(b.start, next);
            next = b.end;
            for p in s.points_world().skip(b.start as usize).take((b.end - b.start) as usize) {
                let d =
                    ((p[0] - b.center[0]).powi(2) + (p[1] - b.center[1]).powi(2) + (p[2] - b.center[2]).powi(2)).sqrt();
                assert!(d <= b.radius);
                assert!((0..3).all(|a| b.lo[a] <= p[a] && p[a] <= b.hi[a]));
            }
            assert!(s.spacing()[b.start as usize..b.end as usize].iter().all(|&d| d <= b.max_spacing));
        }
        assert_eq!(next as usize, valid);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let room = BoxRoom::default();
        let xyz = box_room_scan(&room, 8, 16);
        let normals = box_room_normals(&room, 8, 16);
        let rgb = box_room_rgb(&room, &xyz);
        let cfg = RenderConfig::default();
        let id = Iso3::identity();
        let empty = Grid::filled(16, 8, 3, f32::NAN);
        assert_eq!(PreparedScan::new(&empty, &rgb, &normals, None, &id, &cfg).unwrap_err(), GeomError::EmptyScan);
        let small_rgb = Grid::filled(16, 7, 3, 0u8);
        assert!(matches!(PreparedScan::new(&xyz, &small_rgb, &normals, None, &id, &cfg), Err(GeomError::Shape { .. })));
        let labels = vec![0u16; 5];
        assert!(matches!(
            PreparedScan::new(&xyz, &rgb, &normals, Some(&labels), &id, &cfg),
            Err(GeomError::Shape { .. })
        ));
        let mut nan_pose = id;
        nan_pose.translation.vector.x = f64::NAN;
        assert_eq!(
            PreparedScan::new(&xyz, &rgb, &normals, None, &nan_pose, &cfg).unwrap_err(),
            GeomError::NonFinitePose
        );
        let bad_cfg = RenderConfig { block_size_cells: 0, ..Default::default() };
        assert!(matches!(PreparedScan::new(&xyz, &rgb, &normals, None, &id, &bad_cfg), Err(GeomError::BadConfig(_))));
    }
}
