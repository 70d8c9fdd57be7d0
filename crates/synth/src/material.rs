//! Procedural materials: faint-noise walls, tiles, wood, carpet, posters, bulletin boards, books,
//! windows, screens and lamps. Albedos are display-referred RGB in `[0, 1]`.

use crate::noise::{fbm3, hash, unit, value3};
use nalgebra::{Point3, Vector3};

/// An RGB triple in `[0, 1]`.
pub type Rgb = [f64; 3];

/// Kind of a rectangle drawn on a poster or board, in face coordinates.
#[derive(Clone, Debug, PartialEq)]
pub enum MarkKind {
    Solid,
    /// Horizontal dark stripes with gaps, like lines of text.
    Text,
    Disc,
}

/// One mark of a design: `[u0, v0, u1, v1]` in face coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct Mark {
    pub rect: [f64; 4],
    pub rgb: Rgb,
    pub kind: MarkKind,
}

/// A poster, painting or bulletin board face.
#[derive(Clone, Debug, PartialEq)]
pub struct Design {
    pub background: Rgb,
    /// Cork-like noisy background instead of a flat one.
    pub cork: bool,
    pub marks: Vec<Mark>,
    pub seed: u64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Material {
    /// Flat colour with faint noise of relative amplitude `noise` and feature size `scale_m`.
    Plain {
        rgb: Rgb,
        noise: f64,
        scale_m: f64,
    },
    /// Square tiles with grout lines.
    Tiles {
        rgb: Rgb,
        line: Rgb,
        size_m: f64,
        noise: f64,
    },
    /// Wood grain along the longest horizontal axis.
    Wood {
        rgb: Rgb,
        dark: Rgb,
    },
    /// Fine, strong noise.
    Carpet {
        rgb: Rgb,
        noise: f64,
    },
    Design(Design),
    /// Rows of book spines.
    Books {
        seed: u64,
    },
    /// Leafy noise.
    Foliage {
        seed: u64,
    },
    /// Glass: the scanner gets no return; photos see the bright outside.
    Window,
    /// A monitor screen showing something, slightly emissive.
    Screen {
        seed: u64,
    },
    /// A lamp panel; `on = false` renders a dull panel.
    Lamp {
        on: bool,
    },
}

const TEXT_LINE_PERIOD: f64 = 0.07;
const WINDOW_RADIANCE: f64 = 1.6;
const LAMP_RADIANCE: f64 = 1.8;
const SCREEN_RADIANCE: f64 = 0.5;

impl Material {
    /// A random poster or painting design.
    pub fn poster(seed: u64, painting: bool) -> Material {
        let r = |i: u64| unit(hash(seed, &[i]));
        let colour = |i: u64| [r(i), r(i + 1), r(i + 2)];
        let mut marks = Vec::new();
        let n = 2 + (r(10) * 4.0) as u64;
        for k in 0..n {
            let b = 100 + 10 * k;
            let (u0, v0) = (r(b) * 0.7, r(b + 1) * 0.7);
            let (w, h) = (0.15 + r(b + 2) * 0.5, 0.1 + r(b + 3) * 0.5);
            let kind = if painting {
                if r(b + 4) < 0.5 { MarkKind::Disc } else { MarkKind::Solid }
            } else if r(b + 4) < 0.4 {
                MarkKind::Text
            } else if r(b + 4) < 0.6 {
                MarkKind::Disc
            } else {
                MarkKind::Solid
            };
            let rgb = if kind == MarkKind::Text { [0.1, 0.1, 0.12] } else { colour(b + 5) };
            marks.push(Mark { rect: [u0, v0, (u0 + w).min(0.95), (v0 + h).min(0.95)], rgb, kind });
        }
        if !painting {
            // a title bar near the top
            marks.push(Mark { rect: [0.08, 0.78, 0.92, 0.9], rgb: colour(50), kind: MarkKind::Solid });
        }
        let bg = if painting { colour(60) } else { [0.75 + 0.25 * r(61), 0.75 + 0.25 * r(62), 0.7 + 0.3 * r(63)] };
        Material::Design(Design { background: bg, cork: false, marks, seed })
    }

