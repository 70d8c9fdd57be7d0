//! Fuzz-style robustness: truncated and byte-flipped copies of valid files must give `Ok` or
//! `Err`, never a panic, a hang or a huge allocation.

use std::io::Cursor;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_mat::{ErrorKind, MatReader, ReadOptions, Value, WriteOptions, write_to};

/// Byte masks XOR-ed into each position.
const FLIP_MASKS: &[u8] = &[0xff, 0x01, 0x80, 0x10];
/// Random multi-byte corruptions per file.
const RANDOM_TRIALS: usize = 300;
/// Seed of the random corruptions, so that failures replay.
const SEED: u64 = 0x6d61_7466;

/// Read everything a caller could ask for; the result itself does not matter.
fn exercise(bytes: Vec<u8>) -> Result<(), rp_mat::MatError> {
    let mut r = MatReader::new(Cursor::new(bytes), "corrupt.mat")?;
    let infos = r.variables();
    let _ = r.read_all(&ReadOptions::default());
    let _ = r.read_all(&ReadOptions { doubles_as_f32: true });
    if let Ok(infos) = infos {
        for i in infos {
            let _ = r.read(&i.name);
        }
    }
    Ok(())
}

fn fixture_bytes() -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mat"))
        .map(|p| (p.display().to_string(), std::fs::read(&p).unwrap()))
        .collect();
    out.sort();
    // Files from our own writer too, both byte orders.
    let v = Value::cell_row(vec![
        Value::string("abc"),
        Value::column(vec![1.0f64, f64::NAN, 3.0]),
        Value::numeric(vec![2, 2, 2], vec![1u8, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
    ]);
    for compress in [false, true] {
        for endian in [rp_mat::Endian::Little, rp_mat::Endian::Big] {
            let opts = WriteOptions { compress, endian, ..WriteOptions::default() };
            let bytes = write_to(Vec::new(), "w", &[("A", &v), ("s", &Value::scalar(2.0))], &opts).unwrap();
            out.push((format!("writer compress={compress} {endian:?}"), bytes));
        }
    }
    out
}

#[test]
fn truncation_at_every_offset_never_panics() {
    for (name, bytes) in fixture_bytes() {
        for len in 0..bytes.len() {
            let r = exercise(bytes[..len].to_vec());
            // Cutting into the header or the element list is always noticed at open.
            if len < 128 && !name.contains("v73") {
                assert!(r.is_err(), "{name} cut at {len} opened fine");
            }
        }
    }
}

#[test]
fn truncated_file_error_names_offset() {
    let v = Value::column(vec![1.0f64; 100]);
    let bytes = write_to(Vec::new(), "w", &[("x", &v)], &WriteOptions::uncompressed()).unwrap();
    let cut = bytes[..500].to_vec();
    let e = match MatReader::new(Cursor::new(cut), "scan.ptx.mat") {
        Err(e) => e,
        Ok(_) => panic!("truncated file opened"),
    };
    assert!(matches!(e.kind, ErrorKind::Truncated { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("scan.ptx.mat") && msg.contains("byte offset 128"), "{msg}");
}

#[test]
fn flipped_bytes_never_panic() {
    for (_, bytes) in fixture_bytes() {
        for pos in 0..bytes.len() {
            for &m in FLIP_MASKS {
                let mut b = bytes.clone();
                b[pos] ^= m;
                let _ = exercise(b);
            }
        }
    }
}

#[test]
fn random_corruption_never_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    for (_, bytes) in fixture_bytes() {
        for _ in 0..RANDOM_TRIALS {
            let mut b = bytes.clone();
            let n = rng.random_range(1..8);
            for _ in 0..n {
                let p = rng.random_range(0..b.len());
                b[p] = rng.random();
            }
            if rng.random_bool(0.3) {
                let cut = rng.random_range(0..b.len());
                b.truncate(cut);
            }
            let _ = exercise(b);
        }
    }
}
