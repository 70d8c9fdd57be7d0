//! Scans prepared for rendering: points grouped in blocks of the scanner grid with a bounding
//! sphere and box each, so a render culls whole blocks outside its frustum.
//!
//! A prepared scan holds one set of coordinates: world-frame `f32` for [`Projection::F32`], or the
//! scan-frame `f32` input for [`Projection::F64`] (which recomputes the world points from them in
//! `f64`); the other frame's points, where a pass needs them, are computed from these with the
//! arithmetic the preparation always used, so they are the same bits as if they were stored.
//! Scan-frame points that are exactly a range image's ([`RangeGrid::point`]: a panorama stored as
//! millimetre ranges, as the built-in presets store theirs) are kept as their range and their cell
//! in the block, 4 bytes instead of 12, and computed again where a pass reads them, bit for bit.
//! With 10 bytes of attributes and 4 of sampling spacing a point costs 18 bytes in that form, 26
//! otherwise (40 when both frames were kept and the attributes padded to 12).

use std::borrow::Cow;

use nalgebra::{Matrix3, Point3, Vector3};
use rp_core::{Grid, Iso3, RangeGrid};

use crate::render_config::{Projection, RenderConfig};
use crate::{GeomError, check_pose, xyz_channels};

/// Scale of the signed 16-bit fixed-point normals (`n · NORMAL_SCALE`, rounded).
pub const NORMAL_SCALE: f32 = i16::MAX as f32;

/// What a render reads of a winning point (10 bytes, one cache access).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub(crate) struct PointAttrs {
    /// World-frame unit normal in fixed point; `[0, 0, 0]` where the scan has no normal.
    pub normal: [i16; 3],
    pub rgb: [u8; 3],
    /// ADE20K label (`0..=150`, which a byte holds), 0 where the scan has none.
    pub label: u8,
}

/// A rectangle of the scanner grid: its points are `start..end` of the prepared arrays, all inside
/// the sphere of `radius` around `center` and inside the axis-aligned box `lo..=hi` (world frame,
/// metres; the box is the exact bounds of the world points' `f32` coordinates).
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
    /// The grid row and column of its first cell.
    pub row0: u32,
    pub col0: u32,
}

/// The frame of a prepared scan's stored coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Frame {
    /// World frame, `f32` roundings of the `f64` world points ([`Projection::F32`]).
    World,
    /// Scan frame, the input `f32` values ([`Projection::F64`]).
    Scan,
}

/// How a prepared scan holds its points' coordinates.
#[derive(Clone, Debug)]
pub(crate) enum Coords {
    /// `[x, y, z]` in the scan's [`Frame`], one array each.
    Xyz([Vec<f32>; 3]),
    /// Scan-frame points of a range image: per point its range in millimetres and its cell in its
    /// block (`row << 8 | col` from the block's first cell), the point being
    /// [`RangeGrid::point`] of that cell and range, bit for bit (checked when prepared).
    Range { mm: Vec<u16>, cell: Vec<u16>, grid: RangeGrid },
}

/// Largest block side whose cells [`Coords::Range`] addresses (a byte each for row and column).
const MAX_RANGE_BLOCK: usize = 256;

/// The [`Coords::Range`] cell of grid cell `(row, col)` in a block whose first cell is
/// `(row0, col0)`.
#[inline(always)]
fn cell_in_block(row: usize, col: usize, row0: usize, col0: usize) -> u16 {
    ((row - row0) << 8 | (col - col0)) as u16
}

/// The scan-frame point of a [`Coords::Range`] point: range `mm` in cell `cell` of `block`.
#[inline(always)]
fn range_point(grid: &RangeGrid, block: &Block, cell: u16, mm: u16) -> [f32; 3] {
    let c = cell as usize;
    grid.point(block.row0 as usize + (c >> 8), block.col0 as usize + (c & 0xff), mm)
}

/// How [`PreparedScan::with_storage`] may keep a scan's coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointStorage {
    /// As ranges where every point is a range image's (scan frame, blocks of at most 256 cells a
    /// side), else as `f32` coordinates: what [`PreparedScan::new`] does.
    Auto,
    /// Always three `f32` per point.
    Xyz,
}

