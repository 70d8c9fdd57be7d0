//! The procedural building: floors with a corridor and rooms built from shared templates, the
//! objects in them at scan time and at query time, lamps, and scan positions.

use crate::config::SynthConfig;
use crate::material::{Material, Rgb};
use crate::noise::{hash, unit};
use crate::scene::{Bvh, Prim, Shape};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_core::{Iso3, ade20k};
use std::f64::consts::PI;

/// ADE20K ids the generator uses beyond those named in `rp_core::ade20k`.
pub mod extra_classes {
    pub const ARMCHAIR: u16 = 31;
    pub const DESK: u16 = 34;
    pub const TELEVISION: u16 = 90;
    pub const TRASH_CAN: u16 = 139;
}

/// Key shared by all corridors so that the corridors of different floors are look-alikes.
pub const CORRIDOR_KEY: usize = 100;
/// Door opening along the corridor wall, room-local x.
const DOOR_X: [f64; 2] = [0.6, 1.5];
const DOOR_HEIGHT_M: f64 = 2.1;
const WINDOW_Z: [f64; 2] = [0.9, 2.3];
/// How far the corridor runs past the first and last room.
const CORRIDOR_OVERHANG_M: f64 = 1.5;
/// Vertical range of people.
const PERSON_HEIGHT_M: [f64; 2] = [1.55, 1.9];
/// Margin kept between placed objects and walls.
const PLACEMENT_MARGIN_M: f64 = 0.35;
const PLACEMENT_ATTEMPTS: usize = 40;

/// What happened to an object between scan time and query time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ObjectState {
    /// Same at both times.
    Static,
    /// A transient object at another place at query time.
    Moved,
    /// Present at scan time only.
    Vanished,
    /// Present at query time only.
    Appeared,
    /// A person, present at query time only.
    Person,
    /// A stable object whose appearance changed (a poster replaced).
    Replaced,
}

impl ObjectState {
    /// Present in the query-time scene but not (there, or looking like that) at scan time.
    pub fn changed_at_query_time(self) -> bool {
        matches!(self, ObjectState::Moved | ObjectState::Appeared | ObjectState::Person | ObjectState::Replaced)
    }
}

/// One object (instance) of the building.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectInfo {
    pub id: u32,
    pub class: u16,
    pub zone: usize,
    pub label: String,
    pub state: ObjectState,
}

/// A room or a corridor, with its local frame (x along the corridor wall, y away from it, z up).
#[derive(Clone, Debug, PartialEq)]
pub struct Zone {
    pub name: String,
    pub floor: usize,
    /// Rooms with the same key are built from the same template (corridors share `CORRIDOR_KEY`).
    pub key: usize,
    pub origin: Point3<f64>,
    /// Local frame turned by 180° about z (rooms south of the corridor).
    pub flipped: bool,
    /// Interior size along local x and y.
    pub size: [f64; 2],
    pub lamps: Vec<Point3<f64>>,
}

impl Zone {
    pub fn to_world(&self, p: [f64; 3]) -> Point3<f64> {
        let s = if self.flipped { -1.0 } else { 1.0 };
        Point3::new(self.origin.x + s * p[0], self.origin.y + s * p[1], self.origin.z + p[2])
    }

    pub fn yaw(&self) -> f64 {
        if self.flipped { PI } else { 0.0 }
    }

    /// World frame from the zone's local frame.
    pub fn world_from_local(&self) -> Iso3 {
        Isometry3::from_parts(
            Translation3::from(self.origin.coords),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw()),
        )
    }

    pub fn is_corridor(&self) -> bool {
        self.key == CORRIDOR_KEY
    }
}

/// A scan position.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanSite {
    pub name: String,
    pub floor: usize,
    pub zone: usize,
    /// Index of the position within its zone's template (same slot in look-alike zones).
    pub slot: usize,
    pub true_world_from_scan: Iso3,
    /// What the dataset stores (differs from the truth for misregistered scans).
    pub stored_world_from_scan: Iso3,
    pub misregistered: bool,
}

/// One floor: its zones and its scene at both times.
#[derive(Clone, Debug)]
pub struct Floor {
    pub name: String,
    pub z0: f64,
    pub zones: Vec<usize>,
    pub scan_scene: Bvh,
    pub query_scene: Bvh,
}

/// Lamps of every zone at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct Lighting {
    pub ambient: f64,
    /// Per zone: (position, power).
    pub lamps: Vec<Vec<(Point3<f64>, f64)>>,
    pub falloff_m: f64,
}

/// The whole building.
#[derive(Clone, Debug)]
pub struct Building {
    pub floors: Vec<Floor>,
    pub zones: Vec<Zone>,
    pub scans: Vec<ScanSite>,
    pub objects: Vec<ObjectInfo>,
    pub materials: Vec<Material>,
    pub scan_lighting: Lighting,
    pub query_lighting: Lighting,
    /// Named probe surfaces: (name, zone, world point, world normal).
    pub probes: Vec<(String, usize, Point3<f64>, Vector3<f64>)>,
}

/// A part of an object in zone-local coordinates.
#[derive(Clone, Debug)]
enum Part {
    Box([f64; 3], [f64; 3]),
    Cyl([f64; 2], f64, f64, f64),
}

impl Part {
    fn shifted(&self, dx: f64, dy: f64) -> Part {
        match self {
            Part::Box(lo, hi) => Part::Box([lo[0] + dx, lo[1] + dy, lo[2]], [hi[0] + dx, hi[1] + dy, hi[2]]),
            Part::Cyl(c, r, z0, z1) => Part::Cyl([c[0] + dx, c[1] + dy], *r, *z0, *z1),
        }
    }

    fn footprint(&self) -> [f64; 4] {
        match self {
            Part::Box(lo, hi) => [lo[0], lo[1], hi[0], hi[1]],
            Part::Cyl(c, r, _, _) => [c[0] - r, c[1] - r, c[0] + r, c[1] + r],
        }
    }
}

/// Which scene(s) a primitive goes into.
#[derive(Clone, Copy, PartialEq)]
enum When {
    Both,
    ScanOnly,
    QueryOnly,
}

/// How a transient object may move.
#[derive(Clone, Copy, PartialEq)]
enum Mobility {
    Fixed,
    /// Moves anywhere on the floor (chairs, boxes, plants, bins).
    Floor,
    /// Slides along a desk (monitors).
    Surface,
}

struct Builder<'a> {
    cfg: &'a SynthConfig,
    materials: Vec<Material>,
    objects: Vec<ObjectInfo>,
    zones: Vec<Zone>,
    scan_prims: Vec<Prim>,
    query_prims: Vec<Prim>,
    /// Occupied footprints per zone (local), for placing new objects.
    footprints: Vec<Vec<[f64; 4]>>,
    rng: ChaCha8Rng,
    probes: Vec<(String, usize, Point3<f64>, Vector3<f64>)>,
}

