//! Criterion bench: reading a 5 M-point synthetic `*.ptx.mat` (`A` cell), uncompressed and
//! compressed, as f64 and converted to f32; throughput is relative to the payload size.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rp_mat::{MatReader, ReadOptions, WriteOptions, list_variables, write_file};

mod synthetic;

/// Points in the benchmark scan.
const POINTS: usize = 5_000_000;

fn bench_read(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let scan = synthetic::scan(POINTS, false);
    let payload = synthetic::payload_bytes(&scan);
    let v6 = dir.path().join("scan_v6.ptx.mat");
    let v7 = dir.path().join("scan_v7.ptx.mat");
    write_file(&v6, &[("A", &scan)], &WriteOptions::uncompressed()).expect("write v6");
    write_file(&v7, &[("A", &scan)], &WriteOptions::default()).expect("write v7");
    drop(scan);
    eprintln!(
        "payload {:.1} MB; v6 file {:.1} MB, v7 file {:.1} MB",
        payload as f64 / 1e6,
        std::fs::metadata(&v6).map(|m| m.len()).unwrap_or(0) as f64 / 1e6,
        std::fs::metadata(&v7).map(|m| m.len()).unwrap_or(0) as f64 / 1e6
    );

    let mut g = c.benchmark_group("ptx_read_5M");
    g.sample_size(10).measurement_time(Duration::from_secs(8)).throughput(Throughput::Bytes(payload));
    for (name, path) in [("v6", &v6), ("v7", &v7)] {
        for (mode, opts) in [("f64", ReadOptions::default()), ("f32", ReadOptions { doubles_as_f32: true })] {
            g.bench_function(format!("{name}_{mode}"), |b| {
                b.iter(|| black_box(MatReader::open(path).and_then(|mut r| r.read_with("A", &opts)).expect("read")))
            });
        }
    }
    g.finish();

    let mut g = c.benchmark_group("ptx_list_5M");
    g.sample_size(20);
    g.bench_function("v7_list_variables", |b| b.iter(|| black_box(list_variables(&v7).expect("list"))));
    g.finish();
}

criterion_group!(benches, bench_read);
criterion_main!(benches);
