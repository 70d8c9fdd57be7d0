//! Rendering: panoramic scans, perspective cut-outs and query photos, plus what a segmentation
//! network and a normal network would predict for an image.

use crate::building::{Building, Lighting, ScanSite};
use crate::config::{NormalsConfig, SemanticsConfig};
use crate::material::{Material, Rgb};
use crate::noise::{gauss, hash, unit, value3};
use crate::scene::{Bvh, Hit};
use crate::shade::{Response, radiance};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use rp_core::{Grid, Intrinsics, Iso3, ade20k};
use std::collections::BTreeMap;

/// Largest distance any ray travels (the building is far smaller).
pub const FAR_M: f64 = 1.0e3;

/// Everything known about one rendered pixel.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Colour after the camera response, 8-bit units, unrounded.
    pub rgb: Rgb,
    pub class: u16,
    pub object: u32,
    /// Distance along the unit ray; infinite where nothing was hit.
    pub range: f64,
    pub point: Point3<f64>,
    pub normal_world: Vector3<f64>,
    /// Glass: the scanner gets no return here.
    pub window: bool,
}

impl Sample {
    fn empty() -> Self {
        Sample {
            rgb: [0.0; 3],
            class: ade20k::UNLABELLED,
            object: 0,
            range: f64::INFINITY,
            point: Point3::origin(),
            normal_world: Vector3::zeros(),
            window: false,
        }
    }

    pub fn is_hit(&self) -> bool {
        self.range.is_finite()
    }
}

/// Casts one unit ray and shades the hit.
pub fn shade_ray(
    building: &Building,
    scene: &Bvh,
    lighting: &Lighting,
    response: &Response,
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
) -> Sample {
    let Some(hit) = scene.cast(origin, dir, FAR_M) else { return Sample::empty() };
    sample_of(building, scene, lighting, response, &hit)
}

fn sample_of(building: &Building, scene: &Bvh, lighting: &Lighting, response: &Response, hit: &Hit) -> Sample {
    let prim = &scene.prims[hit.prim as usize];
    let window = matches!(building.materials[prim.material as usize], Material::Window);
    Sample {
        rgb: response.apply_f(radiance(building, scene, lighting, hit)),
        class: prim.class,
        object: prim.object,
        range: hit.t,
        point: hit.point,
        normal_world: hit.normal,
        window,
    }
}

/// Renders a pinhole view, rows in parallel, results in row order.
pub fn render_view(
    building: &Building,
    scene: &Bvh,
    lighting: &Lighting,
    response: &Response,
    k: &Intrinsics,
    camera_from_world: &Iso3,
) -> Vec<Sample> {
    let world_from_camera = camera_from_world.inverse();
    let origin = Point3::from(world_from_camera.translation.vector);
    let rows: Vec<Vec<Sample>> = (0..k.height)
        .into_par_iter()
        .map(|y| {
            (0..k.width)
                .map(|x| {
                    let d = world_from_camera.rotation * k.ray(x as f64, y as f64).normalize();
                    shade_ray(building, scene, lighting, response, &origin, &d)
                })
                .collect()
        })
        .collect();
    rows.into_iter().flatten().collect()
}

/// Parameters of a scanner capture.
pub struct ScanCapture<'a> {
    pub rows: usize,
    pub cols: usize,
    pub max_range_m: f64,
    pub range_noise_m: f64,
    pub response: &'a Response,
    pub noise_key: u64,
}

/// One rendered panoramic scan.
pub struct Panorama {
    /// xyz in the scan frame, NaN where the scanner got no return.
    pub xyz: Grid<f32>,
    pub rgb: Grid<u8>,
    /// Points per object id.
    pub seen: BTreeMap<u32, usize>,
    /// What the scanner saw in each cell (row-major), for the cut-outs resampled from it.
    pub samples: Vec<Sample>,
}

impl Panorama {
    /// The cell whose direction is nearest to `d` (scan frame, unit): the inverse of
    /// [`crate::panorama::panorama_direction`].
    pub fn cell(&self, d: &Vector3<f64>) -> usize {
        crate::panorama::panorama_cell(d, self.xyz.height, self.xyz.width)
    }
}

