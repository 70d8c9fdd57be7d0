//! Analytic scene primitives (axis-aligned boxes, vertical cylinders) with a BVH for ray casting.

use nalgebra::{Point3, Vector3};

/// Geometry of one primitive, in world coordinates (z up).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Axis-aligned box.
    Aabb { min: Point3<f64>, max: Point3<f64> },
    /// Vertical cylinder with flat caps.
    Cylinder { center_xy: [f64; 2], radius: f64, z0: f64, z1: f64 },
}

impl Shape {
    /// The box that contains the shape.
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        match self {
            Shape::Aabb { min, max } => (*min, *max),
            Shape::Cylinder { center_xy: [x, y], radius, z0, z1 } => {
                (Point3::new(x - radius, y - radius, *z0), Point3::new(x + radius, y + radius, *z1))
            }
        }
    }
}

/// One surface of the scene with what it is (ADE20K class), which object it belongs to and which
/// zone (room or corridor) lights it.
#[derive(Clone, Debug, PartialEq)]
pub struct Prim {
    pub shape: Shape,
    /// Index into the scene's material table.
    pub material: u32,
    /// ADE20K class id.
    pub class: u16,
    /// Object (instance) id; several primitives can form one object.
    pub object: u32,
    /// Zone (room or corridor) index, which selects the lamps that light it.
    pub zone: u32,
}

/// The nearest intersection of a ray.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub point: Point3<f64>,
    /// Outward unit normal.
    pub normal: Vector3<f64>,
    /// Index of the primitive hit.
    pub prim: u32,
    /// Face coordinates in `[0, 1]²` (boxes: the two axes of the face; cylinders: angle, height).
    pub uv: [f64; 2],
}

#[derive(Clone, Debug)]
struct Node {
    min: [f64; 3],
    max: [f64; 3],
    /// Leaf: first primitive index into `order`; inner: index of the left child (right = left + 1).
    start: u32,
    /// Number of primitives in a leaf; 0 for inner nodes.
    count: u32,
}

/// Largest number of primitives in a BVH leaf.
const LEAF_SIZE: usize = 4;
/// Smallest ray parameter accepted as a hit (avoids self-intersection).
pub const RAY_EPSILON: f64 = 1e-6;

/// Primitives with a bounding-volume hierarchy.
#[derive(Clone, Debug)]
pub struct Bvh {
    pub prims: Vec<Prim>,
    nodes: Vec<Node>,
    order: Vec<u32>,
}

impl Bvh {
    /// Builds the hierarchy with binned surface-area-heuristic splits.
    pub fn build(prims: Vec<Prim>) -> Self {
        let bounds: Vec<_> = prims.iter().map(|p| p.shape.bounds()).collect();
        let mut order: Vec<u32> = (0..prims.len() as u32).collect();
        let mut nodes = vec![Node { min: [0.0; 3], max: [0.0; 3], start: 0, count: 0 }];
        if !prims.is_empty() {
            build_node(&bounds, &mut order, 0, prims.len(), 0, &mut nodes);
        }
        Bvh { prims, nodes, order }
    }

    #[inline]
    fn entry(&self, node: u32, o: &[f64; 3], inv: &[f64; 3], t_max: f64) -> Option<f64> {
        let n = &self.nodes[node as usize];
        slab(o, inv, &n.min, &n.max, t_max).map(|(t, _)| t)
    }

