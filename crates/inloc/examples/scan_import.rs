//! Import speed and peak memory of a big InLoc-like scan, one operation per process so that the
//! peak RSS (VmHWM) belongs to that operation alone:
//!
//! ```text
//! cargo run --release -p rp-inloc --example scan_import -- write /tmp/big 15000000 [v6|v7] [row-major]
//! cargo run --release -p rp-inloc --example scan_import -- read /tmp/big
//! ```
//!
//! `write` makes a one-scan InLoc layout (`database/scans/B1/B_scan_000.ptx.mat`, a grid
//! sidecar, an alignment); `read` opens it with `InlocDataset` and times `load_scan(0)`.

use rp_core::{Grid, Iso3};
use rp_inloc::{InlocDataset, InlocOptions, PointOrder, PtxWriteOptions, layout};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// Columns of the synthetic scanner grid (rows = N / COLS).
const COLS: usize = 5000;

fn vm_hwm_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// A panorama-like scan: points on a box room in scanner order, millimetre-quantised, 5 % no return.
fn scan(rows: usize, cols: usize) -> (Grid<f32>, Grid<u8>) {
    let mut xyz = Vec::with_capacity(rows * cols * 3);
    let mut rgb = Vec::with_capacity(rows * cols * 3);
    for r in 0..rows {
        let el = std::f64::consts::FRAC_PI_2 - (r as f64 + 0.5) / rows as f64 * std::f64::consts::PI;
        for c in 0..cols {
            let az = (c as f64 + 0.5) / cols as f64 * std::f64::consts::TAU;
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let t = [4.0 / d[0].abs(), 3.0 / d[1].abs(), 1.5 / d[2].abs()].into_iter().fold(f64::INFINITY, f64::min);
            if (r * 31 + c * 17) % 20 == 0 {
                xyz.extend([f32::NAN; 3]);
                rgb.extend([0u8; 3]);
            } else {
                xyz.extend(d.map(|v| ((v * t * 1000.0).round() / 1000.0) as f32));
                rgb.extend([(r % 256) as u8, (c % 256) as u8, ((r + c) % 256) as u8]);
            }
        }
    }
    (
        Grid { width: cols, height: rows, channels: 3, data: xyz },
        Grid { width: cols, height: rows, channels: 3, data: rgb },
    )
}

fn run(args: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    match args {
        [cmd, root, n, rest @ ..] if cmd == "write" => {
            let n: usize = n.parse()?;
            let rows = n.div_ceil(COLS);
            let root = Path::new(root);
            let dir = root.join(layout::SCANS_DIR).join("B1");
            std::fs::create_dir_all(&dir)?;
            let (xyz, rgb) = scan(rows, COLS);
            let level = if rest.iter().any(|a| a == "v7") { Some(1) } else { None };
            let order =
                if rest.iter().any(|a| a == "row-major") { PointOrder::RowMajor } else { PointOrder::ColumnMajor };
            let path = dir.join("B_scan_000.ptx.mat");
            let t = Instant::now();
            rp_inloc::write_ptx(
                &path,
                "A",
                &xyz,
                &rgb,
                &PtxWriteOptions { compression_level: level, order: PointOrder::ColumnMajor },
            )?;
            let s = t.elapsed().as_secs_f64();
            let shape = rp_inloc::GridShape { rows, cols: COLS, order };
            std::fs::write(dir.join("B_scan_000.grid.txt"), layout::grid_sidecar_text(&shape))?;
            let ap = root.join(layout::alignment_rel_path("B1", "B", "000"));
            std::fs::create_dir_all(ap.parent().ok_or("no parent")?)?;
            std::fs::write(&ap, layout::alignment_text("B1_000", &Iso3::identity()))?;
            let size = std::fs::metadata(&path)?.len() as f64 / 1e6;
            println!(
                "write {}: {} points ({rows}x{COLS}), {}, file {size:.1} MB, {s:.2} s, {:.0} MB/s, VmHWM {:.0} MB",
                path.display(),
                rows * COLS,
                if level.is_some() { "v7 zlib level 1" } else { "v6 uncompressed" },
                size / s,
                vm_hwm_mb()
            );
        }
        [cmd, root] if cmd == "read" => {
            let before = vm_hwm_mb();
            let t = Instant::now();
            let ds = InlocDataset::open(Path::new(root), &InlocOptions::default())?;
            let scan = ds.load_scan(0)?;
            let s = t.elapsed().as_secs_f64();
            let size = std::fs::metadata(&ds.scans()[0].ptx)?.len() as f64 / 1e6;
            let own = (scan.xyz.data.len() * 4 + scan.rgb.data.len()) as f64 / 1e6 / 1.048576; // MiB
            let hwm = vm_hwm_mb();
            println!(
                "read {}: {} points ({}x{}), {} valid, file {size:.1} MB, {s:.2} s, {:.0} MB/s of file, \
                 scan in memory {own:.0} MiB, VmHWM {hwm:.0} MiB (before {before:.0}), peak/scan {:.2}",
                ds.scans()[0].ptx.display(),
                scan.xyz.pixels(),
                scan.xyz.height,
                scan.xyz.width,
                scan.valid_points(),
                size / s,
                hwm / own
            );
        }
        _ => return Err("usage: scan_import write ROOT N [v6|v7] [row-major] | read ROOT".into()),
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