/// Renders one panoramic scan: xyz in the scan frame (NaN = no return), rgb, what each cell saw.
pub fn render_scan(building: &Building, site: &ScanSite, cap: &ScanCapture) -> Panorama {
    let floor = &building.floors[site.floor];
    let scene = &floor.scan_scene;
    let origin = Point3::from(site.true_world_from_scan.translation.vector);
    let rot = site.true_world_from_scan.rotation;
    // the column directions, once (the same numbers `panorama_direction` computes)
    let azimuths: Vec<(f64, f64)> = (0..cap.cols)
        .map(|c| {
            let az = (c as f64 + 0.5) / cap.cols as f64 * std::f64::consts::TAU;
            (az.cos(), az.sin())
        })
        .collect();
    let rows: Vec<(Vec<f32>, Vec<u8>, Vec<Sample>)> = (0..cap.rows)
        .into_par_iter()
        .map(|r| {
            let mut xyz = Vec::with_capacity(cap.cols * 3);
            let mut rgb = Vec::with_capacity(cap.cols * 3);
            let mut samples = Vec::with_capacity(cap.cols);
            let el = std::f64::consts::FRAC_PI_2 - (r as f64 + 0.5) / cap.rows as f64 * std::f64::consts::PI;
            let (ce, se) = (el.cos(), el.sin());
            for (c, &(ca, sa)) in azimuths.iter().enumerate() {
                let d = Vector3::new(ce * ca, ce * sa, se);
                let s = shade_ray(building, scene, &building.scan_lighting, cap.response, &origin, &(rot * d));
                if s.is_hit() && !s.window && s.range <= cap.max_range_m {
                    let noise = cap.range_noise_m * gauss(hash(cap.noise_key, &[r as u64, c as u64]));
                    let p = d * (s.range + noise);
                    xyz.extend([p.x as f32, p.y as f32, p.z as f32]);
                    rgb.extend(s.rgb.map(|v| v.round().clamp(0.0, 255.0) as u8));
                } else {
                    xyz.extend([f32::NAN; 3]);
                    rgb.extend([0u8; 3]);
                }
                samples.push(s);
            }
            (xyz, rgb, samples)
        })
        .collect();
    let mut xyz = Vec::with_capacity(cap.rows * cap.cols * 3);
    let mut rgb = Vec::with_capacity(cap.rows * cap.cols * 3);
    let mut samples = Vec::with_capacity(cap.rows * cap.cols);
    let mut seen = BTreeMap::new();
    for (x, c, row) in rows {
        for (i, s) in row.iter().enumerate() {
            if !x[3 * i].is_nan() {
                *seen.entry(s.object).or_insert(0) += 1;
            }
        }
        xyz.extend(x);
        rgb.extend(c);
        samples.extend(row);
    }
    Panorama {
        xyz: Grid { width: cap.cols, height: cap.rows, channels: 3, data: xyz },
        rgb: Grid { width: cap.cols, height: cap.rows, channels: 3, data: rgb },
        seen,
        samples,
    }
}

/// A cut-out's `camera_from_scan` in InLoc's convention (`P_db.m`, whose file names
/// `<scene>_cutout_<scan>_<θ>_<φ>` carry these angles): rotation `Rp(−φ) · Ry(−θ) · R_s2p` with
/// `R_s2p` = rows (0, 1, 0), (0, 0, −1), (−1, 0, 0), `Rp` about x, `Ry` about y; camera at the
/// scan origin. The camera looks along azimuth `π − θ` (counter-clockwise from +x) at elevation
/// `φ`, image y as close to scan −z as possible, no roll. rp-inloc's `cutout_camera_from_scan`
/// (degrees) is the same function, tested equal.
pub fn cutout_camera_from_scan(theta_rad: f64, phi_rad: f64) -> Iso3 {
    let (sp, cp) = (-phi_rad).sin_cos();
    let (sy, cy) = (-theta_rad).sin_cos();
    let rp = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, cp, -sp, 0.0, sp, cp);
    let ry = nalgebra::Matrix3::new(cy, 0.0, sy, 0.0, 1.0, 0.0, -sy, 0.0, cy);
    let s2p = nalgebra::Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0);
    let r = nalgebra::Rotation3::from_matrix_unchecked(rp * ry * s2p);
    Iso3::from_parts(nalgebra::Translation3::identity(), UnitQuaternion::from_rotation_matrix(&r))
}

