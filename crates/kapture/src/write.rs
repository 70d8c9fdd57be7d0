//! Writes a kapture part (`<part>/sensors/…`): the text files with their version line and the
//! data files (PNG colour images, raw little-endian `f32` depth maps). Floats are written in
//! Rust's shortest round-trip form, so a written dataset reads back to the same numbers. Used by
//! the tests to make fixtures and by anyone converting data into the layout.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rp_core::{Grid, Intrinsics, Iso3};

use crate::error::{KaptureError, Result, io_err};
use crate::text::{
    RECORDS_CAMERA_FILE, RECORDS_DATA_DIR, RECORDS_DEPTH_FILE, RIGS_FILE, SENSORS_FILE, TRAJECTORIES_FILE,
};

const HEADER: &str = "# kapture format: 1.1\n";

/// A kapture part being written; [`PartWriter::finish`] writes the text files.
#[derive(Debug)]
pub struct PartWriter {
    sensors_dir: PathBuf,
    sensors: String,
    rigs: String,
    trajectories: String,
    records_camera: String,
    records_depth: String,
}

fn qt(p: &Iso3) -> String {
    let (q, t) = rp_core::pose::qt_from_iso(p);
    format!("{}, {}, {}, {}, {}, {}, {}", q[0], q[1], q[2], q[3], t[0], t[1], t[2])
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| io_err(p, e))
}

impl PartWriter {
    /// Starts the part in `part_dir` (created if needed).
    pub fn create(part_dir: &Path) -> Result<PartWriter> {
        let sensors_dir = part_dir.join("sensors");
        mkdir(&sensors_dir.join(RECORDS_DATA_DIR))?;
        Ok(PartWriter {
            sensors_dir,
            sensors: format!("{HEADER}# sensor_device_id, name, sensor_type, [sensor_params]+\n"),
            rigs: format!("{HEADER}# rig_device_id, sensor_device_id, qw, qx, qy, qz, tx, ty, tz\n"),
            trajectories: format!("{HEADER}# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n"),
            records_camera: format!("{HEADER}# timestamp, device_id, image_path\n"),
            records_depth: format!("{HEADER}# timestamp, device_id, depth_map_path\n"),
        })
    }

    /// A `camera` or `depth` sensor with a PINHOLE model (principal point written in colmap's
    /// convention, ours + 0.5).
    pub fn sensor(&mut self, id: &str, sensor_type: &str, k: &Intrinsics) {
        let _ = writeln!(
            self.sensors,
            "{id}, , {sensor_type}, PINHOLE, {}, {}, {}, {}, {}, {}",
            k.width,
            k.height,
            k.fx,
            k.fy,
            k.cx + 0.5,
            k.cy + 0.5
        );
    }

    /// A raw line of `sensors.txt` (for other models or types).
    pub fn sensor_line(&mut self, line: &str) {
        let _ = writeln!(self.sensors, "{line}");
    }

    /// `sensor` mounted on `rig` with `sensor_from_rig`.
    pub fn rig(&mut self, rig: &str, sensor: &str, sensor_from_rig: &Iso3) {
        let _ = writeln!(self.rigs, "{rig}, {sensor}, {}", qt(sensor_from_rig));
    }

    /// `device_from_world` of a sensor or rig at `timestamp`.
    pub fn pose(&mut self, timestamp: u64, device: &str, device_from_world: &Iso3) {
        let _ = writeln!(self.trajectories, "{timestamp}, {device}, {}", qt(device_from_world));
    }

    /// A colour image, written as PNG at `records_data/<path>`.
    pub fn image(&mut self, timestamp: u64, sensor: &str, path: &str, rgb: &Grid<u8>) -> Result<()> {
        let file = self.data_file(path)?;
        let img = image::RgbImage::from_raw(rgb.width as u32, rgb.height as u32, rgb.data.clone())
            .ok_or_else(|| KaptureError::File { path: file.clone(), message: "not an RGB grid".into() })?;
        img.save_with_format(&file, image::ImageFormat::Png)
            .map_err(|source| KaptureError::Image { path: file.clone(), source })?;
        let _ = writeln!(self.records_camera, "{timestamp}, {sensor}, {path}");
        Ok(())
    }

    /// A depth map (metres along the optical axis; NaN or 0 = no return), raw `f32` at
    /// `records_data/<path>`.
    pub fn depth(&mut self, timestamp: u64, sensor: &str, path: &str, depth: &Grid<f32>) -> Result<()> {
        let file = self.data_file(path)?;
        let bytes: Vec<u8> = depth.data.iter().flat_map(|d| d.to_le_bytes()).collect();
        std::fs::write(&file, bytes).map_err(|e| io_err(&file, e))?;
        let _ = writeln!(self.records_depth, "{timestamp}, {sensor}, {path}");
        Ok(())
    }

    fn data_file(&self, path: &str) -> Result<PathBuf> {
        let file = self.sensors_dir.join(RECORDS_DATA_DIR).join(path);
        if let Some(parent) = file.parent() {
            mkdir(parent)?;
        }
        Ok(file)
    }

    /// Writes the text files.
    pub fn finish(self) -> Result<()> {
        for (name, text) in [
            (SENSORS_FILE, &self.sensors),
            (RIGS_FILE, &self.rigs),
            (TRAJECTORIES_FILE, &self.trajectories),
            (RECORDS_CAMERA_FILE, &self.records_camera),
            (RECORDS_DEPTH_FILE, &self.records_depth),
        ] {
            let p = self.sensors_dir.join(name);
            std::fs::write(&p, text).map_err(|e| io_err(&p, e))?;
        }
        Ok(())
    }
}

/// A candidate line in the benchmark format (`name qw qx qy qz tx ty tz`), `camera_from_world`;
/// `None` writes NaNs (a localiser failure).
pub fn candidate_line(name: &str, camera_from_world: Option<&Iso3>) -> String {
    match camera_from_world {
        Some(p) => format!("{name} {}\n", qt(p).replace(", ", " ")),
        None => format!("{name} NaN NaN NaN NaN NaN NaN NaN\n"),
    }
}
