//! Reads the fixtures written by scipy (and the hand-made big-endian file) and compares every
//! value with the JSON the fixture script wrote alongside.

use std::path::{Path, PathBuf};

use rp_mat::{
    Class, Endian, ErrorKind, MatReader, NumericData, ReadOptions, Value, list_variables, read_cell_columns_as_f32,
    read_numeric_as_f32, read_variable, read_variables,
};
use serde_json::Value as Json;

const FIXTURES: &[&str] = &["numeric", "chars", "cells", "imglist", "ptx", "ptx_col_single", "cutout"];

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn expected(name: &str) -> serde_json::Map<String, Json> {
    let text = std::fs::read_to_string(dir().join(format!("{name}.json"))).unwrap();
    match serde_json::from_str(&text).unwrap() {
        Json::Object(m) => m,
        _ => panic!("{name}.json is not an object"),
    }
}

fn dims_of(j: &Json) -> Vec<usize> {
    j["dims"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect()
}

/// Integer value `i` of integer storage, widened without loss.
fn int_at(d: &NumericData, i: usize) -> Option<i128> {
    Some(match d {
        NumericData::I8(v) => v[i].into(),
        NumericData::U8(v) => v[i].into(),
        NumericData::I16(v) => v[i].into(),
        NumericData::U16(v) => v[i].into(),
        NumericData::I32(v) => v[i].into(),
        NumericData::U32(v) => v[i].into(),
        NumericData::I64(v) => v[i].into(),
        NumericData::U64(v) => v[i].into(),
        NumericData::F64(_) | NumericData::F32(_) => return None,
    })
}

fn float_matches(want: &Json, got: f64) -> bool {
    match want {
        Json::String(s) if s == "NaN" => got.is_nan(),
        Json::String(s) if s == "Inf" => got == f64::INFINITY,
        Json::String(s) if s == "-Inf" => got == f64::NEG_INFINITY,
        // Bit equality, so that -0.0 and 0.0 are told apart.
        Json::Number(n) => n.as_f64().unwrap().to_bits() == got.to_bits(),
        _ => false,
    }
}

/// Compare one value with its JSON description; `at` names it in failure messages.
fn check(at: &str, want: &Json, got: &Value) {
    let ty = want["type"].as_str().unwrap();
    assert_eq!(got.dims(), dims_of(want).as_slice(), "{at}: dims");
    match ty {
        "numeric" => {
            let a = got.as_numeric().unwrap_or_else(|e| panic!("{at}: {e}"));
            assert_eq!(a.class().name(), want["class"].as_str().unwrap(), "{at}: class");
            let data = want["data"].as_array().unwrap();
            assert_eq!(a.data.len(), data.len(), "{at}: length");
            for (i, w) in data.iter().enumerate() {
                match int_at(&a.data, i) {
                    Some(g) => {
                        let w = w.as_i64().map(i128::from).or(w.as_u64().map(i128::from)).unwrap();
                        assert_eq!(g, w, "{at}[{i}]");
                    }
                    None => {
                        let g = a.data.get_f64(i).unwrap();
                        assert!(float_matches(w, g), "{at}[{i}]: want {w}, got {g}");
                    }
                }
            }
        }
        "logical" => {
            let a = got.as_logical().unwrap_or_else(|e| panic!("{at}: {e}"));
            let w: Vec<bool> = want["data"].as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect();
            assert_eq!(a.data, w, "{at}");
        }
        "char" => {
            let c = got.as_char().unwrap_or_else(|e| panic!("{at}: {e}"));
            let w: Vec<String> =
                want["rows"].as_array().unwrap().iter().map(|s| s.as_str().unwrap().to_string()).collect();
            let rows = if c.data.is_empty() { Vec::new() } else { c.rows().unwrap() };
            assert_eq!(rows, w, "{at}");
        }
        "cell" => {
            let c = got.as_cell().unwrap_or_else(|e| panic!("{at}: {e}"));
            let w = want["data"].as_array().unwrap();
            assert_eq!(c.data.len(), w.len(), "{at}: cell length");
            for (i, (w, g)) in w.iter().zip(&c.data).enumerate() {
                check(&format!("{at}{{{}}}", i + 1), w, g);
            }
        }
        "struct" => {
            let s = got.as_struct().unwrap_or_else(|e| panic!("{at}: {e}"));
            let fields: Vec<&str> = want["fields"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
            assert_eq!(s.field_names, fields, "{at}: fields");
            for (e, elem) in want["data"].as_array().unwrap().iter().enumerate() {
                for (f, w) in fields.iter().zip(elem.as_array().unwrap()) {
                    check(&format!("{at}({}).{f}", e + 1), w, s.get(e, f).unwrap());
                }
            }
        }
        other => panic!("{at}: unknown type {other}"),
    }
}

fn check_file(file: &Path, want: &serde_json::Map<String, Json>) {
    let mut r = MatReader::open(file).unwrap();
    let all = r.read_all(&ReadOptions::default()).unwrap();
    let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
    let mut want_names: Vec<&str> = want.keys().map(String::as_str).collect();
    let mut sorted = names.clone();
    sorted.sort();
    want_names.sort();
    assert_eq!(sorted, want_names, "{}", file.display());
    for (n, v) in &all {
        check(&format!("{}:{n}", file.display()), &want[n.as_str()], v);
    }
    // The listing agrees with what was read.
    let infos = list_variables(file).unwrap();
    assert_eq!(infos.len(), all.len());
    for (info, (n, v)) in infos.iter().zip(&all) {
        assert_eq!(&info.name, n);
        assert_eq!(info.dims, v.dims(), "{n}");
        assert_eq!(info.class, v.class(), "{n}");
    }
}

#[test]
fn every_scipy_fixture_matches_its_json() {
    for name in FIXTURES {
        let want = expected(name);
        for tag in ["v6", "v7"] {
            let file = dir().join(format!("{name}_{tag}.mat"));
            check_file(&file, &want);
            let compressed = list_variables(&file).unwrap().iter().all(|v| v.compressed);
            assert_eq!(compressed, tag == "v7", "{}", file.display());
        }
    }
}

#[test]
fn hand_made_big_endian_file_matches_its_json() {
    let file = dir().join("bigendian.mat");
    assert_eq!(MatReader::open(&file).unwrap().endian(), Endian::Big);
    check_file(&file, &expected("bigendian"));
}

#[test]
fn imglist_typed_access() {
    for tag in ["v6", "v7"] {
        let file = dir().join(format!("imglist_{tag}.mat"));
        let v = read_variable(&file, "ImgList").unwrap();
        let list = v.as_struct().unwrap();
        assert_eq!(list.len(), 2);
        assert_eq!(list.get(0, "queryname").unwrap().to_string_value().unwrap(), "IMG_0731.JPG");
        let names = list.get(0, "topNname").unwrap().to_string_vec().unwrap();
        assert_eq!(names[1], "DUC2/110/DUC_cutout_110_30_0.jpg");
        assert_eq!(list.get(0, "topNscore").unwrap().to_f64_vec().unwrap(), vec![0.91, 0.5, 0.25]);
        let p = list.get(0, "P").unwrap();
        // Column-major 3×4: P(1,4) = 0.5, P(2,4) = -1.25.
        let p1 = p.cell(0).unwrap().to_f64_with_dims(&[3, 4]).unwrap();
        assert_eq!((p1[9], p1[10]), (0.5, -1.25));
        let failed = p.cell(1).unwrap().to_f64_with_dims(&[3, 4]).unwrap();
        assert!(failed.iter().all(|x| x.is_nan()));
        assert!(p.cell(3).is_err());
        let e = list.get(0, "nope").unwrap_err().in_variable(&file, "ImgList");
        assert!(e.to_string().contains("imglist_") && e.to_string().contains("nope"), "{e}");
    }
}

#[test]
fn ptx_columns_as_f32_and_selective_reads() {
    let want = expected("ptx");
    for tag in ["v6", "v7"] {
        let file = dir().join(format!("ptx_{tag}.mat"));
        let cols = read_cell_columns_as_f32(&file, "A").unwrap();
        assert_eq!(cols.len(), 7);
        let wa = want["A"]["data"].as_array().unwrap();
        for (c, w) in cols.iter().zip(wa) {
            let w = w["data"].as_array().unwrap();
            assert_eq!(c.len(), w.len());
            for (g, w) in c.iter().zip(w) {
                assert_eq!(*g, w.as_f64().unwrap() as f32);
            }
        }
        // doubles_as_f32 keeps the uint8 colours as they are.
        let v = MatReader::open(&file).unwrap().read_with("A", &ReadOptions { doubles_as_f32: true }).unwrap();
        assert!(matches!(v.cell(0).unwrap().as_numeric().unwrap().data, NumericData::F32(_)));
        assert!(matches!(v.cell(4).unwrap().as_numeric().unwrap().data, NumericData::U8(_)));
    }
    let file = dir().join("ptx_col_single_v7.mat");
    let cols = read_cell_columns_as_f32(&file, "A").unwrap();
    assert_eq!(cols.len(), 7);

    let file = dir().join("numeric_v7.mat");
    let (dims, d) = read_numeric_as_f32(&file, "nd").unwrap();
    assert_eq!(dims, vec![2, 3, 4]);
    assert_eq!(d[5], 5.0 / 4.0);
    let got = read_variables(&file, &["u8", "d"], &ReadOptions::default()).unwrap();
    assert_eq!(got[0].class(), Class::Numeric(rp_mat::NumericClass::UInt8));
    assert_eq!(got[1].dims(), &[2, 3]);
    let e = read_variables(&file, &["d", "missing"], &ReadOptions::default()).unwrap_err();
    assert!(matches!(e.kind, ErrorKind::VariableNotFound { .. }));
    let msg = e.to_string();
    assert!(msg.contains("numeric_v7.mat") && msg.contains("`missing`") && msg.contains("`i64`"), "{msg}");
    let e = read_numeric_as_f32(dir().join("chars_v6.mat"), "name").unwrap_err();
    assert!(e.to_string().contains("expected a numeric array"), "{e}");
}

#[test]
fn cutout_to_row_major() {
    let want = expected("cutout");
    for tag in ["v6", "v7"] {
        let file = dir().join(format!("cutout_{tag}.mat"));
        let vals = read_variables(&file, &["XYZcut", "RGBcut"], &ReadOptions::default()).unwrap();
        let xyz = vals[0].as_numeric().unwrap().to_hwc_f64().unwrap();
        let rgb = vals[1].as_numeric().unwrap().to_hwc_u8().unwrap();
        assert_eq!((xyz.height, xyz.width, xyz.channels), (4, 5, 3));
        assert_eq!((rgb.height, rgb.width, rgb.channels), (4, 5, 3));
        let wx = want["XYZcut"]["data"].as_array().unwrap();
        let wr = want["RGBcut"]["data"].as_array().unwrap();
        for r in 0..4 {
            for c in 0..5 {
                for k in 0..3 {
                    let cm = r + 4 * c + 20 * k;
                    let rm = (r * 5 + c) * 3 + k;
                    assert!(float_matches(&wx[cm], xyz.data[rm]));
                    assert_eq!(u64::from(rgb.data[rm]), wr[cm].as_u64().unwrap());
                }
            }
        }
        // The NaN pixels the script set: (0,0) and (2,3).
        assert!(xyz.data[0].is_nan() && xyz.data[(2 * 5 + 3) * 3 + 2].is_nan());
    }
}

#[test]
fn unsupported_data_gives_clear_errors() {
    let file = dir().join("complex.mat");
    assert_eq!(read_variable(&file, "ok").unwrap().to_scalar_f64().unwrap(), 1.0);
    let e = read_variable(&file, "z").unwrap_err();
    assert!(matches!(e.kind, ErrorKind::Unsupported { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.contains("complex.mat") && msg.contains("`z`") && msg.contains("complex"), "{msg}");

    let e = read_variable(dir().join("sparse.mat"), "sp").unwrap_err();
    assert!(e.to_string().contains("sparse"), "{e}");
    let infos = list_variables(dir().join("sparse.mat")).unwrap();
    assert_eq!(infos[0].class, Class::Sparse);

    let e = list_variables(dir().join("fake_v73.mat")).unwrap_err();
    assert!(matches!(e.kind, ErrorKind::UnsupportedV73));
    let msg = e.to_string();
    assert!(msg.contains("fake_v73.mat") && msg.contains("v7.3") && msg.contains("-v7"), "{msg}");
}
