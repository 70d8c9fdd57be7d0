//! Compact on-disk forms of what the generator writes, shared with the native dataset's reader
//! so that what is read back is exactly what the generator meant.
//!
//! - A panoramic scan is a range image on its equirectangular grid ([`panorama_direction`]):
//!   16-bit range in millimetres, 0 = no return, instead of three `f32` per cell.
//! - A cut-out's points are its scan's points resampled: pixel `(x, y)` takes the point of the
//!   scan cell nearest to its viewing ray ([`panorama_cell`]), as the generator cuts them out, so
//!   they need not be stored at all.

use nalgebra::Vector3;
use rp_core::{Grid, Intrinsics, Iso3, RangeGrid};

use crate::panorama::{panorama_cell, panorama_direction};

/// Largest range a 16-bit millimetre range image holds.
pub const MAX_RANGE_MM: u16 = u16::MAX;

/// Largest angle (radians) between a stored point and its cell's direction for the point to be
/// taken as lying on the scanner grid (far above `f32` rounding, far below a cell).
pub const MAX_OFF_GRID_RAD: f64 = 1e-4;

/// Why a scan cannot be stored as a range image.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RangeError {
    #[error("cell ({row}, {col}) has range {range_m} m, beyond the 65.535 m a 16-bit millimetre range holds")]
    TooFar { row: usize, col: usize, range_m: f64 },
    #[error(
        "cell ({row}, {col}) is {angle_rad:.2e} rad off its grid direction: the points are not an equirectangular range image"
    )]
    OffGrid { row: usize, col: usize, angle_rad: f64 },
    #[error("a range image needs 3 channels of xyz, got {0}")]
    Channels(usize),
}

/// The range image (millimetres, 0 = no return) of a panoramic scan whose points lie on its grid
/// directions (checked to [`MAX_OFF_GRID_RAD`]).
pub fn xyz_to_range_mm(xyz: &Grid<f32>) -> Result<Grid<u16>, RangeError> {
    if xyz.channels != 3 {
        return Err(RangeError::Channels(xyz.channels));
    }
    let (rows, cols) = (xyz.height, xyz.width);
    let mut data = vec![0u16; rows * cols];
    for (i, p) in xyz.data.chunks_exact(3).enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let (row, col) = (i / cols, i % cols);
        let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let range = v.norm();
        let mm = (range * 1000.0).round();
        if mm > MAX_RANGE_MM as f64 {
            return Err(RangeError::TooFar { row, col, range_m: range });
        }
        if mm < 1.0 {
            // closer than half a millimetre: no direction to check, and 0 means "no return"
            return Err(RangeError::OffGrid { row, col, angle_rad: f64::NAN });
        }
        let d = panorama_direction(row, col, rows, cols);
        let angle = (v / range).cross(&d).norm().asin();
        if angle.is_nan() || angle > MAX_OFF_GRID_RAD {
            return Err(RangeError::OffGrid { row, col, angle_rad: angle });
        }
        data[i] = mm as u16;
    }
    Ok(Grid { width: cols, height: rows, channels: 1, data })
}

/// The scan-frame points of a range image ([`RangeGrid::point`]: the cell's direction times
/// `mm / 1000`, computed in `f64`, stored as `f32`), NaN where the range is 0.
pub fn range_mm_to_xyz(range: &Grid<u16>) -> Grid<f32> {
    let (rows, cols) = (range.height, range.width);
    let grid = RangeGrid::new(rows, cols);
    let mut data = Vec::with_capacity(rows * cols * 3);
    for r in 0..rows {
        for c in 0..cols {
            let mm = range.data[r * cols + c];
            if mm == 0 {
                data.extend([f32::NAN; 3]);
            } else {
                data.extend(grid.point(r, c, mm));
            }
        }
    }
    Grid { width: cols, height: rows, channels: 3, data }
}

