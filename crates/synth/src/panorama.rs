//! The equirectangular grid of a panoramic scan: a cell's direction in the scan frame and its
//! inverse, shared by the scanner ([`crate::capture`]) and the on-disk range images
//! ([`crate::storage`]).

use nalgebra::Vector3;

/// Unit direction in the scan frame of panorama cell `(row, col)`: rows from straight up to
/// straight down, columns a full turn counter-clockwise about z starting at +x.
pub fn panorama_direction(row: usize, col: usize, rows: usize, cols: usize) -> Vector3<f64> {
    let el = std::f64::consts::FRAC_PI_2 - (row as f64 + 0.5) / rows as f64 * std::f64::consts::PI;
    let az = (col as f64 + 0.5) / cols as f64 * std::f64::consts::TAU;
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// The cell of a `rows × cols` equirectangular grid whose direction is nearest to the unit
/// scan-frame direction `d` (row-major index): the inverse of [`panorama_direction`].
pub fn panorama_cell(d: &Vector3<f64>, rows: usize, cols: usize) -> usize {
    let el = d.z.clamp(-1.0, 1.0).asin();
    let r = ((std::f64::consts::FRAC_PI_2 - el) / std::f64::consts::PI * rows as f64 - 0.5).round();
    let az = d.y.atan2(d.x).rem_euclid(std::f64::consts::TAU);
    let c = (az / std::f64::consts::TAU * cols as f64 - 0.5).round();
    let r = (r.max(0.0) as usize).min(rows - 1);
    let c = (c.rem_euclid(cols as f64) as usize) % cols;
    r * cols + c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panorama_cell_inverts_panorama_direction() {
        let (rows, cols) = (32, 64);
        for r in 0..rows {
            for c in 0..cols {
                assert_eq!(panorama_cell(&panorama_direction(r, c, rows, cols), rows, cols), r * cols + c);
            }
        }
    }
}
