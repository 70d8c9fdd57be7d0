//! The `tiny` preset exported to the InLoc layout, read back by the project, against the golden
//! numbers InLoc's own loaders derived from the same export under Octave
//! (`tools/inloc_reference/run_loaders.sh`, fixtures in `tests/data/reference/`): every alignment
//! (`load_WUSTL_transformation`), every cut-out pose from its name (`parse_WUSTL_cutoutname` +
//! `P_db`), every ImgList candidate as the DensePV script reads it, and every query as
//! `parfor_densePV` prepares it (size, focal length, principal point, pixels after
//! `imresize(I, 1/8)`).

use nalgebra::{Matrix3, Vector3};
use rp_core::Iso3;
use rp_dataset::NativeDataset;
use rp_inloc::{InlocDataset, InlocOptions, export_native_as_inloc};
use std::collections::BTreeMap;
use std::path::Path;

/// Poses pass through text with 17 significant digits on both sides; the trigonometry differs
/// between libm and Octave in the last bits.
const MAX_ROTATION_DIFF: f64 = 1e-12;
const MAX_TRANSLATION_DIFF_M: f64 = 1e-12;

fn fixture(name: &str) -> Vec<Vec<String>> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/reference").join(name);
    std::fs::read_to_string(&p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(String::from).collect())
        .collect()
}

fn nums(v: &[String]) -> Vec<f64> {
    v.iter().map(|s| s.parse::<f64>().unwrap_or_else(|_| panic!("bad number {s}"))).collect()
}

/// Max element difference of rotations and of translations between a 3×4 `[R t]` and a pose.
fn diff(p: &[f64], ours: &Iso3) -> (f64, f64) {
    let m = ours.to_homogeneous();
    let r = Matrix3::from_fn(|i, j| p[4 * i + j]);
    let t = Vector3::new(p[3], p[7], p[11]);
    let dr = (r - m.fixed_view::<3, 3>(0, 0)).abs().max();
    let dt = (t - m.fixed_view::<3, 1>(0, 3)).abs().max();
    (dr, dt)
}

/// The column-major digest the Octave driver writes: sum of the values and sum of value × its
/// 1-based index in MATLAB's H × W × 3 order.
fn digest(g: &rp_core::Grid<u8>) -> (u64, u64) {
    let (w, h) = (g.width, g.height);
    let (mut s, mut ws) = (0u64, 0u64);
    for c in 0..3 {
        for x in 0..w {
            for y in 0..h {
                let v = u64::from(g.data[(y * w + x) * 3 + c]);
                let i = (y + h * x + h * w * c + 1) as u64;
                s += v;
                ws += v * i;
            }
        }
    }
    (s, ws)
}