/// Converts rendered samples into an 8-bit image, optionally blurred and noised.
pub fn to_rgb(samples: &[Sample], w: usize, h: usize, blur_sigma_px: f64, noise_sigma: f64, key: u64) -> Grid<u8> {
    let mut planes: Vec<Vec<f64>> = (0..3).map(|c| samples.iter().map(|s| s.rgb[c]).collect()).collect();
    if blur_sigma_px > 0.0 {
        for p in planes.iter_mut() {
            *p = gaussian_blur(p, w, h, blur_sigma_px);
        }
    }
    let mut data = Vec::with_capacity(w * h * 3);
    for i in 0..w * h {
        for (c, p) in planes.iter().enumerate() {
            let n = if noise_sigma > 0.0 { noise_sigma * gauss(hash(key, &[i as u64, c as u64])) } else { 0.0 };
            data.push((p[i] + n).round().clamp(0.0, 255.0) as u8);
        }
    }
    Grid { width: w, height: h, channels: 3, data }
}

/// Separable Gaussian blur with clamped borders.
pub fn gaussian_blur(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp()).collect();
    let norm: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / norm).collect();
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (j, k) in kernel.iter().enumerate() {
                let xx = (x as isize + j as isize - r).clamp(0, w as isize - 1) as usize;
                acc += k * src[y * w + xx];
            }
            tmp[y * w + x] = acc;
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (j, k) in kernel.iter().enumerate() {
                let yy = (y as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
                acc += k * tmp[yy * w + x];
            }
            out[y * w + x] = acc;
        }
    }
    out
}

/// The class a segmentation network would plausibly confuse a class with.
pub fn confusable(class: u16) -> Option<u16> {
    use crate::building::extra_classes::*;
    use ade20k::*;
    Some(match class {
        POSTER => PAINTING,
        PAINTING => POSTER,
        BULLETIN_BOARD => POSTER,
        CABINET => SHELF,
        SHELF => CABINET,
        BOX => CABINET,
        CHAIR => ARMCHAIR,
        TABLE => DESK,
        MONITOR => TELEVISION,
        COLUMN => WALL,
        DOOR => WALL,
        RUG => FLOOR,
        TRASH_CAN => BOX,
        BOOK => SHELF,
        _ => return None,
    })
}

/// Predicted ADE20K labels from the true class and object maps: confused classes, missed small
/// objects, wobbly boundaries.
pub fn predict_labels(samples: &[Sample], w: usize, h: usize, cfg: &SemanticsConfig, key: u64) -> Grid<u16> {
    // per-object area
    let mut area: BTreeMap<u32, (usize, u16)> = BTreeMap::new();
    for s in samples {
        if s.is_hit() {
            area.entry(s.object).or_insert((0, s.class)).0 += 1;
        }
    }
    let mut relabel: BTreeMap<u32, Option<u16>> = BTreeMap::new(); // None = missed
    for (&obj, &(a, class)) in &area {
        let u = |i: u64| unit(hash(key, &[obj as u64, i]));
        if a < cfg.small_object_px && u(0) < cfg.miss_small_probability && confusable(class).is_some() {
            relabel.insert(obj, None);
        } else if u(1) < cfg.confusion_probability
            && let Some(c) = confusable(class)
        {
            relabel.insert(obj, Some(c));
        }
    }
    // missed objects take the most common label around them
    let mut border: BTreeMap<u32, BTreeMap<u16, usize>> = BTreeMap::new();
    for y in 0..h {
        for x in 0..w {
            let s = &samples[y * w + x];
            if !matches!(relabel.get(&s.object), Some(None)) || !s.is_hit() {
                continue;
            }
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                    continue;
                }
                let n = &samples[yy as usize * w + xx as usize];
                if n.object != s.object && n.is_hit() {
                    *border.entry(s.object).or_default().entry(n.class).or_insert(0) += 1;
                }
            }
        }
    }
    let fill: BTreeMap<u32, u16> = border
        .iter()
        .map(|(o, hist)| {
            (*o, hist.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0))).map_or(ade20k::WALL, |e| *e.0))
        })
        .collect();
    let base: Vec<u16> = samples
        .iter()
        .map(|s| match relabel.get(&s.object) {
            _ if !s.is_hit() => ade20k::UNLABELLED,
            Some(Some(c)) => *c,
            Some(None) => fill.get(&s.object).copied().unwrap_or(ade20k::WALL),
            None => s.class,
        })
        .collect();
    // boundary wobble: read the label at a smoothly displaced position
    let amp = cfg.boundary_wobble_px;
    let period = cfg.wobble_period_px.max(1.0);
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f64 / period, y as f64 / period);
            let dx = amp * (2.0 * value3(key ^ 0xA, fx, fy, 0.0) - 1.0);
            let dy = amp * (2.0 * value3(key ^ 0xB, fx, fy, 0.0) - 1.0);
            let xx = (x as f64 + dx).round().clamp(0.0, w as f64 - 1.0) as usize;
            let yy = (y as f64 + dy).round().clamp(0.0, h as f64 - 1.0) as usize;
            data.push(base[yy * w + xx]);
        }
    }
    Grid { width: w, height: h, channels: 1, data }
}