/// Palette of recolourable objects.
const CHAIR_COLOURS: [Rgb; 5] =
    [[0.15, 0.2, 0.45], [0.5, 0.12, 0.1], [0.2, 0.2, 0.22], [0.15, 0.4, 0.2], [0.55, 0.45, 0.2]];
const CABINET_COLOURS: [Rgb; 4] = [[0.75, 0.75, 0.72], [0.55, 0.4, 0.25], [0.3, 0.35, 0.4], [0.85, 0.82, 0.7]];

impl<'a> Builder<'a> {
    fn mat(&mut self, m: Material) -> u32 {
        self.materials.push(m);
        (self.materials.len() - 1) as u32
    }

    fn plain(&mut self, rgb: Rgb, noise: f64) -> u32 {
        self.mat(Material::Plain { rgb, noise, scale_m: 0.3 })
    }

    fn new_object(&mut self, class: u16, zone: usize, label: &str, state: ObjectState) -> u32 {
        let id = self.objects.len() as u32 + 1;
        self.objects.push(ObjectInfo { id, class, zone, label: label.to_string(), state });
        id
    }

    fn emit(&mut self, zone: usize, part: &Part, material: u32, class: u16, object: u32, when: When) {
        let z = &self.zones[zone];
        let shape = match part {
            Part::Box(lo, hi) => {
                let a = z.to_world(*lo);
                let b = z.to_world(*hi);
                Shape::Aabb { min: a.inf(&b), max: a.sup(&b) }
            }
            Part::Cyl(c, r, z0, z1) => {
                let w = z.to_world([c[0], c[1], 0.0]);
                Shape::Cylinder { center_xy: [w.x, w.y], radius: *r, z0: z.origin.z + z0, z1: z.origin.z + z1 }
            }
        };
        let prim = Prim { shape, material, class, object, zone: zone as u32 };
        match when {
            When::Both => {
                self.scan_prims.push(prim.clone());
                self.query_prims.push(prim);
            }
            When::ScanOnly => self.scan_prims.push(prim),
            When::QueryOnly => self.query_prims.push(prim),
        }
    }

    /// A structural surface (wall, floor, ceiling): its own object, same at both times.
    fn structure(&mut self, zone: usize, part: Part, material: u32, class: u16, label: &str) {
        let id = self.new_object(class, zone, label, ObjectState::Static);
        self.emit(zone, &part, material, class, id, When::Both);
    }

    /// A piece of furniture; transient ones may move or vanish by query time.
    fn object(&mut self, zone: usize, class: u16, label: &str, parts: Vec<(Part, u32)>, mobility: Mobility) -> u32 {
        let key = self.cfg.seed ^ 0x000B_1EC7;
        let next = self.objects.len() as u64;
        let u = |i: u64| unit(hash(key, &[next, i]));
        let ch = &self.cfg.changes;
        let state = match mobility {
            Mobility::Fixed => ObjectState::Static,
            _ if u(0) < ch.vanished_probability => ObjectState::Vanished,
            _ if u(1) < ch.moved_probability => ObjectState::Moved,
            _ => ObjectState::Static,
        };
        let id = self.new_object(class, zone, label, state);
        let fp = union_footprint(parts.iter().map(|(p, _)| p));
        self.footprints[zone].push(fp);
        match state {
            ObjectState::Vanished => {
                for (p, m) in &parts {
                    self.emit(zone, p, *m, class, id, When::ScanOnly);
                }
            }
            ObjectState::Moved => {
                let (dx, dy) = self.displacement(zone, fp, mobility, u(2), u(3));
                for (p, m) in &parts {
                    self.emit(zone, p, *m, class, id, When::ScanOnly);
                    self.emit(zone, &p.shifted(dx, dy), *m, class, id, When::QueryOnly);
                }
            }
            _ => {
                for (p, m) in &parts {
                    self.emit(zone, p, *m, class, id, When::Both);
                }
            }
        }
        id
    }

    fn displacement(&self, zone: usize, fp: [f64; 4], mobility: Mobility, a: f64, b: f64) -> (f64, f64) {
        let [w, d] = self.zones[zone].size;
        let range = self.cfg.changes.moved_distance_m;
        let dist = range[0] + (range[1] - range[0]) * b;
        let (mut dx, mut dy) = match mobility {
            Mobility::Surface => (if a < 0.5 { -1.0 } else { 1.0 } * dist * 0.4, 0.0),
            _ => ((a * 2.0 * PI).cos() * dist, (a * 2.0 * PI).sin() * dist),
        };
        // keep the footprint inside the zone
        let m = 0.05;
        dx = dx.clamp(m - fp[0], w - m - fp[2]);
        dy = dy.clamp(m - fp[1], d - m - fp[3]);
        (dx, dy)
    }

    /// A poster or painting on a wall; may be replaced by another design at query time.
    fn poster(&mut self, zone: usize, part: Part, painting: bool, seed: u64) {
        let class = if painting { ade20k::PAINTING } else { ade20k::POSTER };
        let replaced = unit(hash(self.cfg.seed, &[0x9057, seed])) < self.cfg.changes.poster_replaced_probability;
        let state = if replaced { ObjectState::Replaced } else { ObjectState::Static };
        let id = self.new_object(class, zone, if painting { "painting" } else { "poster" }, state);
        let m0 = self.mat(Material::poster(seed, painting));
        if replaced {
            let m1 = self.mat(Material::poster(mix(seed, 0x4E57), painting));
            self.emit(zone, &part, m0, class, id, When::ScanOnly);
            self.emit(zone, &part, m1, class, id, When::QueryOnly);
        } else {
            self.emit(zone, &part, m0, class, id, When::Both);
        }
    }

    /// A free floor spot for an object of radius `r`, if one is found.
    fn free_spot(&mut self, zone: usize, r: f64) -> Option<[f64; 2]> {
        let [w, d] = self.zones[zone].size;
        let m = PLACEMENT_MARGIN_M + r;
        if w <= 2.0 * m || d <= 2.0 * m {
            return None;
        }
        for _ in 0..PLACEMENT_ATTEMPTS {
            let x = self.rng.random_range(m..w - m);
            let y = self.rng.random_range(m..d - m);
            let fp = [x - r, y - r, x + r, y + r];
            if self.footprints[zone].iter().all(|f| !overlaps(f, &fp, 0.1)) {
                self.footprints[zone].push(fp);
                return Some([x, y]);
            }
        }
        None
    }

