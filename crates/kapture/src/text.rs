//! The kapture 1.1 text files of one part (`<part>/sensors/*.txt`): comma-separated values with
//! blanks around commas ignored, `#` comment lines and blank lines skipped, an optional
//! `# kapture format: 1.x` first line.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use rp_core::{Intrinsics, Iso3};

use crate::error::{KaptureError, Result, io_err, line_err};

pub const SENSORS_FILE: &str = "sensors.txt";
pub const RIGS_FILE: &str = "rigs.txt";
pub const TRAJECTORIES_FILE: &str = "trajectories.txt";
pub const RECORDS_CAMERA_FILE: &str = "records_camera.txt";
pub const RECORDS_DEPTH_FILE: &str = "records_depth.txt";
pub const RECORDS_DATA_DIR: &str = "records_data";
/// Format versions read (the first line of a file says `# kapture format: <version>`).
pub const READABLE_VERSIONS: [&str; 2] = ["1.0", "1.1"];
/// Sensor types of the kapture format whose records rightplace does not use (they are accepted
/// and ignored); `camera` and `depth` are read, any other type is an error.
pub const IGNORED_SENSOR_TYPES: [&str; 8] =
    ["gnss", "lidar", "wifi", "bluetooth", "magnetic", "pressure", "accelerometer", "gyroscope"];

/// Largest translation of a pose (trajectories, rigs, candidates), in metres: 100 km. kapture's
/// poses are metric; a larger value is a unit or parsing mistake, refused at import rather than
/// failing far downstream.
pub const MAX_TRANSLATION_M: f64 = 1e5;
/// How far the principal point may be from the image centre, in image sizes (width for `cx`,
/// height for `cy`).
pub const MAX_PRINCIPAL_OFFSET: f64 = 10.0;

/// Refuses a translation longer than [`MAX_TRANSLATION_M`].
pub fn check_translation(t: [f64; 3]) -> std::result::Result<(), String> {
    // scaled, so that 1e308 does not overflow to a length of inf
    let m = t.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let n = if m > 0.0 { m * t.iter().map(|x| (x / m).powi(2)).sum::<f64>().sqrt() } else { 0.0 };
    if n.is_finite() && n <= MAX_TRANSLATION_M {
        return Ok(());
    }
    Err(format!(
        "translation ({:?}, {:?}, {:?}) is {n:e} m long, beyond the {MAX_TRANSLATION_M:e} m a pose may have (metres expected)",
        t[0], t[1], t[2]
    ))
}

/// One data line: its 1-based number in the file and its trimmed fields.
#[derive(Clone, Debug)]
pub struct Line {
    pub no: usize,
    pub fields: Vec<String>,
}

/// Reads a kapture text file; `None` if it does not exist.
pub fn read_table(path: &Path) -> Result<Option<Vec<Line>>> {
    let text = match rp_io::read_text(path, rp_io::TextLimits::DEFAULT) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(path, e)),
    };
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let no = i + 1;
        let t = raw.trim();
        if let Some(rest) = t.strip_prefix('#') {
            if no == 1
                && let Some(v) = rest.trim().strip_prefix("kapture format:")
            {
                let v = v.trim();
                if !READABLE_VERSIONS.contains(&v) {
                    return Err(line_err(
                        path,
                        no,
                        format!("kapture format {v:?} is not supported (expected one of {READABLE_VERSIONS:?})"),
                    ));
                }
            }
            continue;
        }
        if t.is_empty() {
            continue;
        }
        out.push(Line { no, fields: t.split(',').map(|f| f.trim().to_string()).collect() });
    }
    Ok(Some(out))
}

/// What a sensor is, for rightplace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SensorKind {
    Camera,
    Depth,
    /// A kapture sensor type whose records are not used (gnss, lidar, wifi, …).
    Ignored,
}

#[derive(Clone, Debug)]
pub struct Sensor {
    pub kind: SensorKind,
    /// Pinhole camera (our convention: pixel centres at integer coordinates) of a camera or depth
    /// sensor.
    pub intrinsics: Option<Intrinsics>,
    /// Line in `sensors.txt`.
    pub line: usize,
}

