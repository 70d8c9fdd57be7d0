//! Throughput and peak-memory probe for big scans, one operation per process so that the
//! peak RSS (VmHWM) belongs to that operation alone:
//!
//! ```text
//! cargo run --release -p rp-mat --example scan_throughput -- write /tmp/s.mat 25000000 v7 [double-colours]
//! cargo run --release -p rp-mat --example scan_throughput -- read /tmp/s.mat [f32]
//! ```

use std::process::ExitCode;
use std::time::Instant;

use rp_mat::{MatReader, ReadOptions, WriteOptions, write_file};

#[path = "../benches/synthetic.rs"]
mod synthetic;

fn vm_hwm_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn run(args: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    match args {
        [cmd, path, n, kind, rest @ ..] if cmd == "write" => {
            let n: usize = n.parse()?;
            let double_colours = rest.iter().any(|a| a == "double-colours");
            let scan = synthetic::scan(n, double_colours);
            let payload = synthetic::payload_bytes(&scan);
            let opts = if kind == "v6" { WriteOptions::uncompressed() } else { WriteOptions::default() };
            let t = Instant::now();
            write_file(path, &[("A", &scan)], &opts)?;
            let s = t.elapsed().as_secs_f64();
            let size = std::fs::metadata(path)?.len();
            println!(
                "write {path}: {n} points, payload {:.1} MB, file {:.1} MB, {s:.2} s, {:.0} MB/s, VmHWM {:.0} MB",
                payload as f64 / 1e6,
                size as f64 / 1e6,
                payload as f64 / 1e6 / s,
                vm_hwm_mb()
            );
        }
        [cmd, path, rest @ ..] if cmd == "read" => {
            let f32_mode = rest.iter().any(|a| a == "f32");
            let opts = ReadOptions { doubles_as_f32: f32_mode };
            let before = vm_hwm_mb();
            let t = Instant::now();
            let v = MatReader::open(path)?.read_with("A", &opts)?;
            let s = t.elapsed().as_secs_f64();
            let payload = synthetic::payload_bytes(&v);
            let n = v.cell(0)?.numel();
            let size = std::fs::metadata(path)?.len();
            println!(
                "read {path} ({}): {n} points, file {:.1} MB, in-memory payload {:.1} MB, {s:.2} s, \
                 {:.0} MB/s of file, {:.0} MB/s of payload, VmHWM {:.0} MB (before reading {:.0} MB)",
                if f32_mode { "doubles as f32" } else { "native" },
                size as f64 / 1e6,
                payload as f64 / 1e6,
                size as f64 / 1e6 / s,
                payload as f64 / 1e6 / s,
                vm_hwm_mb(),
                before
            );
        }
        _ => return Err("usage: scan_throughput write PATH N v6|v7 [double-colours] | read PATH [f32]".into()),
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