    /// Query-time-only objects: new transient objects and people.
    fn add_query_time_objects(&mut self, zone: usize) {
        let ch = self.cfg.changes.clone();
        let n_new =
            self.rng.random_range(ch.appeared_per_zone[0]..=ch.appeared_per_zone[1].max(ch.appeared_per_zone[0]));
        for k in 0..n_new {
            let Some([x, y]) = self.free_spot(zone, 0.35) else { continue };
            let (class, label, parts) = match (k + zone) % 3 {
                0 => {
                    let m = self.plain([0.62, 0.47, 0.3], 0.1);
                    let s = self.rng.random_range(0.3..0.55);
                    (
                        ade20k::BOX,
                        "box",
                        vec![(Part::Box([x - s / 2.0, y - s / 2.0, 0.0], [x + s / 2.0, y + s / 2.0, s]), m)],
                    )
                }
                1 => (ade20k::PLANT, "plant", self.plant_parts(x, y)),
                _ => {
                    let c = CHAIR_COLOURS[self.rng.random_range(0..CHAIR_COLOURS.len())];
                    {
                        let back = self.rng.random_bool(0.5);
                        (ade20k::CHAIR, "chair", self.chair_parts(x, y, c, back))
                    }
                }
            };
            let id = self.new_object(class, zone, label, ObjectState::Appeared);
            for (p, m) in &parts {
                self.emit(zone, p, *m, class, id, When::QueryOnly);
            }
        }
        let n_people = self.rng.random_range(ch.people_per_zone[0]..=ch.people_per_zone[1].max(ch.people_per_zone[0]));
        for _ in 0..n_people {
            let Some([x, y]) = self.free_spot(zone, 0.25) else { continue };
            let h = self.rng.random_range(PERSON_HEIGHT_M[0]..PERSON_HEIGHT_M[1]);
            let shirt =
                [self.rng.random_range(0.1..0.9), self.rng.random_range(0.1..0.8), self.rng.random_range(0.1..0.9)];
            let trousers = [[0.1, 0.12, 0.25], [0.2, 0.2, 0.2], [0.45, 0.38, 0.28]][self.rng.random_range(0..3)];
            let skin = [[0.85, 0.65, 0.5], [0.6, 0.42, 0.3], [0.4, 0.27, 0.18]][self.rng.random_range(0..3)];
            let hair = [[0.1, 0.07, 0.05], [0.45, 0.3, 0.15], [0.6, 0.55, 0.5]][self.rng.random_range(0..3)];
            let (ms, mt, mk, mh) =
                (self.plain(shirt, 0.1), self.plain(trousers, 0.1), self.plain(skin, 0.05), self.plain(hair, 0.2));
            let parts = vec![
                (Part::Cyl([x - 0.08, y], 0.085, 0.0, 0.47 * h), mt),
                (Part::Cyl([x + 0.08, y], 0.085, 0.0, 0.47 * h), mt),
                (Part::Cyl([x, y], 0.19, 0.47 * h, 0.82 * h), ms),
                (Part::Cyl([x, y], 0.05, 0.82 * h, 0.86 * h), mk),
                (Part::Cyl([x, y], 0.095, 0.86 * h, 0.96 * h), mk),
                (Part::Cyl([x, y], 0.1, 0.96 * h, h), mh),
            ];
            let id = self.new_object(ade20k::PERSON, zone, "person", ObjectState::Person);
            for (p, m) in &parts {
                self.emit(zone, p, *m, ade20k::PERSON, id, When::QueryOnly);
            }
        }
    }

    fn plant_parts(&mut self, x: f64, y: f64) -> Vec<(Part, u32)> {
        let pot = self.plain([0.55, 0.3, 0.2], 0.1);
        let seed = self.rng.random::<u64>();
        let leaves = self.mat(Material::Foliage { seed });
        let h = self.rng.random_range(0.9..1.5);
        vec![(Part::Cyl([x, y], 0.17, 0.0, 0.35), pot), (Part::Cyl([x, y], 0.3, 0.35, h), leaves)]
    }