/// The parsed `sensors/` folder of one kapture part.
#[derive(Clone, Debug)]
pub struct Part {
    /// `<part>/sensors`.
    pub sensors_dir: PathBuf,
    pub sensors: BTreeMap<String, Sensor>,
    /// Per sensor, the rigs it is mounted on with its `sensor_from_rig`, in `rigs.txt` order.
    pub rigs_of_sensor: BTreeMap<String, Vec<(String, Iso3)>>,
    /// `device_from_world` per `(timestamp, device)` (a device is a sensor or a rig).
    pub trajectories: HashMap<(u64, String), Iso3>,
    pub records_camera: Vec<Record>,
    pub records_depth: Vec<Record>,
}

/// A line of `records_camera.txt` or `records_depth.txt`.
#[derive(Clone, Debug)]
pub struct Record {
    pub timestamp: u64,
    pub sensor: String,
    /// Relative to `sensors/records_data/`, as written.
    pub path: String,
    pub line: usize,
}

impl Part {
    pub fn file(&self, name: &str) -> PathBuf {
        self.sensors_dir.join(name)
    }

    /// Where a record's data file is.
    pub fn data_path(&self, r: &Record) -> PathBuf {
        self.sensors_dir.join(RECORDS_DATA_DIR).join(&r.path)
    }

    /// Reads `<part>/sensors/`: `sensors.txt` is required, the other files are optional.
    pub fn open(part_dir: &Path) -> Result<Part> {
        let sensors_dir = part_dir.join("sensors");
        let spath = sensors_dir.join(SENSORS_FILE);
        let lines = read_table(&spath)?.ok_or_else(|| KaptureError::Missing { path: spath.clone() })?;
        let mut sensors = BTreeMap::new();
        for l in &lines {
            let (id, sensor) = parse_sensor(&spath, l)?;
            if let Some(prev) = sensors.insert(id.clone(), sensor) {
                return Err(line_err(&spath, l.no, format!("sensor {id:?} is already defined on line {}", prev.line)));
            }
        }
        let mut part = Part {
            sensors_dir,
            sensors,
            rigs_of_sensor: BTreeMap::new(),
            trajectories: HashMap::new(),
            records_camera: vec![],
            records_depth: vec![],
        };
        let rpath = part.file(RIGS_FILE);
        let mut rig_ids: BTreeMap<String, usize> = BTreeMap::new();
        for l in read_table(&rpath)?.unwrap_or_default() {
            fields(&rpath, &l, 9, "rig_device_id, sensor_device_id, qw, qx, qy, qz, tx, ty, tz")?;
            let (rig, sensor) = (&l.fields[0], &l.fields[1]);
            if part.sensors.contains_key(rig) {
                return Err(line_err(&rpath, l.no, format!("rig {rig:?} is also a sensor in {SENSORS_FILE}")));
            }
            if !part.sensors.contains_key(sensor) {
                return Err(line_err(&rpath, l.no, format!("sensor {sensor:?} is not in {SENSORS_FILE}")));
            }
            let pose = parse_pose(&rpath, &l, 2)?;
            let list = part.rigs_of_sensor.entry(sensor.clone()).or_default();
            if list.iter().any(|(r, _)| r == rig) {
                return Err(line_err(&rpath, l.no, format!("sensor {sensor:?} is mounted on rig {rig:?} twice")));
            }
            list.push((rig.clone(), pose));
            rig_ids.entry(rig.clone()).or_insert(l.no);
        }
        let tpath = part.file(TRAJECTORIES_FILE);
        let mut traj_lines: HashMap<(u64, String), usize> = HashMap::new();
        for l in read_table(&tpath)?.unwrap_or_default() {
            fields(&tpath, &l, 9, "timestamp, device_id, qw, qx, qy, qz, tx, ty, tz")?;
            let ts = parse_timestamp(&tpath, &l)?;
            let device = l.fields[1].clone();
            if !part.sensors.contains_key(&device) && !rig_ids.contains_key(&device) {
                return Err(line_err(
                    &tpath,
                    l.no,
                    format!("device {device:?} is neither a sensor in {SENSORS_FILE} nor a rig in {RIGS_FILE}"),
                ));
            }
            let pose = parse_pose(&tpath, &l, 2)?;
            if let Some(prev) = traj_lines.insert((ts, device.clone()), l.no) {
                return Err(line_err(
                    &tpath,
                    l.no,
                    format!("second pose of {device:?} at timestamp {ts} (first on line {prev})"),
                ));
            }
            part.trajectories.insert((ts, device), pose);
        }
        part.records_camera = part.read_records(RECORDS_CAMERA_FILE, SensorKind::Camera)?;
        part.records_depth = part.read_records(RECORDS_DEPTH_FILE, SensorKind::Depth)?;
        Ok(part)
    }