/// Predicted camera-frame unit normals: smoothed, rotated by a per-image bias, noisy. Zero where
/// nothing was hit.
pub fn predict_normals(
    samples: &[Sample],
    w: usize,
    h: usize,
    camera_from_world: &Iso3,
    cfg: &NormalsConfig,
    key: u64,
) -> Grid<f32> {
    let rot = camera_from_world.rotation;
    let cam: Vec<Vector3<f64>> =
        samples.iter().map(|s| if s.is_hit() { rot * s.normal_world } else { Vector3::zeros() }).collect();
    // box filter via summed-area tables
    let r = cfg.smooth_radius_px as i64;
    let mut sat = vec![Vector3::zeros(); (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = Vector3::zeros();
        for x in 0..w {
            row += cam[y * w + x];
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    let axis = Vector3::new(gauss(hash(key, &[1])), gauss(hash(key, &[2])), gauss(hash(key, &[3])));
    let bias = match nalgebra::Unit::try_new(axis, 1e-9) {
        Some(a) => UnitQuaternion::from_axis_angle(&a, cfg.bias_deg.to_radians()),
        None => UnitQuaternion::identity(),
    };
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !samples[i].is_hit() {
                data.extend([0.0f32; 3]);
                continue;
            }
            let (x0, x1) = ((x as i64 - r).max(0) as usize, ((x as i64 + r + 1).min(w as i64)) as usize);
            let (y0, y1) = ((y as i64 - r).max(0) as usize, ((y as i64 + r + 1).min(h as i64)) as usize);
            let s = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0] + sat[y0 * (w + 1) + x0];
            let noise = Vector3::new(
                gauss(hash(key, &[i as u64, 10])),
                gauss(hash(key, &[i as u64, 11])),
                gauss(hash(key, &[i as u64, 12])),
            ) * cfg.noise_sigma;
            let mut n = bias * s.try_normalize(1e-9).unwrap_or(cam[i]) + noise;
            if n.norm() < 1e-9 {
                n = cam[i];
            }
            let n = n.normalize();
            data.extend([n.x as f32, n.y as f32, n.z as f32]);
        }
    }
    Grid { width: w, height: h, channels: 3, data }
}

/// Whether world point `p` is seen from the scanner of `site` (line of sight in the scan-time
/// scene, within range, not behind glass).
pub fn visible_from(building: &Building, site: &ScanSite, p: &Point3<f64>, max_range_m: f64) -> bool {
    let o = Point3::from(site.true_world_from_scan.translation.vector);
    let v = p - o;
    let dist = v.norm();
    if dist > max_range_m || dist < 1e-6 {
        return false;
    }
    let d = v / dist;
    let tol = VISIBILITY_TOLERANCE_M + VISIBILITY_TOLERANCE_REL * dist;
    match building.floors[site.floor].scan_scene.cast(&o, &d, dist + tol) {
        Some(hit) => {
            let prim = &building.floors[site.floor].scan_scene.prims[hit.prim as usize];
            hit.t >= dist - tol && !matches!(building.materials[prim.material as usize], Material::Window)
        }
        None => false,
    }
}

/// Absolute and relative tolerance of the line-of-sight test.
const VISIBILITY_TOLERANCE_M: f64 = 0.02;
const VISIBILITY_TOLERANCE_REL: f64 = 0.005;