    fn chair_parts(&mut self, x: f64, y: f64, colour: Rgb, back_north: bool) -> Vec<(Part, u32)> {
        let seat = self.mat(Material::Plain { rgb: colour, noise: 0.08, scale_m: 0.05 });
        let metal = self.plain([0.3, 0.3, 0.32], 0.02);
        let s = 0.23;
        let by = if back_north { y + s - 0.05 } else { y - s };
        let mut parts = vec![
            (Part::Box([x - s, y - s, 0.42], [x + s, y + s, 0.49]), seat),
            (Part::Box([x - s, by, 0.49], [x + s, by + 0.05, 0.95]), seat),
        ];
        for (lx, ly) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            let (cx, cy) = (x + lx * (s - 0.03), y + ly * (s - 0.03));
            parts.push((Part::Box([cx - 0.02, cy - 0.02, 0.0], [cx + 0.02, cy + 0.02, 0.42]), metal));
        }
        parts
    }

    fn table(&mut self, zone: usize, lo: [f64; 2], hi: [f64; 2], top_z: f64, class: u16, wood: bool) {
        let top = if wood {
            self.mat(Material::Wood { rgb: [0.6, 0.42, 0.25], dark: [0.4, 0.25, 0.12] })
        } else {
            self.plain([0.85, 0.85, 0.82], 0.03)
        };
        let leg = self.plain([0.25, 0.25, 0.27], 0.02);
        let mut parts = vec![(Part::Box([lo[0], lo[1], top_z - 0.04], [hi[0], hi[1], top_z]), top)];
        for (x, y) in [(lo[0], lo[1]), (hi[0] - 0.05, lo[1]), (lo[0], hi[1] - 0.05), (hi[0] - 0.05, hi[1] - 0.05)] {
            parts.push((Part::Box([x + 0.02, y + 0.02, 0.0], [x + 0.05, y + 0.05, top_z - 0.04]), leg));
        }
        self.object(zone, class, "table", parts, Mobility::Fixed);
    }

    fn monitor(&mut self, zone: usize, x: f64, y: f64, desk_z: f64, facing_minus_y: bool) {
        let body = self.plain([0.08, 0.08, 0.09], 0.02);
        let seed = self.rng.random::<u64>();
        let screen = self.mat(Material::Screen { seed });
        let (y0, y1) = (y - 0.03, y + 0.03);
        let front = if facing_minus_y { y0 - 0.005 } else { y1 };
        let parts = vec![
            (Part::Box([x - 0.28, y0, desk_z + 0.12], [x + 0.28, y1, desk_z + 0.47]), body),
            (Part::Box([x - 0.26, front, desk_z + 0.14], [x + 0.26, front + 0.005, desk_z + 0.45]), screen),
            (Part::Box([x - 0.03, y0, desk_z], [x + 0.03, y1, desk_z + 0.12]), body),
            (Part::Box([x - 0.12, y - 0.1, desk_z], [x + 0.12, y + 0.1, desk_z + 0.02]), body),
        ];
        self.object(zone, ade20k::MONITOR, "monitor", parts, Mobility::Surface);
    }

    fn chair(&mut self, zone: usize, x: f64, y: f64, colour: Rgb, back_north: bool) {
        let parts = self.chair_parts(x, y, colour, back_north);
        self.object(zone, ade20k::CHAIR, "chair", parts, Mobility::Floor);
    }

    #[allow(clippy::too_many_arguments)]
    fn cardboard_box(&mut self, zone: usize, x: f64, y: f64, z: f64, s: f64, colour: Rgb, mobility: Mobility) {
        let m = self.plain(colour, 0.12);
        let parts = vec![(Part::Box([x - s / 2.0, y - s / 2.0, z], [x + s / 2.0, y + s / 2.0, z + s * 0.8]), m)];
        self.object(zone, ade20k::BOX, "box", parts, mobility);
    }

    fn plant(&mut self, zone: usize, x: f64, y: f64) {
        let parts = self.plant_parts(x, y);
        self.object(zone, ade20k::PLANT, "plant", parts, Mobility::Floor);
    }

    fn bin(&mut self, zone: usize, x: f64, y: f64) {
        let m = self.plain([0.25, 0.3, 0.35], 0.05);
        self.object(
            zone,
            extra_classes::TRASH_CAN,
            "bin",
            vec![(Part::Cyl([x, y], 0.15, 0.0, 0.42), m)],
            Mobility::Floor,
        );
    }

    /// A bookshelf against a wall: frame boxes of class shelf, rows of books.
    fn bookshelf(&mut self, zone: usize, lo: [f64; 2], hi: [f64; 2], height: f64, rows: usize, seed: u64) {
        let wood = self.mat(Material::Wood { rgb: [0.55, 0.38, 0.22], dark: [0.35, 0.22, 0.1] });
        let along_x = hi[0] - lo[0] > hi[1] - lo[1];
        let mut frame = vec![];
        let t = 0.025;
        if along_x {
            frame.push((Part::Box([lo[0], lo[1], 0.0], [lo[0] + t, hi[1], height]), wood));
            frame.push((Part::Box([hi[0] - t, lo[1], 0.0], [hi[0], hi[1], height]), wood));
        } else {
            frame.push((Part::Box([lo[0], lo[1], 0.0], [hi[0], lo[1] + t, height]), wood));
            frame.push((Part::Box([lo[0], hi[1] - t, 0.0], [hi[0], hi[1], height]), wood));
        }
        let gap = height / rows as f64;
        for r in 0..=rows {
            let z = r as f64 * gap;
            frame.push((Part::Box([lo[0], lo[1], z.max(0.0)], [hi[0], hi[1], (z + t).min(height)]), wood));
        }
        self.object(zone, ade20k::SHELF, "shelf", frame, Mobility::Fixed);
        let books = self.mat(Material::Books { seed });
        let mut parts = vec![];
        for r in 0..rows {
            let z = r as f64 * gap + t;
            let inset = 0.03;
            let (blo, bhi) = if along_x {
                ([lo[0] + t, lo[1] + inset], [hi[0] - t, hi[1] - inset])
            } else {
                ([lo[0] + inset, lo[1] + t], [hi[0] - inset, hi[1] - t])
            };
            parts.push((Part::Box([blo[0], blo[1], z], [bhi[0], bhi[1], z + gap * 0.8]), books));
        }
        self.object(zone, ade20k::BOOK, "books", parts, Mobility::Fixed);
    }

    fn cabinet(&mut self, zone: usize, lo: [f64; 3], hi: [f64; 3], colour: Rgb) {
        let m = self.plain(colour, 0.03);
        let handle = self.plain([0.2, 0.2, 0.2], 0.0);
        let mid = 0.5 * (lo[0] + hi[0]);
        let parts = vec![
            (Part::Box(lo, hi), m),
            (
                Part::Box([mid - 0.1, lo[1] - 0.015, hi[2] * 0.6], [mid - 0.06, hi[1] + 0.015, hi[2] * 0.6 + 0.15]),
                handle,
            ),
            (
                Part::Box([mid + 0.06, lo[1] - 0.015, hi[2] * 0.6], [mid + 0.1, hi[1] + 0.015, hi[2] * 0.6 + 0.15]),
                handle,
            ),
        ];
        self.object(zone, ade20k::CABINET, "cabinet", parts, Mobility::Fixed);
    }

    fn board(&mut self, zone: usize, part: Part, seed: u64) {
        let m = self.mat(Material::bulletin_board(seed));
        let id = self.new_object(ade20k::BULLETIN_BOARD, zone, "bulletin board", ObjectState::Static);
        self.emit(zone, &part, m, ade20k::BULLETIN_BOARD, id, When::Both);
    }

    fn column(&mut self, zone: usize, lo: [f64; 2], hi: [f64; 2], h: f64) {
        let m = self.plain([0.82, 0.8, 0.76], 0.03);
        self.object(
            zone,
            ade20k::COLUMN,
            "column",
            vec![(Part::Box([lo[0], lo[1], 0.0], [hi[0], hi[1], h]), m)],
            Mobility::Fixed,
        );
        self.footprints[zone].push([lo[0], lo[1], hi[0], hi[1]]);
    }

    /// A wall slab spanning `along` on axis `axis` (0 = x, 1 = y), `across` on the other, with
    /// rectangular openings `(a0, a1, z0, z1)`.
    #[allow(clippy::too_many_arguments)]
    fn wall(
        &mut self,
        zone: usize,
        axis: usize,
        along: [f64; 2],
        across: [f64; 2],
        h: f64,
        openings: &[[f64; 4]],
        material: u32,
        label: &str,
    ) {
        let mk = |a0: f64, a1: f64, z0: f64, z1: f64| -> Part {
            if axis == 0 {
                Part::Box([a0, across[0], z0], [a1, across[1], z1])
            } else {
                Part::Box([across[0], a0, z0], [across[1], a1, z1])
            }
        };
        let mut cursor = along[0];
        let mut ops: Vec<[f64; 4]> = openings.to_vec();
        ops.sort_by(|a, b| a[0].total_cmp(&b[0]));
        for o in ops {
            if o[0] > cursor {
                self.structure(zone, mk(cursor, o[0], 0.0, h), material, ade20k::WALL, label);
            }
            if o[2] > 0.0 {
                self.structure(zone, mk(o[0], o[1], 0.0, o[2]), material, ade20k::WALL, label);
            }
            if o[3] < h {
                self.structure(zone, mk(o[0], o[1], o[3], h), material, ade20k::WALL, label);
            }
            cursor = o[1];
        }
        if cursor < along[1] {
            self.structure(zone, mk(cursor, along[1], 0.0, h), material, ade20k::WALL, label);
        }
    }

    fn window(&mut self, zone: usize, axis: usize, a: [f64; 2], across_mid: f64, z: [f64; 2]) {
        let glass = self.mat(Material::Window);
        let frame = self.plain([0.92, 0.92, 0.9], 0.01);
        let id = self.new_object(ade20k::WINDOW, zone, "window", ObjectState::Static);
        let mk = |a0: f64, a1: f64, c0: f64, c1: f64, z0: f64, z1: f64| -> Part {
            if axis == 0 { Part::Box([a0, c0, z0], [a1, c1, z1]) } else { Part::Box([c0, a0, z0], [c1, a1, z1]) }
        };
        let pane = mk(a[0], a[1], across_mid - 0.005, across_mid + 0.005, z[0], z[1]);
        self.emit(zone, &pane, glass, ade20k::WINDOW, id, When::Both);
        let mid = 0.5 * (a[0] + a[1]);
        let bars = [
            mk(mid - 0.03, mid + 0.03, across_mid - 0.04, across_mid + 0.04, z[0], z[1]),
            mk(a[0], a[1], across_mid - 0.04, across_mid + 0.04, z[0], z[0] + 0.05),
            mk(a[0], a[1], across_mid - 0.04, across_mid + 0.04, z[1] - 0.05, z[1]),
        ];
        for b in bars {
            self.emit(zone, &b, frame, ade20k::WINDOW, id, When::Both);
        }
    }

    fn lamp_panels(&mut self, zone: usize, lamps_local: &[[f64; 2]], h: f64) {
        let on = self.mat(Material::Lamp { on: true });
        let off = self.mat(Material::Lamp { on: false });
        let z = self.zones[zone].clone();
        for (k, l) in lamps_local.iter().enumerate() {
            let id = self.new_object(ade20k::CEILING, zone, "lamp", ObjectState::Static);
            let part = Part::Box([l[0] - 0.3, l[1] - 0.3, h - 0.02], [l[0] + 0.3, l[1] + 0.3, h - 0.001]);
            let lit_at_query = !lamp_off(self.cfg, &z.name, k);
            self.emit(zone, &part, on, ade20k::CEILING, id, When::ScanOnly);
            self.emit(zone, &part, if lit_at_query { on } else { off }, ade20k::CEILING, id, When::QueryOnly);
            self.zones[zone].lamps.push(z.to_world([l[0], l[1], h - 0.05]));
        }
    }
}