    fn read_records(&self, file: &str, kind: SensorKind) -> Result<Vec<Record>> {
        let path = self.file(file);
        let mut out = Vec::new();
        for l in read_table(&path)?.unwrap_or_default() {
            fields(&path, &l, 3, "timestamp, device_id, path")?;
            let timestamp = parse_timestamp(&path, &l)?;
            let sensor = l.fields[1].clone();
            let Some(s) = self.sensors.get(&sensor) else {
                return Err(line_err(&path, l.no, format!("sensor {sensor:?} is not in {SENSORS_FILE}")));
            };
            if s.kind != kind {
                let want = if kind == SensorKind::Camera { "camera" } else { "depth" };
                return Err(line_err(
                    &path,
                    l.no,
                    format!("sensor {sensor:?} is not a {want} sensor ({SENSORS_FILE} line {})", s.line),
                ));
            }
            let rel = l.fields[2].clone();
            if rel.is_empty() || Path::new(&rel).is_absolute() || rel.split(['/', '\\']).any(|c| c == "..") {
                return Err(line_err(&path, l.no, format!("path {rel:?} must be relative to {RECORDS_DATA_DIR}/")));
            }
            out.push(Record { timestamp, sensor, path: rel, line: l.no });
        }
        Ok(out)
    }

    /// `sensor_from_world` of `sensor` at `timestamp`: its own trajectory entry if it has one,
    /// else `sensor_from_rig · rig_from_world` of the first rig (in `rigs.txt` order) it is
    /// mounted on that has a pose at that timestamp.
    pub fn pose(&self, timestamp: u64, sensor: &str) -> Option<Iso3> {
        if let Some(p) = self.trajectories.get(&(timestamp, sensor.to_string())) {
            return Some(*p);
        }
        self.rigs_of_sensor.get(sensor)?.iter().find_map(|(rig, sensor_from_rig)| {
            self.trajectories.get(&(timestamp, rig.clone())).map(|rig_from_world| sensor_from_rig * rig_from_world)
        })
    }
}

fn fields(path: &Path, l: &Line, n: usize, layout: &str) -> Result<()> {
    if l.fields.len() != n {
        return Err(line_err(path, l.no, format!("expected {n} fields ({layout}), found {}", l.fields.len())));
    }
    Ok(())
}

fn parse_timestamp(path: &Path, l: &Line) -> Result<u64> {
    l.fields[0]
        .parse::<u64>()
        .map_err(|_| line_err(path, l.no, format!("timestamp {:?} is not a non-negative integer", l.fields[0])))
}

fn number(path: &Path, l: &Line, i: usize, what: &str) -> Result<f64> {
    let t = &l.fields[i];
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(line_err(path, l.no, format!("{what} {t:?} is not a finite number"))),
    }
}

/// The pose in fields `first..first + 7` (qw, qx, qy, qz, tx, ty, tz).
fn parse_pose(path: &Path, l: &Line, first: usize) -> Result<Iso3> {
    const NAMES: [&str; 7] = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"];
    let mut v = [0.0; 7];
    for (j, name) in NAMES.iter().enumerate() {
        v[j] = number(path, l, first + j, name)?;
    }
    check_translation([v[4], v[5], v[6]]).map_err(|m| line_err(path, l.no, m))?;
    rp_core::pose::iso_from_qt([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]])
        .map_err(|e| line_err(path, l.no, format!("pose is not a rotation: {e}")))
}

/// Camera models read: the pinhole ones, and the distortion models when every distortion
/// coefficient is zero (parameter count after w, h, then the number of distortion terms).
const MODELS: [(&str, usize, usize); 7] = [
    ("SIMPLE_PINHOLE", 3, 0),
    ("PINHOLE", 4, 0),
    ("SIMPLE_RADIAL", 4, 1),
    ("RADIAL", 5, 2),
    ("OPENCV", 8, 4),
    ("FULL_OPENCV", 12, 8),
    ("RADIAL_FISHEYE", 5, 2),
];