#[test]
fn tiny_export_reads_as_inlocs_own_loaders_read_it() {
    let t = tempfile::tempdir().unwrap();
    let native = t.path().join("native");
    let inloc = t.path().join("inloc");
    rp_dataset::generate_to_dir(&rp_synth::SynthConfig::preset("tiny").unwrap(), &native).unwrap();
    export_native_as_inloc(&NativeDataset::open(&native).unwrap(), &inloc).unwrap();
    let ds = InlocDataset::open(&inloc, &InlocOptions::for_native_export()).unwrap();
    let (mut max_r, mut max_t) = (0f64, 0f64);

    // Alignments: P_after of every scan.
    let al: BTreeMap<String, Vec<f64>> =
        fixture("alignments.txt").into_iter().map(|l| (l[0].clone(), nums(&l[1..]))).collect();
    assert_eq!(al.len(), ds.scans().len());
    for s in ds.scans() {
        let rel = format!("{}/transformations/{}_trans_{}.txt", s.floor, s.scene, s.id);
        let p = al.get(&rel).unwrap_or_else(|| panic!("no reference alignment {rel}"));
        let m = s.world_from_scan.to_homogeneous();
        let d = (0..16).map(|k| (p[k] - m[(k / 4, k % 4)]).abs()).fold(0.0, f64::max);
        max_t = max_t.max(d);
    }

    // Cut-outs: the pose P_db builds from each name and its scan's alignment.
    let cut: BTreeMap<String, Vec<f64>> =
        fixture("cutouts.txt").into_iter().map(|l| (l[0].clone(), nums(&l[1..]))).collect();
    assert_eq!(cut.len(), ds.cutouts().len());
    for c in ds.cutouts() {
        let p = cut.get(&c.rel_path).unwrap_or_else(|| panic!("no reference cut-out {}", c.rel_path));
        assert_eq!((p[0], p[1]), (c.yaw_deg, c.pitch_deg), "{}", c.rel_path);
        let ours = c.camera_from_scan * ds.scans()[c.scan].world_from_scan.inverse();
        let (dr, dt) = diff(&p[2..], &ours);
        max_r = max_r.max(dr);
        max_t = max_t.max(dt);
    }

    // ImgList: every candidate's cut-out path, scan and alignment found, and pose.
    let mut by_query: BTreeMap<String, Vec<Vec<String>>> = BTreeMap::new();
    for l in fixture("imglist.txt") {
        by_query.entry(l[0].clone()).or_default().push(l);
    }
    let mut n = 0;
    for q in ds.queries() {
        let ref_cands = by_query.get(&q.file_name).unwrap_or_else(|| panic!("no reference list of {}", q.file_name));
        let ours: Vec<_> = ds.candidates().iter().filter(|c| c.query == q.name).collect();
        assert_eq!(ours.len(), ref_cands.len(), "{}", q.name);
        for (c, l) in ours.iter().zip(ref_cands) {
            assert_eq!(ds.cutout_path(&c.db_image), Some(l[2].as_str()));
            assert_eq!((l[3].as_str(), l[4].as_str()), ("1", "1"), "scan and alignment of {} found", l[2]);
            let p = nums(&l[5..]);
            match &c.camera_from_world {
                Some(pose) => {
                    let (dr, dt) = diff(&p, pose);
                    max_r = max_r.max(dr);
                    max_t = max_t.max(dt);
                }
                None => assert!(p.iter().all(|v| v.is_nan()), "{} {}: failure", q.name, l[2]),
            }
            n += 1;
        }
    }
    assert!(n > 0);

    // Queries: the file DensePV reads, shrunk by its imresize(I, 1/8), and its camera.
    let qs: BTreeMap<String, Vec<String>> = fixture("queries.txt").into_iter().map(|l| (l[0].clone(), l)).collect();
    assert_eq!(qs.len(), ds.queries().len(), "every query is readable in query/iphone7");
    for (i, q) in ds.queries().iter().enumerate() {
        let l = &qs[&q.file_name];
        let v = nums(&l[1..]);
        let query = ds.load_query(i).unwrap();
        let k = query.intrinsics;
        assert_eq!((k.width as f64, k.height as f64), (v[2], v[3]), "{}", q.name);
        assert_eq!((v[0], v[1]), (8.0 * v[2], 8.0 * v[3]), "{}: full resolution", q.name);
        // InLoc's K has the principal point at W/2 in continuous coordinates = W/2 − 0.5 0-based.
        assert!((k.fx - v[4]).abs() < 1e-12 && (k.fy - v[4]).abs() < 1e-12, "{}: {k:?} fl {}", q.name, v[4]);
        assert_eq!((k.cx + 0.5, k.cy + 0.5), (v[5], v[6]), "{}", q.name);
        let (s, ws) = digest(&query.rgb);
        assert_eq!((s as f64, ws as f64), (v[7], v[8]), "{}: pixels differ from Octave's imresize(I, 1/8)", q.name);
        // The native dataset's working image is the same shrink of the same photo.
        assert_eq!(NativeDataset::open(&native).unwrap().load_query(i).unwrap().rgb, query.rgb);
    }
    eprintln!("max difference to InLoc's loaders: rotation {max_r:e}, translation {max_t:e} m");
    assert!(max_r <= MAX_ROTATION_DIFF && max_t <= MAX_TRANSLATION_DIFF_M, "rotation {max_r:e}, translation {max_t:e}");
}