    /// The nearest hit with `RAY_EPSILON < t < t_max`; `dir` need not be unit (t is in its units).
    pub fn cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>, t_max: f64) -> Option<Hit> {
        if self.prims.is_empty() {
            return None;
        }
        let o = [origin.x, origin.y, origin.z];
        let d = [dir.x, dir.y, dir.z];
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best: Option<(f64, u32, u8)> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if slab(&o, &inv, &node.min, &node.max, t_best).is_none() {
                continue;
            }
            if node.count > 0 {
                for &pi in &self.order[node.start as usize..(node.start + node.count) as usize] {
                    if let Some((t, face)) = intersect(&self.prims[pi as usize].shape, &o, &d, &inv, t_best) {
                        t_best = t;
                        best = Some((t, pi, face));
                    }
                }
            } else if sp + 2 <= stack.len() {
                let (l, r) = (node.start, node.start + 1);
                let tl = self.entry(l, &o, &inv, t_best);
                let tr = self.entry(r, &o, &inv, t_best);
                // push the farther child first so the nearer one is visited first
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        stack[sp] = far;
                        stack[sp + 1] = near;
                        sp += 2;
                    }
                    (Some(_), None) => {
                        stack[sp] = l;
                        sp += 1;
                    }
                    (None, Some(_)) => {
                        stack[sp] = r;
                        sp += 1;
                    }
                    (None, None) => {}
                }
            }
        }
        let (t, pi, face) = best?;
        let point = origin + dir * t;
        let (normal, uv) = surface(&self.prims[pi as usize].shape, &point, face, &d);
        Some(Hit { t, point, normal, prim: pi, uv })
    }
}

fn build_node(
    bounds: &[(Point3<f64>, Point3<f64>)],
    order: &mut [u32],
    start: usize,
    end: usize,
    node_index: usize,
    nodes: &mut Vec<Node>,
) {
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    let mut cmin = [f64::INFINITY; 3];
    let mut cmax = [f64::NEG_INFINITY; 3];
    for &i in &order[start..end] {
        let (lo, hi) = &bounds[i as usize];
        for a in 0..3 {
            min[a] = min[a].min(lo[a]);
            max[a] = max[a].max(hi[a]);
            let c = 0.5 * (lo[a] + hi[a]);
            cmin[a] = cmin[a].min(c);
            cmax[a] = cmax[a].max(c);
        }
    }
    nodes[node_index].min = min;
    nodes[node_index].max = max;
    if end - start <= LEAF_SIZE {
        nodes[node_index].start = start as u32;
        nodes[node_index].count = (end - start) as u32;
        return;
    }
    let (_axis, mid) = sah_split(bounds, order, start, end, &cmin, &cmax);
    let left = nodes.len();
    nodes.push(Node { min: [0.0; 3], max: [0.0; 3], start: 0, count: 0 });
    nodes.push(Node { min: [0.0; 3], max: [0.0; 3], start: 0, count: 0 });
    nodes[node_index].start = left as u32;
    nodes[node_index].count = 0;
    build_node(bounds, order, start, mid, left, nodes);
    build_node(bounds, order, mid, end, left + 1, nodes);
}

/// Number of bins of the surface-area heuristic.
const SAH_BINS: usize = 16;

fn area(min: &[f64; 3], max: &[f64; 3]) -> f64 {
    let d = [(max[0] - min[0]).max(0.0), (max[1] - min[1]).max(0.0), (max[2] - min[2]).max(0.0)];
    d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
}