/// A scan ready to be rendered many times. Valid points only, in block-major scanner order (blocks
/// row by row over the grid, points row by row inside a block); structure-of-arrays (one array per
/// coordinate) so the hot projection loop streams 12 bytes per point in vector registers and
/// touches attributes only for z-buffer candidates.
#[derive(Clone, Debug)]
pub struct PreparedScan {
    world_from_scan: Iso3,
    /// The rotation and translation of `world_from_scan` as the world points are computed with.
    rot: Matrix3<f64>,
    t: Vector3<f64>,
    rows: usize,
    cols: usize,
    block_size: usize,
    frame: Frame,
    /// The points' coordinates in `frame`.
    pub(crate) coords: Coords,
    /// Per-point attributes, packed so a z-buffer winner costs one cache access.
    pub(crate) attrs: Vec<PointAttrs>,
    /// Per-point sampling spacing on the surface, metres (distance to the nearest grid neighbours,
    /// see [`grid_spacing`]); 0 where the point has no valid neighbour. Sizes the occlusion splats.
    pub(crate) spacing: Vec<f32>,
    pub(crate) blocks: Vec<Block>,
}

/// The world point of scan-frame `p` in `f64`: the one expression every world point comes from.
#[inline(always)]
fn world_f64(rot: &Matrix3<f64>, t: &Vector3<f64>, p: [f32; 3]) -> Vector3<f64> {
    rot * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + t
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
        Self::with_storage(xyz, rgb, normals, labels, world_from_scan, cfg, PointStorage::Auto)
    }

    /// [`PreparedScan::new`] keeping the coordinates as `storage` says (the same renders either
    /// way; [`PointStorage::Xyz`] is for comparing the two).
    pub fn with_storage(
        xyz: &Grid<f32>,
        rgb: &Grid<u8>,
        normals: &Grid<f32>,
        labels: Option<&[u16]>,
        world_from_scan: &Iso3,
        cfg: &RenderConfig,
        storage: PointStorage,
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
        if let Some(&bad) = labels.and_then(|l| l.iter().find(|&&v| v > rp_core::ade20k::NUM_CLASSES)) {
            return Err(GeomError::Shape {
                what: "scan labels",
                expected: format!("ADE20K ids 0..={}", rp_core::ade20k::NUM_CLASSES),
                got: format!("label {bad}"),
            });
        }
        let m = world_from_scan.to_homogeneous();
        let rot = m.fixed_view::<3, 3>(0, 0).into_owned();
        let t = m.fixed_view::<3, 1>(0, 3).into_owned();
        let bs = cfg.block_size_cells;
        let spacing = grid_spacing(xyz);
        let frame = if cfg.projection == Projection::F64 { Frame::Scan } else { Frame::World };
        let may_hold_ranges = storage == PointStorage::Auto && frame == Frame::Scan && bs <= MAX_RANGE_BLOCK;
        let grid_ranges = may_hold_ranges.then(|| RangeGrid::new(rows, cols)).and_then(|grid| {
            let ranges = exact_ranges(xyz, &grid)?;
            Some((grid, ranges))
        });
        let (coords, ranges) = match grid_ranges {
            Some((grid, r)) => {
                (Coords::Range { mm: Vec::with_capacity(valid), cell: Vec::with_capacity(valid), grid }, Some(r))
            }
            None => (Coords::Xyz(std::array::from_fn(|_| Vec::with_capacity(valid))), None),
        };
        let mut out = PreparedScan {
            world_from_scan: *world_from_scan,
            rot,
            t,
            rows,
            cols,
            block_size: bs,
            frame,
            coords,
            attrs: Vec::with_capacity(valid),
            spacing: Vec::with_capacity(valid),
            blocks: Vec::with_capacity(rows.div_ceil(bs) * cols.div_ceil(bs)),
        };
        let mut block_points: Vec<Vector3<f64>> = Vec::with_capacity(bs.min(rows) * bs.min(cols));
        for r0 in (0..rows).step_by(bs) {
            for c0 in (0..cols).step_by(bs) {
                block_points.clear();
                let start = out.len();
                let mut lo = [f32::INFINITY; 3];
                let mut hi = [f32::NEG_INFINITY; 3];
                for r in r0..(r0 + bs).min(rows) {
                    for c in c0..(c0 + bs).min(cols) {
                        let i = r * cols + c;
                        let p = &xyz.data[i * 3..i * 3 + 3];
                        if !p.iter().all(|v| v.is_finite()) {
                            continue;
                        }
                        let pw = world_f64(&rot, &t, [p[0], p[1], p[2]]);
                        block_points.push(pw);
                        let w = [pw.x as f32, pw.y as f32, pw.z as f32];
                        for a in 0..3 {
                            lo[a] = lo[a].min(w[a]);
                            hi[a] = hi[a].max(w[a]);
                        }
                        match (&mut out.coords, &ranges) {
                            (Coords::Range { mm, cell, .. }, Some(ranges)) => {
                                mm.push(ranges[i]);
                                cell.push(cell_in_block(r, c, r0, c0));
                            }
                            (Coords::Xyz(a), _) => {
                                let stored = if frame == Frame::World { w } else { [p[0], p[1], p[2]] };
                                for (a, v) in a.iter_mut().zip(stored) {
                                    a.push(v);
                                }
                            }
                            (Coords::Range { .. }, None) => unreachable!("range storage without ranges"),
                        }
                        out.spacing.push(spacing[i]);
                        let n = &normals.data[i * 3..i * 3 + 3];
                        out.attrs.push(PointAttrs {
                            normal: quantize_normal(&rot, n),
                            rgb: [rgb.data[i * 3], rgb.data[i * 3 + 1], rgb.data[i * 3 + 2]],
                            // Checked above: every label is at most NUM_CLASSES.
                            label: labels.map_or(rp_core::ade20k::UNLABELLED, |l| l[i]) as u8,
                        });
                    }
                }
                if block_points.is_empty() {
                    continue;
                }
                let end = out.len();
                let mut block = bounding_block(&block_points, start as u32, end as u32);
                (block.lo, block.hi) = (lo, hi);
                (block.row0, block.col0) = (r0 as u32, c0 as u32);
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
        self.spacing.len()
    }

    /// Never true: a prepared scan has at least one point.
    pub fn is_empty(&self) -> bool {
        self.spacing.is_empty()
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

    /// Whether the points are kept as range-image cells (4 bytes of coordinates a point) rather
    /// than three `f32`.
    pub fn holds_ranges(&self) -> bool {
        matches!(self.coords, Coords::Range { .. })
    }

    /// The block holding point `i` (storage order).
    #[inline]
    fn block_of(&self, i: usize) -> &Block {
        &self.blocks[self.blocks.partition_point(|b| b.end as usize <= i)]
    }

    /// Point `i` in the stored frame.
    #[inline]
    fn stored_point(&self, i: usize) -> [f32; 3] {
        match &self.coords {
            Coords::Xyz([x, y, z]) => [x[i], y[i], z[i]],
            Coords::Range { mm, cell, grid } => range_point(grid, self.block_of(i), cell[i], mm[i]),
        }
    }

    /// World-frame point `i` (storage order): the `f32` rounding of its `f64` world point.
    #[inline]
    pub fn point_world(&self, i: usize) -> [f32; 3] {
        self.world_of_stored(self.stored_point(i))
    }

    /// The world-frame point of a point `p` in the stored frame (as a pass got it from
    /// [`PreparedScan::scan_coordinates_in`]): [`PreparedScan::point_world`] without finding it.
    #[inline]
    pub(crate) fn world_of_stored(&self, p: [f32; 3]) -> [f32; 3] {
        match self.frame {
            Frame::World => p,
            Frame::Scan => {
                let w = world_f64(&self.rot, &self.t, p);
                [w.x as f32, w.y as f32, w.z as f32]
            }
        }
    }

    /// World-frame points in storage (block-major) order.
    pub fn points_world(&self) -> impl ExactSizeIterator<Item = [f32; 3]> + '_ {
        (0..self.len()).map(|i| self.point_world(i))
    }

    /// The stored-frame coordinates of points `range` (storage order, inside `block`) as arrays
    /// `[x, y, z]`: borrowed when the scan holds them, computed into `buf` (resized to the range's
    /// length) when it holds ranges.
    #[inline]
    fn stored_coordinates_in<'a>(
        &'a self,
        block: &Block,
        range: std::ops::Range<usize>,
        buf: &'a mut [Vec<f32>; 3],
    ) -> [&'a [f32]; 3] {
        match &self.coords {
            Coords::Xyz([x, y, z]) => [&x[range.clone()], &y[range.clone()], &z[range]],
            Coords::Range { mm, cell, grid } => {
                debug_assert!(block.start as usize <= range.start && range.end <= block.end as usize);
                let n = range.len();
                for b in buf.iter_mut() {
                    b.resize(n, 0.0);
                }
                let [bx, by, bz] = buf;
                let out = bx.iter_mut().zip(by.iter_mut()).zip(bz.iter_mut());
                for (((x, y), z), (&c, &m)) in out.zip(cell[range.clone()].iter().zip(&mm[range])) {
                    [*x, *y, *z] = range_point(grid, block, c, m);
                }
                [&bx[..n], &by[..n], &bz[..n]]
            }
        }
    }

    /// Whether the scan holds scan-frame points (prepared for [`Projection::F64`]).
    pub fn holds_scan_frame(&self) -> bool {
        self.frame == Frame::Scan
    }

    /// The scan-frame coordinates of points `range` (storage order, inside `block`, one of
    /// [`PreparedScan::blocks`]) as arrays `[x, y, z]`, if the scan was prepared for
    /// [`Projection::F64`]: borrowed when it holds them, computed into `buf` when it holds ranges.
    #[inline]
    pub fn scan_coordinates_in<'a>(
        &'a self,
        block: &Block,
        range: std::ops::Range<usize>,
        buf: &'a mut [Vec<f32>; 3],
    ) -> Option<[&'a [f32]; 3]> {
        (self.frame == Frame::Scan).then(|| self.stored_coordinates_in(block, range, buf))
    }

    /// The world-frame coordinates of points `range` (storage order, inside `block`, one of
    /// [`PreparedScan::blocks`]) as arrays `[x, y, z]`: borrowed when the scan holds them,
    /// computed into `buf` (resized to the range's length) when it holds scan-frame coordinates
    /// or ranges.
    #[inline]
    pub fn world_coordinates_in<'a>(
        &'a self,
        block: &Block,
        range: std::ops::Range<usize>,
        buf: &'a mut [Vec<f32>; 3],
    ) -> [&'a [f32]; 3] {
        if self.frame == Frame::World {
            return self.stored_coordinates_in(block, range, buf);
        }
        let n = range.len();
        for b in buf.iter_mut() {
            b.resize(n, 0.0);
        }
        let [bx, by, bz] = buf;
        let mut put = |j: usize, p: [f32; 3]| {
            let w = world_f64(&self.rot, &self.t, p);
            (bx[j], by[j], bz[j]) = (w.x as f32, w.y as f32, w.z as f32);
        };
        match &self.coords {
            Coords::Xyz([x, y, z]) => {
                for (j, i) in range.enumerate() {
                    put(j, [x[i], y[i], z[i]]);
                }
            }
            Coords::Range { mm, cell, grid } => {
                debug_assert!(block.start as usize <= range.start && range.end <= block.end as usize);
                for (j, i) in range.enumerate() {
                    put(j, range_point(grid, block, cell[i], mm[i]));
                }
            }
        }
        [&bx[..n], &by[..n], &bz[..n]]
    }

    /// The world-frame coordinate arrays `[x, y, z]` in storage order (computed when the scan was
    /// prepared for [`Projection::F64`], which keeps scan-frame coordinates).
    pub fn coordinates_world(&self) -> [Cow<'_, [f32]>; 3] {
        if let (Frame::World, Coords::Xyz(xyz)) = (self.frame, &self.coords) {
            return [0, 1, 2].map(|a| Cow::Borrowed(xyz[a].as_slice()));
        }
        self.collect_blocks(|s, b, buf| s.world_coordinates_in(b, b.start as usize..b.end as usize, buf))
            .map(Cow::Owned)
    }

    /// The scan-frame coordinate arrays `[x, y, z]` in storage order, if the scan was prepared for
    /// [`Projection::F64`] (borrowed, or computed from the ranges it holds).
    pub fn coordinates_scan(&self) -> Option<[Cow<'_, [f32]>; 3]> {
        match (self.frame, &self.coords) {
            (Frame::World, _) => None,
            (Frame::Scan, Coords::Xyz(xyz)) => Some([0, 1, 2].map(|a| Cow::Borrowed(xyz[a].as_slice()))),
            (Frame::Scan, Coords::Range { .. }) => Some(
                self.collect_blocks(|s, b, buf| s.stored_coordinates_in(b, b.start as usize..b.end as usize, buf))
                    .map(Cow::Owned),
            ),
        }
    }

    /// Every point's coordinates as `get` gives them a block at a time.
    fn collect_blocks(
        &self,
        get: impl for<'a> Fn(&'a Self, &Block, &'a mut [Vec<f32>; 3]) -> [&'a [f32]; 3],
    ) -> [Vec<f32>; 3] {
        let mut out: [Vec<f32>; 3] = std::array::from_fn(|_| Vec::with_capacity(self.len()));
        let mut buf: [Vec<f32>; 3] = Default::default();
        for b in &self.blocks {
            let c = get(self, b, &mut buf);
            for (o, c) in out.iter_mut().zip(c) {
                o.extend_from_slice(c);
            }
        }
        out
    }

    /// Per-point surface sampling spacing (metres) in storage order, 0 where unknown.
    pub fn spacing(&self) -> &[f32] {
        &self.spacing
    }

    /// Bytes the prepared scan holds on the heap (what a cache of prepared scans counts).
    pub fn heap_bytes(&self) -> usize {
        let f = std::mem::size_of::<f32>();
        let coords = match &self.coords {
            Coords::Xyz(xyz) => xyz.iter().map(|c| c.capacity() * f).sum::<usize>(),
            Coords::Range { mm, cell, grid } => {
                let (rows, cols) = grid.shape();
                (mm.capacity() + cell.capacity()) * 2 + (rows + cols) * std::mem::size_of::<(f64, f64)>()
            }
        };
        coords
            + self.attrs.capacity() * std::mem::size_of::<PointAttrs>()
            + self.spacing.capacity() * f
            + self.blocks.capacity() * std::mem::size_of::<Block>()
    }

    /// Heap bytes per valid point of a prepared scan (block index aside) that holds `f32`
    /// coordinates: 12 of coordinates, 10 of attributes, 4 of spacing, for either projection.
    pub const BYTES_PER_POINT: usize =
        3 * std::mem::size_of::<f32>() + std::mem::size_of::<PointAttrs>() + std::mem::size_of::<f32>();

    /// The same for a scan that holds ranges ([`PreparedScan::holds_ranges`]): 4 of coordinates
    /// (range and cell), 10 of attributes, 4 of spacing.
    pub const RANGE_BYTES_PER_POINT: usize =
        2 * std::mem::size_of::<u16>() + std::mem::size_of::<PointAttrs>() + std::mem::size_of::<f32>();

    /// An upper bound of [`PreparedScan::heap_bytes`] for a scan of `valid_points` valid points on
    /// a `rows × cols` grid prepared with `cfg` (step 1), known before anything is loaded, so a
    /// stage can tell whether its cache holds what one item needs.
    pub fn estimated_heap_bytes(rows: usize, cols: usize, valid_points: usize, cfg: &RenderConfig) -> usize {
        let bs = cfg.block_size_cells.max(1);
        let blocks = rows.div_ceil(bs) * cols.div_ceil(bs);
        valid_points * Self::BYTES_PER_POINT + blocks * std::mem::size_of::<Block>()
    }

    /// Bytes of point coordinates a full projection pass streams (the same for either projection;
    /// 4 a point where the scan holds ranges).
    pub fn point_bytes(&self) -> usize {
        match self.coords {
            Coords::Xyz(_) => self.len() * std::mem::size_of::<[f32; 3]>(),
            Coords::Range { .. } => self.len() * 2 * std::mem::size_of::<u16>(),
        }
    }
}