/// For each pixel of a cut-out with intrinsics `k` and pose `camera_from_scan`, the scan cell its
/// viewing ray meets ([`panorama_cell`]), row-major.
pub fn cutout_cells(camera_from_scan: &Iso3, k: &Intrinsics, rows: usize, cols: usize) -> Vec<usize> {
    let scan_from_camera = camera_from_scan.inverse().rotation;
    let mut cells = Vec::with_capacity(k.width * k.height);
    for y in 0..k.height {
        for x in 0..k.width {
            cells.push(panorama_cell(&(scan_from_camera * k.ray(x as f64, y as f64).normalize()), rows, cols));
        }
    }
    cells
}

/// A cut-out's points (scan frame, NaN = none) resampled from its scan's `rows × cols × 3` points.
pub fn resample_cutout_xyz(scan_xyz: &Grid<f32>, camera_from_scan: &Iso3, k: &Intrinsics) -> Grid<f32> {
    let cells = cutout_cells(camera_from_scan, k, scan_xyz.height, scan_xyz.width);
    let mut data = Vec::with_capacity(cells.len() * 3);
    for c in cells {
        data.extend_from_slice(&scan_xyz.data[3 * c..3 * c + 3]);
    }
    Grid { width: k.width, height: k.height, channels: 3, data }
}

/// A pose as a native dataset's manifest gives it back (quaternion and translation written in
/// shortest round-trip form and read again), so that the generator resamples cut-outs with
/// exactly the pose a reader composes.
pub fn as_read_back(p: &Iso3) -> Iso3 {
    let (q, t) = rp_core::pose::qt_from_iso(p);
    rp_core::pose::iso_from_qt(q, t).unwrap_or(*p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_images_round_trip_grid_points_to_half_a_millimetre() {
        let (rows, cols) = (16, 32);
        let mut xyz = Grid::filled(cols, rows, 3, f32::NAN);
        for r in 0..rows {
            for c in 0..cols {
                if (r + c) % 5 == 0 {
                    continue;
                }
                let t = 0.5 + (r * cols + c) as f64 * 0.0137;
                let p = panorama_direction(r, c, rows, cols) * t;
                xyz.data[3 * (r * cols + c)..3 * (r * cols + c) + 3]
                    .copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
            }
        }
        let range = xyz_to_range_mm(&xyz).unwrap();
        let back = range_mm_to_xyz(&range);
        for (a, b) in xyz.data.chunks_exact(3).zip(back.data.chunks_exact(3)) {
            if a[0].is_nan() {
                assert!(b.iter().all(|v| v.is_nan()));
                continue;
            }
            let d: f32 = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>().sqrt();
            assert!(d <= 0.0005 + 1e-6, "{a:?} vs {b:?}");
        }
        // decoding what was decoded is exact: the on-disk form is the definition
        assert_eq!(range_mm_to_xyz(&xyz_to_range_mm(&back).unwrap()).data.len(), back.data.len());
        let again = range_mm_to_xyz(&xyz_to_range_mm(&back).unwrap());
        assert!(again.data.iter().zip(&back.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn off_grid_and_far_points_are_refused() {
        let (rows, cols) = (4, 8);
        let mut xyz = Grid::filled(cols, rows, 3, f32::NAN);
        let p = panorama_direction(1, 2, rows, cols) * 2.0 + Vector3::new(0.0, 0.0, 0.05);
        xyz.data[3 * 10..3 * 10 + 3].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32]);
        assert!(matches!(xyz_to_range_mm(&xyz), Err(RangeError::OffGrid { row: 1, col: 2, .. })));
        let far = panorama_direction(1, 2, rows, cols) * 70.0;
        xyz.data[3 * 10..3 * 10 + 3].copy_from_slice(&[far.x as f32, far.y as f32, far.z as f32]);
        assert!(matches!(xyz_to_range_mm(&xyz), Err(RangeError::TooFar { row: 1, col: 2, .. })));
    }
}