/// Chooses a split by the binned surface-area heuristic, partitions `order[start..end]` and
/// returns (axis, mid). Falls back to a median split when all centroids coincide.
fn sah_split(
    bounds: &[(Point3<f64>, Point3<f64>)],
    order: &mut [u32],
    start: usize,
    end: usize,
    cmin: &[f64; 3],
    cmax: &[f64; 3],
) -> (usize, usize) {
    let centre = |i: u32, a: usize| {
        let (lo, hi) = &bounds[i as usize];
        0.5 * (lo[a] + hi[a])
    };
    let mut best: Option<(f64, usize, usize)> = None; // cost, axis, bin boundary
    for a in 0..3 {
        let ext = cmax[a] - cmin[a];
        if ext <= 1e-12 {
            continue;
        }
        let mut counts = [0usize; SAH_BINS];
        let mut bmin = [[f64::INFINITY; 3]; SAH_BINS];
        let mut bmax = [[f64::NEG_INFINITY; 3]; SAH_BINS];
        for &i in &order[start..end] {
            let b = (((centre(i, a) - cmin[a]) / ext * SAH_BINS as f64) as usize).min(SAH_BINS - 1);
            counts[b] += 1;
            let (lo, hi) = &bounds[i as usize];
            for k in 0..3 {
                bmin[b][k] = bmin[b][k].min(lo[k]);
                bmax[b][k] = bmax[b][k].max(hi[k]);
            }
        }
        for split in 1..SAH_BINS {
            let (mut lmin, mut lmax, mut ln) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3], 0);
            let (mut rmin, mut rmax, mut rn) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3], 0);
            for b in 0..SAH_BINS {
                let (mn, mx, n) =
                    if b < split { (&mut lmin, &mut lmax, &mut ln) } else { (&mut rmin, &mut rmax, &mut rn) };
                *n += counts[b];
                for k in 0..3 {
                    mn[k] = mn[k].min(bmin[b][k]);
                    mx[k] = mx[k].max(bmax[b][k]);
                }
            }
            if ln == 0 || rn == 0 {
                continue;
            }
            let cost = ln as f64 * area(&lmin, &lmax) + rn as f64 * area(&rmin, &rmax);
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, a, split));
            }
        }
    }
    let Some((_, axis, split)) = best else {
        return (0, (start + end) / 2);
    };
    let ext = cmax[axis] - cmin[axis];
    let bin = |i: u32| (((centre(i, axis) - cmin[axis]) / ext * SAH_BINS as f64) as usize).min(SAH_BINS - 1);
    order[start..end].sort_by(|&a, &b| bin(a).cmp(&bin(b)).then(a.cmp(&b)));
    let mid = start + order[start..end].iter().filter(|&&i| bin(i) < split).count();
    (axis, mid)
}

/// Entry parameter of a ray into a box, if it enters before `t_max`; also the entry axis.
#[inline]
fn slab(o: &[f64; 3], inv: &[f64; 3], min: &[f64; 3], max: &[f64; 3], t_max: f64) -> Option<(f64, u8)> {
    let mut t0 = RAY_EPSILON;
    let mut t1 = t_max;
    let mut axis = 0u8;
    for a in 0..3 {
        let mut near = (min[a] - o[a]) * inv[a];
        let mut far = (max[a] - o[a]) * inv[a];
        if near > far {
            std::mem::swap(&mut near, &mut far);
        }
        // NaN (ray parallel to and on the slab plane) keeps the previous bounds.
        if near > t0 {
            t0 = near;
            axis = a as u8;
        }
        if far < t1 {
            t1 = far;
        }
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, axis))
}

/// Ray parameter and face code of the nearest hit of one shape. Face code: box axis 0..2, or
/// 3 = cylinder side, 4 = cylinder cap.
#[inline]
fn intersect(shape: &Shape, o: &[f64; 3], d: &[f64; 3], inv: &[f64; 3], t_max: f64) -> Option<(f64, u8)> {
    match shape {
        Shape::Aabb { min, max } => {
            let lo = [min.x, min.y, min.z];
            let hi = [max.x, max.y, max.z];
            let inside = (0..3).all(|a| o[a] > lo[a] && o[a] < hi[a]);
            if inside {
                return None; // rays start outside solids; ignore the inside of boxes
            }
            slab(o, inv, &lo, &hi, t_max)
        }
        Shape::Cylinder { center_xy: [cx, cy], radius, z0, z1 } => {
            let mut best: Option<(f64, u8)> = None;
            let (ox, oy) = (o[0] - cx, o[1] - cy);
            let a = d[0] * d[0] + d[1] * d[1];
            if a > 1e-18 {
                let b = ox * d[0] + oy * d[1];
                let c = ox * ox + oy * oy - radius * radius;
                let disc = b * b - a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    if t > RAY_EPSILON && t < t_max {
                        let z = o[2] + t * d[2];
                        if z >= *z0 && z <= *z1 {
                            best = Some((t, 3));
                        }
                    }
                }
            }
            if d[2].abs() > 1e-18 {
                for zc in [*z0, *z1] {
                    let t = (zc - o[2]) * inv[2];
                    let limit = best.map_or(t_max, |b| b.0);
                    if t > RAY_EPSILON && t < limit {
                        let (x, y) = (ox + t * d[0], oy + t * d[1]);
                        if x * x + y * y <= radius * radius {
                            best = Some((t, 4));
                        }
                    }
                }
            }
            best
        }
    }
}

