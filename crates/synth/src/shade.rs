//! Lighting (ambient plus per-zone lamps, no shadows) and camera response (gain, white balance,
//! gamma), shared by scans, cut-outs and queries.

use crate::building::{Building, Floor, Lighting};
use crate::material::Rgb;
use crate::scene::{Bvh, Hit};
use nalgebra::{Point3, Vector3};

/// Albedos are display-referred; this gamma turns them into linear reflectance.
const ALBEDO_GAMMA: f64 = 2.2;
/// Share of a lamp's light that also reaches surfaces beside and above it (walls, ceiling).
const LAMP_SIDE_EMISSION: f64 = 0.35;

/// How a camera turns linear radiance into 8-bit values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Response {
    pub gain: f64,
    pub gamma: f64,
    /// Per-channel white-balance multipliers.
    pub white: Rgb,
}

impl Response {
    pub fn apply(&self, radiance: Rgb) -> [u8; 3] {
        let mut out = [0u8; 3];
        for c in 0..3 {
            let v = (self.gain * self.white[c] * radiance[c]).max(0.0).powf(1.0 / self.gamma);
            out[c] = (v * 255.0).round().clamp(0.0, 255.0) as u8;
        }
        out
    }

    /// The same as `apply` without rounding, in 8-bit units.
    pub fn apply_f(&self, radiance: Rgb) -> Rgb {
        let mut out = [0.0; 3];
        for c in 0..3 {
            out[c] = (self.gain * self.white[c] * radiance[c]).max(0.0).powf(1.0 / self.gamma) * 255.0;
        }
        out
    }
}

/// White-balance multipliers for a colour temperature shift `tau` (−1 cold … +1 warm).
pub fn white_balance(tau: f64, strength: f64) -> Rgb {
    [1.0 + strength * tau, 1.0, (1.0 - strength * tau).max(0.0)]
}

/// Linear radiance leaving a hit surface towards the viewer.
pub fn radiance(building: &Building, scene: &Bvh, lighting: &Lighting, hit: &Hit) -> Rgb {
    let prim = &scene.prims[hit.prim as usize];
    let material = &building.materials[prim.material as usize];
    if let Some(e) = material.emission(hit.uv, &hit.point) {
        return e;
    }
    let albedo = material.albedo(&hit.point, &hit.normal, hit.uv);
    let e = irradiance(lighting, prim.zone as usize, &hit.point, &hit.normal);
    albedo.map(|a| a.powf(ALBEDO_GAMMA) * e)
}

/// Irradiance of a surface point from the lamps of its zone plus ambient light.
pub fn irradiance(lighting: &Lighting, zone: usize, p: &Point3<f64>, n: &Vector3<f64>) -> f64 {
    let mut e = lighting.ambient * (0.75 + 0.25 * n.z.abs());
    if let Some(lamps) = lighting.lamps.get(zone) {
        let f2 = lighting.falloff_m * lighting.falloff_m;
        for (pos, power) in lamps {
            if *power <= 0.0 {
                continue;
            }
            let l = pos - p;
            let d2 = l.norm_squared().max(1e-6);
            let l = l / d2.sqrt();
            let cos = n.dot(&l);
            if cos <= 0.0 {
                continue;
            }
            // lamps shine mostly downwards
            let directional = LAMP_SIDE_EMISSION + (1.0 - LAMP_SIDE_EMISSION) * (-l.z).max(0.0);
            e += power * cos * directional * f2 / (f2 + d2);
        }
    }
    e
}

/// The floor a world point belongs to (nearest floor level below it).
pub fn floor_of(building: &Building, z: f64) -> usize {
    let mut best = 0;
    for (i, f) in building.floors.iter().enumerate() {
        if z >= f.z0 - 0.5 {
            best = i;
        }
    }
    best
}

/// The floor struct of a floor index.
pub fn floor(building: &Building, i: usize) -> &Floor {
    &building.floors[i]
}
