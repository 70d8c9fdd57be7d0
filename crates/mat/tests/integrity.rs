//! Issue 14, defect 6: corrupted compressed data and miscounted containers are errors, never a
//! different value read without a word.

use std::io::Cursor;
use std::path::Path;

use rp_mat::{MatReader, ReadOptions, StructArray, Value, WriteOptions, write_to};

fn read_all(bytes: &[u8]) -> Result<Vec<(String, Value)>, rp_mat::MatError> {
    MatReader::new(Cursor::new(bytes.to_vec()), "t.mat")?.read_all(&ReadOptions::default())
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)).unwrap()
}

/// Every single-bit flip in the last 24 bytes of a compressed file (the end of the deflate data
/// and the Adler-32 trailer) either fails or reads the original values.
#[test]
fn bit_flips_at_the_end_of_a_compressed_element_are_errors() {
    for name in ["imglist_v7.mat", "cutout_v7.mat", "cells_v7.mat", "numeric_v7.mat"] {
        let bytes = fixture(name);
        let original = read_all(&bytes).unwrap();
        let mut silent = Vec::new();
        for pos in bytes.len() - 24..bytes.len() {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[pos] ^= 1 << bit;
                if let Ok(v) = read_all(&b)
                    && !same(&v, &original)
                {
                    silent.push((pos, bit));
                }
            }
        }
        assert!(silent.is_empty(), "{name}: flips read as other values without an error: {silent:?}");
    }
}

/// NaN-aware equality of read results.
fn same(a: &[(String, Value)], b: &[(String, Value)]) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

/// A truncated compressed element (the stream cut short, the element length patched to match)
/// is an error.
#[test]
fn a_zlib_stream_cut_short_is_an_error() {
    let v = Value::column((0..2000).map(|i| (i as f64).sin()).collect::<Vec<f64>>());
    let opts = WriteOptions { compress: true, ..WriteOptions::default() };
    let bytes = write_to(Vec::new(), "w", &[("x", &v)], &opts).unwrap();
    // Header 128 bytes, then the miCOMPRESSED tag (type, byte count), then the zlib stream.
    let n = u32::from_le_bytes(bytes[132..136].try_into().unwrap()) as usize;
    for cut in [4usize, 9, 64] {
        let mut b = bytes[..136 + n - cut].to_vec();
        b[132..136].copy_from_slice(&((n - cut) as u32).to_le_bytes());
        let got = read_all(&b);
        assert!(got.is_err(), "cut {cut}: a truncated stream read as {:?}", got.map(|v| v.len()));
    }
}

/// A struct whose dimensions say 1×3 while 4 elements follow is an error, as is a cell with an
/// element too many.
#[test]
fn containers_must_hold_exactly_what_their_dims_say() {
    let s = StructArray::row(
        &["a", "b"],
        (0..4).map(|i| vec![Value::scalar(i as f64), Value::string(&format!("q{i}"))]).collect(),
    )
    .unwrap();
    let c = Value::cell_row((0..4).map(|i| Value::scalar(i as f64)).collect());
    for (name, v) in [("s", Value::Struct(s)), ("c", c)] {
        let bytes =
            write_to(Vec::new(), "w", &[(name, &v)], &WriteOptions { compress: false, ..Default::default() }).unwrap();
        assert!(read_all(&bytes).is_ok());
        // dims element: miINT32 (5), 8 bytes, 1, 4.
        let pat: Vec<u8> = [5u32, 8, 1, 4].iter().flat_map(|x| x.to_le_bytes()).collect();
        let at = bytes.windows(pat.len()).position(|w| w == pat.as_slice()).expect("dims element");
        let mut b = bytes.clone();
        b[at + 12..at + 16].copy_from_slice(&3u32.to_le_bytes());
        let got = read_all(&b);
        assert!(got.is_err(), "{name}: dims 1×3 with 4 elements read as {got:?}");
        let msg = got.unwrap_err().to_string();
        assert!(msg.contains("left over") || msg.contains("after"), "{name}: {msg}");
    }
}

/// A damaged top-level tag type made a whole variable vanish (the element was skipped as of an
/// unknown kind): it is an error.
#[test]
fn an_unknown_top_level_element_type_is_an_error() {
    let bytes = fixture("cutout_v7.mat");
    let mut b = bytes.clone();
    // The second variable's miCOMPRESSED tag (15) becomes 31.
    let second = 128 + 8 + u32::from_le_bytes(bytes[132..136].try_into().unwrap()) as usize;
    assert_eq!(u32::from_le_bytes(b[second..second + 4].try_into().unwrap()), 15);
    b[second] ^= 0x10;
    assert!(read_all(&b).is_err(), "a variable vanished without an error");
}