fn surface(shape: &Shape, p: &Point3<f64>, face: u8, d: &[f64; 3]) -> (Vector3<f64>, [f64; 2]) {
    match shape {
        Shape::Aabb { min, max } => {
            let a = face as usize;
            let mut n = Vector3::zeros();
            n[a] = if d[a] > 0.0 { -1.0 } else { 1.0 };
            let (ua, va) = match a {
                0 => (1, 2),
                1 => (0, 2),
                _ => (0, 1),
            };
            let u = (p[ua] - min[ua]) / (max[ua] - min[ua]).max(1e-9);
            let v = (p[va] - min[va]) / (max[va] - min[va]).max(1e-9);
            (n, [u, v])
        }
        Shape::Cylinder { center_xy: [cx, cy], z0, z1, .. } => {
            if face == 4 {
                let n = Vector3::new(0.0, 0.0, if d[2] > 0.0 { -1.0 } else { 1.0 });
                (n, [0.5, 0.5])
            } else {
                let n = Vector3::new(p.x - cx, p.y - cy, 0.0).normalize();
                let u = (n.y.atan2(n.x) / std::f64::consts::TAU).rem_euclid(1.0);
                let v = (p.z - z0) / (z1 - z0).max(1e-9);
                (n, [u, v])
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(min: [f64; 3], max: [f64; 3], object: u32) -> Prim {
        Prim {
            shape: Shape::Aabb { min: Point3::from(min), max: Point3::from(max) },
            material: 0,
            class: 1,
            object,
            zone: 0,
        }
    }

    #[test]
    fn nearest_hit_wins_among_many() {
        let prims: Vec<_> = (0..50).map(|i| boxed([i as f64, -1.0, -1.0], [i as f64 + 0.5, 1.0, 1.0], i)).collect();
        let bvh = Bvh::build(prims);
        let hit = bvh.cast(&Point3::new(10.7, 0.0, 0.0), &Vector3::new(1.0, 0.0, 0.0), 100.0).unwrap();
        assert_eq!(bvh.prims[hit.prim as usize].object, 11);
        assert!((hit.t - 0.3).abs() < 1e-9);
        assert_eq!(hit.normal, Vector3::new(-1.0, 0.0, 0.0));
        let back = bvh.cast(&Point3::new(10.7, 0.0, 0.0), &Vector3::new(-1.0, 0.0, 0.0), 100.0).unwrap();
        assert_eq!(bvh.prims[back.prim as usize].object, 10);
        assert!(bvh.cast(&Point3::new(10.7, 5.0, 0.0), &Vector3::new(1.0, 0.0, 0.0), 100.0).is_none());
    }

    #[test]
    fn cylinder_side_and_cap() {
        let cyl = Prim {
            shape: Shape::Cylinder { center_xy: [0.0, 0.0], radius: 0.5, z0: 0.0, z1: 2.0 },
            material: 0,
            class: 13,
            object: 1,
            zone: 0,
        };
        let bvh = Bvh::build(vec![cyl]);
        let side = bvh.cast(&Point3::new(-3.0, 0.0, 1.0), &Vector3::new(1.0, 0.0, 0.0), 10.0).unwrap();
        assert!((side.t - 2.5).abs() < 1e-9);
        assert!((side.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-9);
        let cap = bvh.cast(&Point3::new(0.1, 0.0, 5.0), &Vector3::new(0.0, 0.0, -1.0), 10.0).unwrap();
        assert!((cap.t - 3.0).abs() < 1e-9);
    }
}