/// The range (mm) of every cell of `xyz` (0 where it has no point) if every valid point is
/// exactly its cell's range-image point on `grid` (of `xyz`'s shape) ([`RangeGrid::exact_range`]); `None` as soon as one is
/// not (a scan that was not stored as a range image).
fn exact_ranges(xyz: &Grid<f32>, grid: &RangeGrid) -> Option<Vec<u16>> {
    let (rows, cols) = (xyz.height, xyz.width);
    let mut out = vec![0u16; rows * cols];
    for (i, p) in xyz.data.chunks_exact(3).enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        out[i] = grid.exact_range(i / cols, i % cols, [p[0], p[1], p[2]])?;
    }
    Some(out)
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
        row0: 0,
        col0: 0,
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
    fn either_projection_gives_the_same_world_points_attributes_and_blocks() {
        let room = BoxRoom::default();
        let mut xyz = box_room_scan(&room, 40, 80);
        for (i, v) in xyz.data.iter_mut().enumerate() {
            // Break the room's regularity so the roundings vary.
            *v *= 1.0 + ((i * 7919 % 1000) as f32 - 500.0) * 1e-6;
        }
        let normals = box_room_normals(&room, 40, 80);
        let rgb = box_room_rgb(&room, &xyz);
        let labels: Vec<u16> = (0..40 * 80).map(|i| (i % 151) as u16).collect();
        let pose = Iso3::new(Vector3::new(-3.25, 7.5, 1.125), Vector3::new(0.3, -0.2, 2.1));
        let f32_cfg = RenderConfig { projection: Projection::F32, block_size_cells: 16, ..Default::default() };
        let f64_cfg = RenderConfig { projection: Projection::F64, ..f32_cfg.clone() };
        let a = PreparedScan::new(&xyz, &rgb, &normals, Some(&labels), &pose, &f32_cfg).unwrap();
        let b = PreparedScan::new(&xyz, &rgb, &normals, Some(&labels), &pose, &f64_cfg).unwrap();
        assert!(a.coordinates_scan().is_none());
        assert_eq!(b.coordinates_scan().unwrap()[0].len(), a.len());
        let bits = |p: [f32; 3]| p.map(f32::to_bits);
        assert!(a.points_world().zip(b.points_world()).all(|(p, q)| bits(p) == bits(q)));
        let (wa, wb) = (a.coordinates_world(), b.coordinates_world());
        assert!((0..3).all(|k| wa[k].iter().zip(wb[k].iter()).all(|(x, y)| x.to_bits() == y.to_bits())));
        let mut buf = Default::default();
        let block = b.blocks()[0];
        assert!(block.start <= 100 && 164 <= block.end);
        let chunk = b.world_coordinates_in(&block, 100..164, &mut buf);
        assert!((0..3).all(|k| chunk[k] == &wa[k][100..164]));
        assert_eq!((a.attrs.as_slice(), a.blocks(), a.spacing()), (b.attrs.as_slice(), b.blocks(), b.spacing()));
        assert!(a.attrs.iter().any(|p| p.label == 150));
        // Both hold 26 bytes a point, and the estimate bounds what they hold.
        assert_eq!(PreparedScan::BYTES_PER_POINT, 26);
        for s in [&a, &b] {
            let blocks = s.blocks.capacity() * std::mem::size_of::<Block>();
            assert_eq!(s.heap_bytes(), s.len() * 26 + blocks);
            assert!(s.heap_bytes() <= PreparedScan::estimated_heap_bytes(40, 80, s.len(), &f64_cfg));
        }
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
        let mut big = vec![0u16; 8 * 16];
        big[5] = 151;
        let err = PreparedScan::new(&xyz, &rgb, &normals, Some(&big), &id, &cfg).unwrap_err();
        assert!(err.to_string().contains("label 151"), "{err}");
        let bad_cfg = RenderConfig { block_size_cells: 0, ..Default::default() };
        assert!(matches!(PreparedScan::new(&xyz, &rgb, &normals, None, &id, &bad_cfg), Err(GeomError::BadConfig(_))));
    }
}