/// Whether lamp `k` of zone `zone_name` is switched off at query time (at most lamp 0 of a zone).
fn lamp_off(cfg: &SynthConfig, zone_name: &str, k: usize) -> bool {
    let h = zone_name.bytes().fold(0u64, |a, b| crate::noise::mix64(a ^ b as u64));
    k == 0 && unit(hash(cfg.seed ^ 0x11647, &[h])) < cfg.lighting.light_off_probability
}

fn mix(a: u64, b: u64) -> u64 {
    crate::noise::mix64(a ^ b)
}

fn overlaps(a: &[f64; 4], b: &[f64; 4], margin: f64) -> bool {
    a[0] - margin < b[2] && b[0] - margin < a[2] && a[1] - margin < b[3] && b[1] - margin < a[3]
}

fn union_footprint<'p>(parts: impl Iterator<Item = &'p Part>) -> [f64; 4] {
    let mut f = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for p in parts {
        let g = p.footprint();
        f = [f[0].min(g[0]), f[1].min(g[1]), f[2].max(g[2]), f[3].max(g[3])];
    }
    f
}

/// Interior width of each template's rooms.
const TEMPLATE_WIDTH_M: [f64; 3] = [5.0, 6.0, 5.5];
/// Scan positions of each template, as fractions of the room size.
const TEMPLATE_SCANS: [[[f64; 2]; 3]; 3] = [
    [[0.42, 0.42], [0.72, 0.68], [0.3, 0.78]],
    [[0.2, 0.5], [0.8, 0.5], [0.5, 0.15]],
    [[0.5, 0.3], [0.5, 0.75], [0.25, 0.55]],
];