fn parse_sensor(path: &Path, l: &Line) -> Result<(String, Sensor)> {
    if l.fields.len() < 3 {
        return Err(line_err(
            path,
            l.no,
            format!("expected sensor_device_id, name, sensor_type, [sensor_params]+; found {} fields", l.fields.len()),
        ));
    }
    let id = l.fields[0].clone();
    if id.is_empty() {
        return Err(line_err(path, l.no, "empty sensor_device_id"));
    }
    let kind = match l.fields[2].as_str() {
        "camera" => SensorKind::Camera,
        "depth" => SensorKind::Depth,
        t if IGNORED_SENSOR_TYPES.contains(&t) => SensorKind::Ignored,
        t => {
            return Err(line_err(
                path,
                l.no,
                format!(
                    "unknown sensor type {t:?} of sensor {id:?} (expected camera, depth or one of {})",
                    IGNORED_SENSOR_TYPES.join(", ")
                ),
            ));
        }
    };
    let intrinsics = if kind == SensorKind::Ignored { None } else { Some(parse_camera(path, l, &id)?) };
    Ok((id, Sensor { kind, intrinsics, line: l.no }))
}

/// `model, w, h, params…` from field 3 on, as colmap's models: principal point in colmap's
/// continuous pixel coordinates (the top-left pixel's centre is (0.5, 0.5)), so ours is
/// `c − 0.5`.
fn parse_camera(path: &Path, l: &Line, id: &str) -> Result<Intrinsics> {
    let Some(model) = l.fields.get(3) else {
        return Err(line_err(path, l.no, format!("sensor {id:?} has no camera model")));
    };
    let Some(&(_, n, n_dist)) = MODELS.iter().find(|m| m.0 == model) else {
        return Err(line_err(
            path,
            l.no,
            format!(
                "camera model {model:?} of sensor {id:?} is not supported (PINHOLE, SIMPLE_PINHOLE, or a distortion model with zero distortion; undistort the images first)"
            ),
        ));
    };
    let params = &l.fields[4..];
    if params.len() != 2 + n {
        return Err(line_err(
            path,
            l.no,
            format!("camera model {model} takes {} parameters (w, h, …), found {}", 2 + n, params.len()),
        ));
    }
    let mut v = Vec::with_capacity(params.len());
    for i in 0..params.len() {
        v.push(number(path, l, 4 + i, "camera parameter")?);
    }
    let size = |x: f64, what: &str| -> Result<usize> {
        if x >= 1.0 && x.fract() == 0.0 && x <= 1e6 {
            Ok(x as usize)
        } else {
            Err(line_err(path, l.no, format!("image {what} {x} of sensor {id:?} is not a positive integer")))
        }
    };
    let (w, h) = (size(v[0], "width")?, size(v[1], "height")?);
    let dist = &v[2 + n - n_dist..];
    if dist.iter().any(|d| *d != 0.0) {
        return Err(line_err(
            path,
            l.no,
            format!(
                "camera model {model} of sensor {id:?} has non-zero distortion {dist:?}; undistort the images first"
            ),
        ));
    }
    // Focal lengths and principal point, by model.
    let (fx, fy, cx, cy) = match model.as_str() {
        "SIMPLE_PINHOLE" | "SIMPLE_RADIAL" | "RADIAL" | "RADIAL_FISHEYE" => (v[2], v[2], v[3], v[4]),
        _ => (v[2], v[3], v[4], v[5]),
    };
    for (c, size, what) in [(cx, w, "cx"), (cy, h, "cy")] {
        if (c - size as f64 / 2.0).abs() > MAX_PRINCIPAL_OFFSET * size as f64 {
            return Err(line_err(
                path,
                l.no,
                format!(
                    "principal point {what} = {c} of sensor {id:?} is more than {MAX_PRINCIPAL_OFFSET} image sizes ({size} px) from the image centre"
                ),
            ));
        }
    }
    let k = Intrinsics { width: w, height: h, fx, fy, cx: cx - 0.5, cy: cy - 0.5 };
    k.validate().map_err(|e| line_err(path, l.no, format!("sensor {id:?}: {e}")))?;
    Ok(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(text: &str) -> Line {
        Line { no: 3, fields: text.split(',').map(|f| f.trim().to_string()).collect() }
    }

    #[test]
    fn camera_models_and_the_principal_point_convention() {
        let p = Path::new("sensors.txt");
        let (_, s) = parse_sensor(p, &line("cam, , camera, PINHOLE, 640, 480, 500, 501, 320, 240")).unwrap();
        assert_eq!(
            s.intrinsics.unwrap(),
            Intrinsics { width: 640, height: 480, fx: 500.0, fy: 501.0, cx: 319.5, cy: 239.5 }
        );
        let (_, s) = parse_sensor(p, &line("d, kinect, depth, SIMPLE_PINHOLE, 64, 48, 50, 32, 24")).unwrap();
        assert_eq!(s.kind, SensorKind::Depth);
        assert_eq!(s.intrinsics.unwrap(), Intrinsics::centered(64, 48, 50.0));
        let (_, s) = parse_sensor(p, &line("c, , camera, OPENCV, 64, 48, 50, 50, 32, 24, 0, 0, 0, 0")).unwrap();
        assert_eq!(s.intrinsics.unwrap(), Intrinsics::centered(64, 48, 50.0));
        let (_, s) = parse_sensor(p, &line("g, , gnss, EPSG:4326")).unwrap();
        assert_eq!(s.kind, SensorKind::Ignored);
        let err = |t: &str| parse_sensor(p, &line(t)).unwrap_err().to_string();
        assert!(err("c, , camera, OPENCV, 64, 48, 50, 50, 32, 24, 0.1, 0, 0, 0").contains("non-zero distortion"));
        assert!(
            err("c, , camera, FOV, 64, 48, 50, 50, 32, 24, 0.1").contains("\"FOV\" of sensor \"c\" is not supported")
        );
        assert!(err("c, , camera, PINHOLE, 64, 48, 50, 32, 24").contains("takes 6 parameters"));
        assert!(err("c, , camera, PINHOLE, 64.5, 48, 50, 50, 32, 24").contains("width 64.5"));
        assert!(err("c, , camera, PINHOLE, 64, 48, x, 50, 32, 24").contains("\"x\" is not a finite number"));
        assert!(err("s, , sonar").starts_with("sensors.txt:3: unknown sensor type \"sonar\""));
        // Principal points at most 10 image sizes from the centre (issue 22).
        assert!(parse_sensor(p, &line("c, , camera, PINHOLE, 64, 48, 50, 50, 672, -456")).is_ok());
        assert_eq!(
            err("c, , camera, PINHOLE, 64, 48, 50, 50, -1e9, 24"),
            "sensors.txt:3: principal point cx = -1000000000 of sensor \"c\" is more than 10 image sizes (64 px) from the image centre"
        );
        assert!(err("c, , camera, PINHOLE, 64, 48, 50, 50, 32, 1e12").contains("principal point cy = 1000000000000"));
    }

    #[test]
    fn translations_beyond_100_km_are_refused() {
        let p = Path::new("trajectories.txt");
        let pose = |t: &str| parse_pose(p, &line(&format!("0, cam, 1, 0, 0, 0, {t}")), 2);
        assert!(pose("1e5, 0, 0").is_ok());
        assert_eq!(
            pose("1e20, 0, 0").unwrap_err().to_string(),
            "trajectories.txt:3: translation (1e20, 0.0, 0.0) is 1e20 m long, beyond the 1e5 m a pose may have (metres expected)"
        );
        assert!(pose("0, 1e308, 1e308").unwrap_err().to_string().contains("e308 m long, beyond"));
    }

    #[test]
    fn comments_blank_lines_and_the_version_line() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("t.txt");
        std::fs::write(&f, "# kapture format: 1.1\n# a, b\n\n  a ,b,  c  \n").unwrap();
        let t = read_table(&f).unwrap().unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!((t[0].no, t[0].fields.clone()), (4, vec!["a".to_string(), "b".into(), "c".into()]));
        std::fs::write(&f, "# kapture format: 2.0\n").unwrap();
        assert!(
            read_table(&f)
                .unwrap_err()
                .to_string()
                .ends_with("t.txt:1: kapture format \"2.0\" is not supported (expected one of [\"1.0\", \"1.1\"])")
        );
        assert!(read_table(&dir.path().join("none.txt")).unwrap().is_none());
    }
}
