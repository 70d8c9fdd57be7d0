//! Our writer → our reader through real files, for InLoc-shaped data; and the files that
//! `scipy_roundtrip.py` feeds to scipy.io.loadmat (written when RP_MAT_SCIPY_OUT is set).

use std::path::Path;

use rp_mat::{
    CharArray, LogicalArray, ReadOptions, StructArray, Value, WriteOptions, list_variables, read_all,
    read_cell_columns_as_f32, read_variable, write_file,
};

/// InLoc-shaped variables with known values, also checked on the scipy side.
pub fn inloc_like() -> Vec<(&'static str, Value)> {
    let n = 50usize;
    let col = |k: f64| Value::column((0..n).map(|i| i as f64 * k).collect::<Vec<_>>());
    let colour = |k: u8| Value::column((0..n).map(|i| (i as u8).wrapping_mul(k)).collect::<Vec<_>>());
    let a = Value::cell_row(vec![col(0.5), col(-1.0), col(2.0), col(0.01), colour(3), colour(5), colour(7)]);
    let (h, w) = (3usize, 4usize);
    let mut xyz = vec![0.0f64; h * w * 3];
    for (i, x) in xyz.iter_mut().enumerate() {
        *x = i as f64 / 10.0;
    }
    xyz[0] = f64::NAN;
    xyz[h * w] = f64::NAN;
    xyz[2 * h * w] = f64::NAN;
    let rgb: Vec<u8> = (0..h * w * 3).map(|i| i as u8 * 7).collect();
    let pose: Vec<f64> = (0..12).map(|i| i as f64 - 5.5).collect();
    let img_list = StructArray::row(
        &["queryname", "topNname", "topNscore", "P"],
        vec![
            vec![
                Value::string("IMG_0731.JPG"),
                Value::cell_row(vec![
                    Value::string("DUC1/024/DUC_cutout_024_0_0.jpg"),
                    Value::string("DUC2/110/DUC_cutout_110_30_0.jpg"),
                ]),
                Value::row(vec![0.9, 0.4]),
                Value::cell_row(vec![
                    Value::numeric(vec![3, 4], pose).unwrap(),
                    Value::numeric(vec![3, 4], vec![f64::NAN; 12]).unwrap(),
                ]),
            ],
            vec![
                Value::string("IMG_0800.JPG"),
                Value::cell_row(vec![Value::string("DUC1/001/x.jpg")]),
                Value::row(vec![0.1]),
                Value::cell_row(vec![Value::numeric(vec![3, 4], vec![f64::NAN; 12]).unwrap()]),
            ],
        ],
    )
    .unwrap();
    vec![
        ("A", a),
        ("XYZcut", Value::numeric(vec![h, w, 3], xyz).unwrap()),
        ("RGBcut", Value::numeric(vec![h, w, 3], rgb).unwrap()),
        ("ImgList", Value::Struct(img_list)),
        ("single", Value::row(vec![1.5f32, f32::INFINITY])),
        ("ints", Value::row(vec![-3i32, 4])),
        ("u16", Value::row(vec![65535u16])),
        ("flags", Value::Logical(LogicalArray { dims: vec![1, 2], data: vec![true, false] })),
        ("rows", Value::Char(CharArray::from_rows(&["ab", "cde"]))),
        ("text", Value::string("héllo ✓")),
        ("empty", Value::empty()),
    ]
}

fn same(a: &Value, b: &Value) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

#[test]
fn writer_to_reader_through_files() {
    let dir = tempfile::tempdir().unwrap();
    let vars = inloc_like();
    let refs: Vec<(&str, &Value)> = vars.iter().map(|(n, v)| (*n, v)).collect();
    for (tag, opts) in [
        ("v6", WriteOptions::uncompressed()),
        ("v7", WriteOptions::default()),
        ("v7be", WriteOptions { endian: rp_mat::Endian::Big, ..WriteOptions::default() }),
    ] {
        let path = dir.path().join(format!("inloc_{tag}.mat"));
        write_file(&path, &refs, &opts).unwrap();
        let got = read_all(&path).unwrap();
        assert_eq!(got.len(), vars.len());
        for ((n, v), (gn, gv)) in vars.iter().zip(&got) {
            assert_eq!(n, gn);
            assert!(same(v, gv), "{tag} {n}: {v:?} vs {gv:?}");
        }
        let infos = list_variables(&path).unwrap();
        assert_eq!(
            infos.iter().map(|i| i.name.as_str()).collect::<Vec<_>>(),
            vars.iter().map(|(n, _)| *n).collect::<Vec<_>>()
        );
        let cols = read_cell_columns_as_f32(&path, "A").unwrap();
        assert_eq!(cols[1][3], -3.0);
        assert_eq!(cols[6][2], 14.0);
        let l = read_variable(&path, "ImgList").unwrap();
        let pose = l.as_struct().unwrap().get(0, "P").unwrap().cell(0).unwrap();
        assert_eq!(pose.to_f64_with_dims(&[3, 4]).unwrap()[11], 5.5);
        let v =
            rp_mat::MatReader::open(&path).unwrap().read_with("XYZcut", &ReadOptions { doubles_as_f32: true }).unwrap();
        let img = v.as_numeric().unwrap().to_hwc_f32().unwrap();
        assert!(img.data[0].is_nan() && img.data[1].is_nan() && img.data[2].is_nan());
        assert_eq!(img.data[3], 0.3); // (row 0, col 1, channel 0) = column-major index 3
    }
    // Output for the scipy check, when asked.
    if let Ok(out) = std::env::var("RP_MAT_SCIPY_OUT") {
        let out = Path::new(&out);
        std::fs::create_dir_all(out).unwrap();
        write_file(out.join("rp_v6.mat"), &refs, &WriteOptions::uncompressed()).unwrap();
        write_file(out.join("rp_v7.mat"), &refs, &WriteOptions::default()).unwrap();
        let be = WriteOptions { endian: rp_mat::Endian::Big, ..WriteOptions::default() };
        write_file(out.join("rp_v7be.mat"), &refs, &be).unwrap();
    }
}