/// Builds the building for `cfg`.
pub fn build(cfg: &SynthConfig) -> Building {
    let bc = &cfg.building;
    let mut b = Builder {
        cfg,
        materials: vec![],
        objects: vec![],
        zones: vec![],
        scan_prims: vec![],
        query_prims: vec![],
        footprints: vec![],
        rng: ChaCha8Rng::seed_from_u64(hash(cfg.seed, &[0xB0_11D])),
        probes: vec![],
    };
    let mut floors = vec![];
    let mut scans = vec![];
    let (t, depth) = (bc.wall_thickness_m, bc.room_depth_m);
    let half = bc.corridor_width_m / 2.0;
    let wall_noise = bc.wall_noise;
    for (fi, floor_name) in bc.floors.iter().enumerate() {
        let z0 = fi as f64 * bc.floor_separation_m;
        let first_zone = b.zones.len();
        // rooms: north side even indices, south side odd ones
        let mut cursor = [0.0f64, 0.0f64];
        let mut room_zones = vec![];
        for ri in 0..bc.rooms_per_floor {
            let template = (ri + fi) % bc.templates;
            let side = ri % 2;
            let w = TEMPLATE_WIDTH_M[template];
            let (origin, flipped) = if side == 0 {
                (Point3::new(cursor[0], half + t, z0), false)
            } else {
                (Point3::new(cursor[1] + w, -(half + t), z0), true)
            };
            cursor[side] += w + t;
            b.zones.push(Zone {
                name: format!("{floor_name}_room{ri:02}"),
                floor: fi,
                key: template,
                origin,
                flipped,
                size: [w, depth],
                lamps: vec![],
            });
            b.footprints.push(vec![]);
            room_zones.push(b.zones.len() - 1);
        }
        let length = cursor[0].max(cursor[1]);
        let x_start = -CORRIDOR_OVERHANG_M;
        let x_end = length + CORRIDOR_OVERHANG_M;
        b.zones.push(Zone {
            name: format!("{floor_name}_corridor"),
            floor: fi,
            key: CORRIDOR_KEY,
            origin: Point3::new(x_start, -half, z0),
            flipped: false,
            size: [x_end - x_start, 2.0 * half],
            lamps: vec![],
        });
        b.footprints.push(vec![]);
        let corridor = b.zones.len() - 1;

        for (ri, &zone) in room_zones.iter().enumerate() {
            build_room(&mut b, zone, ri, wall_noise);
        }
        build_corridor(&mut b, corridor, &room_zones, cursor, wall_noise);
        for zone in first_zone..b.zones.len() {
            b.add_query_time_objects(zone);
        }
        // scans
        for zone in first_zone..b.zones.len() {
            let z = b.zones[zone].clone();
            let slots: Vec<[f64; 2]> = if z.is_corridor() {
                let n = ((z.size[0] - 2.0) / cfg.scans.corridor_spacing_m).floor().max(0.0) as usize + 1;
                (0..n).map(|k| [1.0 + k as f64 * cfg.scans.corridor_spacing_m, z.size[1] / 2.0]).collect()
            } else {
                TEMPLATE_SCANS[z.key][..cfg.scans.per_room]
                    .iter()
                    .map(|f| [f[0] * z.size[0], f[1] * z.size[1]])
                    .collect()
            };
            for (slot, s) in slots.iter().enumerate() {
                let idx = scans.len();
                let pos = z.to_world([s[0], s[1], cfg.scans.height_m]);
                let truth = Isometry3::from_parts(
                    Translation3::from(pos.coords),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), z.yaw()),
                );
                let hs = |i: u64| unit(hash(cfg.seed ^ 0x5CA7, &[idx as u64, i]));
                let misregistered = hs(0) < cfg.scans.misregistered_fraction;
                let stored = if misregistered {
                    let a = hs(1) * 2.0 * PI;
                    let dt = Vector3::new(a.cos(), a.sin(), 0.0) * cfg.scans.misregistration_m;
                    let dr = (if hs(2) < 0.5 { -1.0 } else { 1.0 }) * cfg.scans.misregistration_deg.to_radians();
                    // about the scanner's own vertical axis, then shifted: the error of a
                    // registration does not grow with the distance from the world origin
                    Translation3::from(dt) * truth * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dr)
                } else {
                    truth
                };
                scans.push(ScanSite {
                    name: format!("{floor_name}_{idx:03}"),
                    floor: fi,
                    zone,
                    slot,
                    true_world_from_scan: truth,
                    stored_world_from_scan: stored,
                    misregistered,
                });
            }
        }
        let scan_scene = Bvh::build(std::mem::take(&mut b.scan_prims));
        let query_scene = Bvh::build(std::mem::take(&mut b.query_prims));
        floors.push(Floor {
            name: floor_name.clone(),
            z0,
            zones: (first_zone..b.zones.len()).collect(),
            scan_scene,
            query_scene,
        });
    }
    let lc = &cfg.lighting;
    let scan_lighting = Lighting {
        ambient: lc.ambient,
        lamps: b.zones.iter().map(|z| z.lamps.iter().map(|p| (*p, lc.lamp_power)).collect()).collect(),
        falloff_m: lc.lamp_falloff_m,
    };
    let query_lighting = Lighting {
        ambient: lc.ambient * lc.query_lamp_gain,
        lamps: b
            .zones
            .iter()
            .map(|z| {
                z.lamps
                    .iter()
                    .enumerate()
                    .map(|(k, p)| {
                        (*p, if lamp_off(cfg, &z.name, k) { 0.0 } else { lc.lamp_power * lc.query_lamp_gain })
                    })
                    .collect()
            })
            .collect(),
        falloff_m: lc.lamp_falloff_m,
    };
    Building {
        floors,
        zones: b.zones,
        scans,
        objects: b.objects,
        materials: b.materials,
        scan_lighting,
        query_lighting,
        probes: b.probes,
    }
}