    /// A cork board with pinned papers.
    pub fn bulletin_board(seed: u64) -> Material {
        let r = |i: u64| unit(hash(seed, &[i]));
        let mut marks = Vec::new();
        let n = 4 + (r(1) * 6.0) as u64;
        for k in 0..n {
            let b = 10 + 10 * k;
            let (u0, v0) = (0.03 + r(b) * 0.75, 0.05 + r(b + 1) * 0.65);
            let (w, h) = (0.12 + r(b + 2) * 0.15, 0.18 + r(b + 3) * 0.15);
            let paper = if r(b + 4) < 0.6 { [0.95, 0.95, 0.92] } else { [0.95, 0.9, 0.45] };
            marks.push(Mark { rect: [u0, v0, u0 + w, v0 + h], rgb: paper, kind: MarkKind::Solid });
            marks.push(Mark {
                rect: [u0 + 0.02, v0 + 0.02, u0 + w - 0.02, v0 + h * 0.8],
                rgb: [0.15, 0.15, 0.2],
                kind: MarkKind::Text,
            });
        }
        Material::Design(Design { background: [0.62, 0.45, 0.28], cork: true, marks, seed })
    }

    /// Light the surface emits by itself (windows, lamps, screens), in linear units.
    pub fn emission(&self, uv: [f64; 2], point: &Point3<f64>) -> Option<Rgb> {
        match self {
            Material::Window => {
                let v = uv[1];
                let sky = [0.75 + 0.2 * v, 0.85 + 0.1 * v, 1.0];
                // a building across the street in the lower part
                let skyline = 0.35 + 0.15 * value3(11, point.x * 0.7 + point.y * 0.7, 0.0, 0.0);
                let c = if v < skyline { [0.55, 0.5, 0.47] } else { sky };
                Some(c.map(|x| x * WINDOW_RADIANCE))
            }
            Material::Lamp { on: true } => Some([LAMP_RADIANCE, LAMP_RADIANCE, LAMP_RADIANCE * 0.95]),
            Material::Screen { seed } => {
                let (u, v) = (uv[0], uv[1]);
                let band = ((v * 8.0).floor() as u64).wrapping_add(*seed);
                let lit = unit(hash(*seed, &[band])) < 0.6 && (u * 10.0).fract() < 0.8;
                let c = if lit { [0.5, 0.6, 0.8] } else { [0.1, 0.15, 0.3] };
                Some(c.map(|x| x * SCREEN_RADIANCE))
            }
            _ => None,
        }
    }

