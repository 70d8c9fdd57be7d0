//! InLoc's `ImgList` candidate lists (`.mat` struct arrays with `queryname`, `topNname`,
//! `topNscore`, `P`), read and written.

use crate::error::{InlocError, Result};
use nalgebra::{Matrix3, Vector3};
use rp_core::Iso3;
use rp_mat::{CellArray, NumericArray, StructArray, Value, WriteOptions};
use std::path::Path;

/// One ranked candidate of an ImgList entry: database image (as written in `topNname`),
/// localiser score, `camera_from_world` (`None` where `P` is NaN or empty: a failure).
pub type ImgListCandidate = (String, f64, Option<Iso3>);
/// One ImgList element: the query name and its ranked candidates.
pub type ImgListQuery = (String, Vec<ImgListCandidate>);

pub const FIELDS: [&str; 4] = ["queryname", "topNname", "topNscore", "P"];

/// Reads the struct array `variable` of an ImgList file.
pub fn read_imglist(path: &Path, variable: &str) -> Result<Vec<ImgListQuery>> {
    let v = rp_mat::read_variable(path, variable)?;
    let err = |place: String, message: String| InlocError::Variable {
        path: path.to_path_buf(),
        variable: format!("{variable}{place}"),
        message,
    };
    let s = v.as_struct().map_err(|e| err(String::new(), e.to_string()))?;
    let mut out = Vec::with_capacity(s.len());
    for q in 0..s.len() {
        let at = |f: &str| format!("({}).{f}", q + 1);
        let get = |f: &str| s.get(q, f).map_err(|e| err(at(f), e.to_string()));
        let query = get("queryname")?.to_string_value().map_err(|e| err(at("queryname"), e.to_string()))?;
        let names = get("topNname")?.to_string_vec().map_err(|e| err(at("topNname"), e.to_string()))?;
        let scores = get("topNscore")?.to_f64_vec().map_err(|e| err(at("topNscore"), e.to_string()))?;
        let poses = get("P")?.as_cell().map_err(|e| err(at("P"), e.to_string()))?;
        // InLoc_demo's DensePE shortlist keeps 100 names and scores but poses for the top 10 only
        // (`P = cell(1, pnp_topN)`): the candidates are the entries that have a pose slot.
        if scores.len() != names.len() || poses.data.len() > names.len() {
            return Err(err(
                format!("({})", q + 1),
                format!("topNname has {} entries, topNscore {}, P {}", names.len(), scores.len(), poses.data.len()),
            ));
        }
        let n = poses.data.len();
        let mut cands = Vec::with_capacity(n);
        for (k, (name, score)) in names.into_iter().zip(scores).take(n).enumerate() {
            let place = format!("({}).P{{{}}}", q + 1, k + 1);
            let p = &poses.data[k];
            let pose = if p.numel() == 0 {
                None
            } else {
                let m = p.to_f64_with_dims(&[3, 4]).map_err(|e| err(place.clone(), e.to_string()))?;
                if m.iter().any(|x| x.is_nan()) {
                    None // the localiser failed
                } else {
                    // column-major 3×4
                    let r = Matrix3::from_fn(|i, j| m[i + 3 * j]);
                    let t = Vector3::new(m[9], m[10], m[11]);
                    Some(rp_core::pose::iso_from_rt(&r, &t).map_err(|source| InlocError::NotRigid {
                        path: path.to_path_buf(),
                        what: format!("{variable}{place}"),
                        source,
                    })?)
                }
            };
            if !score.is_finite() {
                return Err(err(format!("({}).topNscore", q + 1), format!("score {score} is not finite")));
            }
            cands.push((name, score, pose));
        }
        out.push((query, cands));
    }
    Ok(out)
}

/// The `P` cell entry of a pose: 3×4 `[R | t]` (camera_from_world), NaN for a failure.
fn pose_value(p: &Option<Iso3>) -> Value {
    let m = match p {
        Some(p) => {
            let rm = rp_core::pose::matrix3x4(p); // row-major
            (0..12).map(|i| rm[(i % 3) * 4 + i / 3]).collect()
        }
        None => vec![f64::NAN; 12],
    };
    Value::Numeric(NumericArray { dims: vec![3, 4], data: m.into() })
}

/// Writes an ImgList `.mat` (variable `ImgList`, 1×Q struct array) for re-ranked candidates;
/// `db_image` strings go into `topNname` as given (InLoc: cut-out paths relative to
/// `database/cutouts`, see [`crate::InlocDataset::cutout_path`]).
pub fn write_imglist(path: &Path, per_query: &[ImgListQuery]) -> Result<()> {
    write_imglist_variable(path, "ImgList", per_query)
}

/// [`write_imglist`] with another variable name.
pub fn write_imglist_variable(path: &Path, variable: &str, per_query: &[ImgListQuery]) -> Result<()> {
    let elements: Vec<Vec<Value>> = per_query
        .iter()
        .map(|(q, cands)| {
            let n = cands.len();
            vec![
                Value::string(q),
                Value::Cell(CellArray { dims: vec![1, n], data: cands.iter().map(|c| Value::string(&c.0)).collect() }),
                Value::Numeric(NumericArray {
                    dims: vec![1, n],
                    data: cands.iter().map(|c| c.1).collect::<Vec<_>>().into(),
                }),
                Value::Cell(CellArray { dims: vec![1, n], data: cands.iter().map(|c| pose_value(&c.2)).collect() }),
            ]
        })
        .collect();
    let s = StructArray::row(&FIELDS, elements).map_err(|e| InlocError::Variable {
        path: path.to_path_buf(),
        variable: variable.into(),
        message: e.to_string(),
    })?;
    rp_mat::write_file(path, &[(variable, &Value::Struct(s))], &WriteOptions::default())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_failures() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("l.mat");
        let pose = Iso3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
        let list = vec![
            ("q1.JPG".to_string(), vec![("a/b.jpg".to_string(), 12.0, Some(pose)), ("c.jpg".into(), 3.0, None)]),
            ("q2.JPG".to_string(), vec![]),
        ];
        write_imglist(&p, &list).unwrap();
        let back = read_imglist(&p, "ImgList").unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].1[0].0, "a/b.jpg");
        assert!((back[0].1[0].2.unwrap().to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-12);
        assert_eq!(back[0].1[1].2, None);
        assert!(back[1].1.is_empty());
        let e = read_imglist(&p, "Other").unwrap_err();
        assert!(e.to_string().contains("l.mat") && e.to_string().contains("Other"), "{e}");
    }

    #[test]
    fn reads_scipy_fixture() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../mat/tests/fixtures");
        // rp-mat's scipy fixture: its third pose of query 1 is a random (non-rigid) 3×4.
        for f in ["imglist_v6.mat", "imglist_v7.mat"] {
            let e = read_imglist(&dir.join(f), "ImgList").unwrap_err();
            let s = e.to_string();
            assert!(s.contains(f) && s.contains("ImgList(1).P{3}"), "{s}");
        }
    }
}