fn build_room(b: &mut Builder, zone: usize, room_index: usize, wall_noise: f64) {
    let cfg = b.cfg;
    let z = b.zones[zone].clone();
    let [w, d] = z.size;
    let (t, h) = (cfg.building.wall_thickness_m, cfg.building.ceiling_height_m);
    let template = z.key;
    let room_seed = hash(cfg.seed, &[0x200A, z.floor as u64, room_index as u64]);
    let recolour = |k: u64| unit(hash(room_seed, &[k])) < cfg.building.recolour_probability;
    let pick = |k: u64, n: usize| (hash(room_seed, &[k, 1]) % n as u64) as usize;
    let wall_tint: [Rgb; 3] = [[0.86, 0.84, 0.78], [0.8, 0.83, 0.85], [0.85, 0.8, 0.72]];
    let wall_mat = b.plain(wall_tint[template], wall_noise);
    let ceiling = b.mat(Material::Tiles { rgb: [0.9, 0.9, 0.88], line: [0.7, 0.7, 0.68], size_m: 0.6, noise: 0.02 });
    let floor_mat = match template {
        0 => b.mat(Material::Carpet { rgb: [0.35, 0.38, 0.45], noise: 0.35 }),
        1 => b.mat(Material::Wood { rgb: [0.62, 0.45, 0.28], dark: [0.45, 0.3, 0.16] }),
        _ => b.mat(Material::Tiles { rgb: [0.7, 0.7, 0.66], line: [0.45, 0.45, 0.42], size_m: 0.5, noise: 0.08 }),
    };
    b.structure(zone, Part::Box([0.0, 0.0, -0.05], [w, d, 0.0]), floor_mat, ade20k::FLOOR, "floor");
    b.structure(zone, Part::Box([0.0, 0.0, h], [w, d, h + 0.05]), ceiling, ade20k::CEILING, "ceiling");
    // walls: the room-side half of the corridor wall (with the door), side walls, outer wall
    let door = [DOOR_X[0], DOOR_X[1], 0.0, DOOR_HEIGHT_M];
    b.wall(zone, 0, [-t / 2.0, w + t / 2.0], [-t / 2.0, 0.0], h, &[door], wall_mat, "wall");
    b.wall(zone, 1, [-t / 2.0, d + t], [-t / 2.0, 0.0], h, &[], wall_mat, "wall");
    b.wall(zone, 1, [-t / 2.0, d + t], [w, w + t / 2.0], h, &[], wall_mat, "wall");
    let windows: Vec<[f64; 2]> = match template {
        0 => vec![[0.8, 2.0], [3.0, 4.2]],
        1 => vec![[1.0, 2.6], [3.4, 5.0]],
        _ => vec![[1.5, 4.0]],
    };
    let openings: Vec<[f64; 4]> = windows.iter().map(|x| [x[0], x[1], WINDOW_Z[0], WINDOW_Z[1]]).collect();
    b.wall(zone, 0, [-t / 2.0, w + t / 2.0], [d, d + t], h, &openings, wall_mat, "wall");
    for x in &windows {
        b.window(zone, 0, *x, d + t / 2.0, WINDOW_Z);
    }
    // door frame and open leaf
    let door_mat = b.mat(Material::Wood { rgb: [0.5, 0.33, 0.2], dark: [0.35, 0.2, 0.1] });
    let frame_mat = b.plain([0.35, 0.35, 0.38], 0.02);
    let full_t = t;
    let frame = vec![
        (Part::Box([DOOR_X[0] - 0.06, -full_t - 0.02, 0.0], [DOOR_X[0], 0.02, DOOR_HEIGHT_M + 0.06]), frame_mat),
        (Part::Box([DOOR_X[1], -full_t - 0.02, 0.0], [DOOR_X[1] + 0.06, 0.02, DOOR_HEIGHT_M + 0.06]), frame_mat),
        (Part::Box([DOOR_X[0], -full_t - 0.02, DOOR_HEIGHT_M], [DOOR_X[1], 0.02, DOOR_HEIGHT_M + 0.06]), frame_mat),
        (
            Part::Box(
                [DOOR_X[1] + 0.01, 0.03, 0.0],
                [DOOR_X[1] + 0.05, 0.03 + DOOR_X[1] - DOOR_X[0], DOOR_HEIGHT_M - 0.01],
            ),
            door_mat,
        ),
    ];
    b.object(zone, ade20k::DOOR, "door", frame, Mobility::Fixed);
    b.footprints[zone].push([DOOR_X[0] - 0.2, 0.0, DOOR_X[1] + 0.3, DOOR_X[1] - DOOR_X[0] + 0.2]);
    let chair_colour = if recolour(1) { CHAIR_COLOURS[pick(1, CHAIR_COLOURS.len())] } else { CHAIR_COLOURS[template] };
    let cab_colour =
        if recolour(2) { CABINET_COLOURS[pick(2, CABINET_COLOURS.len())] } else { CABINET_COLOURS[template] };
    let box_colour = if recolour(3) { [0.75, 0.7, 0.6] } else { [0.62, 0.47, 0.3] };
    let lamps: Vec<[f64; 2]> = vec![[w / 2.0, d * 0.28], [w / 2.0, d * 0.75]];
    match template {
        0 => {
            // office: two desks under the windows with monitors and chairs, a bookshelf, a board
            for (x0, x1) in [(0.6, 2.2), (2.8, 4.4)] {
                b.table(zone, [x0, d - 0.8], [x1, d - 0.05], 0.75, ade20k::TABLE, false);
                b.monitor(zone, 0.5 * (x0 + x1), d - 0.3, 0.75, true);
                b.chair(zone, 0.5 * (x0 + x1), d - 1.15, chair_colour, false);
            }
            b.bookshelf(zone, [w - 0.38, 1.4], [w, 3.2], 2.0, 5, room_seed ^ 1);
            b.board(zone, Part::Box([0.0, 1.6, 1.0], [0.02, 3.0, 1.9]), room_seed ^ 2);
            b.poster(zone, Part::Box([2.2, 0.0, 1.2], [2.9, 0.02, 2.1]), false, room_seed ^ 3);
            b.poster(zone, Part::Box([0.0, 3.4, 1.1], [0.02, 4.0, 1.9]), false, room_seed ^ 4);
            b.cabinet(zone, [3.2, 0.02, 0.0], [4.6, 0.5, 1.1], cab_colour);
            b.plant(zone, 0.35, d - 1.3);
            b.cardboard_box(zone, 4.3, 1.2, 0.0, 0.5, box_colour, Mobility::Floor);
            b.bin(zone, 2.5, d - 0.3);
            b.column(zone, [w - 0.45, d - 0.45], [w, d], h);
            let rug = b.mat(Material::Carpet { rgb: [0.55, 0.25, 0.2], noise: 0.5 });
            b.object(
                zone,
                ade20k::RUG,
                "rug",
                vec![(Part::Box([1.6, 1.4, 0.0], [3.4, 2.8, 0.01]), rug)],
                Mobility::Fixed,
            );
        }
        1 => {
            // meeting room: central table with chairs, painting, board, low cabinet
            b.table(zone, [1.8, 1.6], [4.2, 3.4], 0.74, ade20k::TABLE, true);
            for k in 0..3 {
                let x = 2.2 + k as f64 * 0.8;
                b.chair(zone, x, 1.25, chair_colour, false);
                b.chair(zone, x, 3.75, chair_colour, true);
            }
            b.poster(zone, Part::Box([w - 0.02, 1.5, 1.1], [w, 3.3, 2.1]), true, room_seed ^ 5);
            b.board(zone, Part::Box([0.0, 1.2, 0.9], [0.02, 3.6, 2.0]), room_seed ^ 6);
            b.cabinet(zone, [2.8, d - 0.45, 0.0], [3.3, d - 0.02, 0.8], cab_colour);
            b.monitor(zone, 3.05, d - 0.25, 0.8, true);
            b.poster(zone, Part::Box([2.4, 0.0, 1.2], [3.1, 0.02, 2.1]), false, room_seed ^ 7);
            b.plant(zone, w - 0.4, d - 0.4);
            b.plant(zone, 0.4, d - 0.4);
            b.bin(zone, w - 0.3, 0.4);
            b.column(zone, [0.0, d / 2.0 - 0.2], [0.25, d / 2.0 + 0.2], h);
            b.column(zone, [w - 0.25, 0.0], [w, 0.4], h);
        }
        _ => {
            // lab: benches along both side walls, shelves with boxes, a pillar in the middle
            for x in [0.0, w - 0.75] {
                b.table(zone, [x, 1.3], [x + 0.75, 4.0], 0.9, ade20k::TABLE, false);
                b.monitor(zone, x + 0.375, 2.0, 0.9, false);
                b.cardboard_box(zone, x + 0.375, 3.3, 0.9, 0.35, box_colour, Mobility::Surface);
            }
            let shelf_wood = b.mat(Material::Wood { rgb: [0.5, 0.5, 0.52], dark: [0.4, 0.4, 0.42] });
            let mut frame = vec![];
            for k in 0..4 {
                let z = 0.05 + k as f64 * 0.6;
                frame.push((Part::Box([1.3, d - 0.5, z], [4.2, d - 0.02, z + 0.03]), shelf_wood));
            }
            frame.push((Part::Box([1.3, d - 0.5, 0.0], [1.33, d - 0.02, 2.0]), shelf_wood));
            frame.push((Part::Box([4.17, d - 0.5, 0.0], [4.2, d - 0.02, 2.0]), shelf_wood));
            b.object(zone, ade20k::SHELF, "shelf", frame, Mobility::Fixed);
            for k in 0..3 {
                let z = 0.08 + k as f64 * 0.6;
                for j in 0..3 {
                    let x = 1.7 + j as f64 * 1.0;
                    let c = [0.62 - 0.1 * j as f64, 0.47, 0.3 + 0.1 * k as f64];
                    b.cardboard_box(zone, x, d - 0.26, z, 0.4, c, Mobility::Fixed);
                }
            }
            b.column(zone, [w / 2.0 - 0.2, d / 2.0 - 0.2], [w / 2.0 + 0.2, d / 2.0 + 0.2], h);
            b.board(zone, Part::Box([2.3, 0.0, 1.0], [4.0, 0.02, 1.9]), room_seed ^ 8);
            b.poster(zone, Part::Box([0.0, 4.2, 1.1], [0.02, 4.8, 1.9]), false, room_seed ^ 9);
            b.poster(zone, Part::Box([w - 0.02, 0.3, 1.1], [w, 0.9, 1.9]), false, room_seed ^ 10);
            b.chair(zone, 1.1, 2.0, chair_colour, false);
            b.chair(zone, w - 1.1, 2.6, chair_colour, true);
            b.cardboard_box(zone, 1.0, 0.9, 0.0, 0.5, box_colour, Mobility::Floor);
            b.plant(zone, w - 0.4, 0.5);
        }
    }
    b.lamp_panels(zone, &lamps, h);
    let probe_local = [0.001, d * 0.5, 1.5];
    let zz = b.zones[zone].clone();
    let n = zz.world_from_local().rotation * Vector3::new(1.0, 0.0, 0.0);
    b.probes.push((format!("{}/left_wall", zz.name), zone, zz.to_world(probe_local), n));
}