    /// Diffuse albedo at a surface point.
    pub fn albedo(&self, point: &Point3<f64>, normal: &Vector3<f64>, uv: [f64; 2]) -> Rgb {
        match self {
            Material::Plain { rgb, noise, scale_m } => {
                let s = 1.0 / scale_m.max(1e-3);
                let n = fbm3(3, point.x * s, point.y * s, point.z * s, 3) - 0.5;
                rgb.map(|c| (c * (1.0 + 2.0 * noise * n)).clamp(0.0, 1.0))
            }
            Material::Tiles { rgb, line, size_m, noise } => {
                let (a, b) = face_coords(point, normal);
                let fa = (a / size_m).rem_euclid(1.0);
                let fb = (b / size_m).rem_euclid(1.0);
                let grout = 0.02;
                if fa < grout || fb < grout {
                    return *line;
                }
                let tile = hash(5, &[(a / size_m).floor() as i64 as u64, (b / size_m).floor() as i64 as u64]);
                let t = (unit(tile) - 0.5) * noise;
                let n = (fbm3(9, point.x * 8.0, point.y * 8.0, point.z * 8.0, 2) - 0.5) * noise;
                rgb.map(|c| (c * (1.0 + t + n)).clamp(0.0, 1.0))
            }
            Material::Wood { rgb, dark } => {
                let (a, b) = face_coords(point, normal);
                let g = fbm3(21, a * 0.8, b * 12.0, 0.0, 3);
                let ring = (0.5 + 0.5 * (b * 40.0 + g * 12.0).sin()).powi(3);
                mix(rgb, dark, ring * 0.6)
            }
            Material::Carpet { rgb, noise } => {
                let n = value3(31, point.x * 60.0, point.y * 60.0, point.z * 60.0) - 0.5;
                let m = fbm3(32, point.x * 3.0, point.y * 3.0, point.z * 3.0, 2) - 0.5;
                rgb.map(|c| (c * (1.0 + noise * (n + m))).clamp(0.0, 1.0))
            }
            Material::Design(d) => design_albedo(d, uv, point),
            Material::Books { seed } => books_albedo(*seed, point, normal, uv),
            Material::Foliage { seed } => {
                let n = fbm3(*seed, point.x * 9.0, point.y * 9.0, point.z * 9.0, 3);
                let leaf = if n > 0.45 { [0.2, 0.5, 0.15] } else { [0.08, 0.25, 0.07] };
                leaf.map(|c| c * (0.7 + 0.6 * n))
            }
            Material::Window => [0.9, 0.9, 0.9],
            Material::Screen { .. } => [0.05, 0.05, 0.06],
            Material::Lamp { .. } => [0.8, 0.8, 0.8],
        }
    }
}

fn mix(a: &Rgb, b: &Rgb, t: f64) -> Rgb {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// Two in-plane coordinates of a point on an axis-aligned face.
fn face_coords(p: &Point3<f64>, n: &Vector3<f64>) -> (f64, f64) {
    if n.z.abs() > 0.5 {
        (p.x, p.y)
    } else if n.x.abs() > 0.5 {
        (p.y, p.z)
    } else {
        (p.x, p.z)
    }
}

fn design_albedo(d: &Design, uv: [f64; 2], point: &Point3<f64>) -> Rgb {
    let (u, v) = (uv[0], uv[1]);
    for m in d.marks.iter().rev() {
        let [u0, v0, u1, v1] = m.rect;
        if u < u0 || u > u1 || v < v0 || v > v1 {
            continue;
        }
        match m.kind {
            MarkKind::Solid => return m.rgb,
            MarkKind::Disc => {
                let (cu, cv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0);
                let (ru, rv) = ((u1 - u0) / 2.0, (v1 - v0) / 2.0);
                if ((u - cu) / ru).powi(2) + ((v - cv) / rv).powi(2) <= 1.0 {
                    return m.rgb;
                }
            }
            MarkKind::Text => {
                let line = ((v - v0) / ((v1 - v0) * TEXT_LINE_PERIOD)).floor();
                let in_line = ((v - v0) / ((v1 - v0) * TEXT_LINE_PERIOD)).fract() < 0.55;
                let word = unit(hash(d.seed, &[line as u64, ((u - u0) * 25.0) as u64])) < 0.8;
                let line_len = 0.5 + 0.5 * unit(hash(d.seed, &[line as u64, 7]));
                if in_line && word && (u - u0) / (u1 - u0) < line_len {
                    return m.rgb;
                }
            }
        }
    }
    if d.cork {
        let n = value3(d.seed, point.x * 80.0, point.y * 80.0, point.z * 80.0);
        return d.background.map(|c| c * (0.8 + 0.4 * n));
    }
    d.background
}

fn books_albedo(seed: u64, point: &Point3<f64>, normal: &Vector3<f64>, uv: [f64; 2]) -> Rgb {
    let (a, _) = face_coords(point, normal);
    // spines of variable width along the shelf
    let slot = (a / 0.035).floor() as i64;
    let h = hash(seed, &[slot as u64]);
    let top = 0.6 + 0.35 * unit(mix_hash(h, 1));
    if uv[1] > top {
        return [0.12, 0.1, 0.08]; // the dark back of the shelf above a short book
    }
    let palette =
        [[0.55, 0.1, 0.1], [0.1, 0.2, 0.5], [0.15, 0.4, 0.2], [0.8, 0.7, 0.5], [0.2, 0.2, 0.2], [0.7, 0.4, 0.1]];
    let c = palette[(h % palette.len() as u64) as usize];
    let band = (uv[1] - 0.7 * top).abs() < 0.04;
    if band { [0.85, 0.8, 0.6] } else { c }
}

fn mix_hash(h: u64, k: u64) -> u64 {
    crate::noise::mix64(h ^ k)
}