fn build_corridor(b: &mut Builder, zone: usize, rooms: &[usize], cursor: [f64; 2], wall_noise: f64) {
    let cfg = b.cfg;
    let z = b.zones[zone].clone();
    let [len, width] = z.size;
    let (t, h) = (cfg.building.wall_thickness_m, cfg.building.ceiling_height_m);
    let seed = hash(cfg.seed, &[0xC0_88, z.floor as u64]);
    let wall_mat = b.plain([0.88, 0.87, 0.84], wall_noise);
    let floor_mat = b.mat(Material::Tiles { rgb: [0.62, 0.6, 0.56], line: [0.4, 0.4, 0.38], size_m: 0.6, noise: 0.1 });
    let ceiling = b.mat(Material::Tiles { rgb: [0.92, 0.92, 0.9], line: [0.72, 0.72, 0.7], size_m: 0.6, noise: 0.02 });
    b.structure(zone, Part::Box([0.0, 0.0, -0.05], [len, width, 0.0]), floor_mat, ade20k::FLOOR, "floor");
    b.structure(zone, Part::Box([0.0, 0.0, h], [len, width, h + 0.05]), ceiling, ade20k::CEILING, "ceiling");
    // corridor-side halves of the room walls, with door openings; gaps past the rooms are walls
    let x0 = -z.origin.x; // local x of world x = 0
    let mut doors: [Vec<[f64; 4]>; 2] = [vec![], vec![]];
    for &r in rooms {
        let rz = &b.zones[r];
        let a = rz.to_world([DOOR_X[0], 0.0, 0.0]).x;
        let c = rz.to_world([DOOR_X[1], 0.0, 0.0]).x;
        let side = if rz.flipped { 0 } else { 1 };
        doors[side].push([a.min(c) + x0, a.max(c) + x0, 0.0, DOOR_HEIGHT_M]);
    }
    // side 1 = north (local y = width), side 0 = south (local y = 0)
    b.wall(zone, 0, [0.0, len], [width, width + t / 2.0], h, &doors[1], wall_mat, "wall");
    b.wall(zone, 0, [0.0, len], [-t / 2.0, 0.0], h, &doors[0], wall_mat, "wall");
    let end_window = [width * 0.25, width * 0.75, WINDOW_Z[0], WINDOW_Z[1]];
    b.wall(zone, 1, [-t, width + t], [-t, 0.0], h, &[end_window], wall_mat, "wall");
    b.window(zone, 1, [end_window[0], end_window[1]], -t / 2.0, WINDOW_Z);
    b.wall(zone, 1, [-t, width + t], [len, len + t], h, &[], wall_mat, "wall");
    let door_mat = b.mat(Material::Wood { rgb: [0.45, 0.3, 0.18], dark: [0.3, 0.18, 0.08] });
    b.object(
        zone,
        ade20k::DOOR,
        "door",
        vec![(Part::Box([len - 0.03, width * 0.3, 0.0], [len, width * 0.3 + 0.95, DOOR_HEIGHT_M]), door_mat)],
        Mobility::Fixed,
    );
    // pilasters at every room boundary, decorations between doors
    let _ = cursor;
    for (side, y0, y1) in [(1usize, width - 0.2, width), (0usize, 0.0, 0.2)] {
        let mut x = 0.7;
        let mut k = 0u64;
        while x + 0.9 < len - 0.5 {
            let free = doors[side].iter().all(|d| x + 0.9 < d[0] - 0.25 || x > d[1] + 0.25);
            if free {
                let r = unit(hash(seed, &[side as u64, k]));
                let face = if side == 1 { [width - 0.02, width] } else { [0.0, 0.02] };
                if r < 0.3 {
                    b.poster(zone, Part::Box([x, face[0], 1.1], [x + 0.6, face[1], 1.95]), false, hash(seed, &[k, 77]));
                } else if r < 0.5 {
                    b.board(zone, Part::Box([x, face[0], 1.0], [x + 0.9, face[1], 1.8]), hash(seed, &[k, 78]));
                } else if r < 0.65 {
                    b.column(zone, [x + 0.3, y0], [x + 0.65, y1], h);
                } else if r < 0.75 {
                    let py = if side == 1 { width - 0.35 } else { 0.35 };
                    b.plant(zone, x + 0.45, py);
                }
            }
            x += 1.6;
            k += 1;
        }
    }
    let n_lamps = (len / 2.5).floor().max(1.0) as usize;
    let lamps: Vec<[f64; 2]> = (0..n_lamps).map(|k| [(k as f64 + 0.5) * len / n_lamps as f64, width / 2.0]).collect();
    b.lamp_panels(zone, &lamps, h);
    let probe = [len * 0.5, 0.001, 1.5];
    let zz = b.zones[zone].clone();
    b.probes.push((format!("{}/south_wall", zz.name), zone, zz.to_world(probe), Vector3::new(0.0, 1.0, 0.0)));
}
