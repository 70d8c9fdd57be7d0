//! DensePV against InLoc's own code: for candidates of the `tiny` preset exported to the InLoc
//! layout, InLoc_demo's `parfor_densePV` (unmodified, under Octave with VLFeat 0.9.21) wrote the
//! photo it shrank, the render and its valid mask it scored, and its score
//! (`tools/inloc_reference/run_densepv.sh`, the subset committed by `make_score_fixture.sh`).
//! `score_candidate` on exactly those images must give the same DensePV score.
//!
//! `RP_INLOC_REFERENCE_DIR=<dump dir> RP_INLOC_REFERENCE_CSV=<csv>` runs the same check on a
//! whole reference run instead of the committed subset.

use rp_core::Grid;
use rp_dsift::DsiftConfig;
use rp_score::{Method, QueryView, RenderView, ScoreConfig, rgb_to_gray, score_candidate};
use rp_semantics::{PscLevel, SuperclassTable};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Largest tolerated relative difference from the reference's score. The reference computes
/// in single precision (descriptor distances, quantile, reciprocal); the project in single
/// precision distances and a double median.
const MAX_REL_DIFF: f64 = 1e-4;

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/inloc_reference")
}

fn rgb(path: &Path) -> Grid<u8> {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8();
    Grid::from_vec(img.width() as usize, img.height() as usize, 3, img.into_raw()).unwrap()
}

fn mask(path: &Path) -> Vec<bool> {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_luma8();
    img.into_raw().into_iter().map(|v| v > 127).collect()
}

struct Row {
    status: String,
    score: Option<f64>,
    mask_pixels: Option<usize>,
}

fn read_csv(path: &Path) -> BTreeMap<(String, String), Row> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("query,db,status,score,mask_pixels,query_width,query_height"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 7, "{l}");
            let stem = |s: &str| Path::new(s).file_stem().unwrap().to_string_lossy().into_owned();
            let row = Row { status: f[2].to_string(), score: f[3].parse().ok(), mask_pixels: f[4].parse().ok() };
            ((stem(f[0]), stem(f[1])), row)
        })
        .collect()
}

#[test]
fn densepv_equals_inlocs_on_the_images_inloc_scored() {
    let (dir, csv) = match (std::env::var_os("RP_INLOC_REFERENCE_DIR"), std::env::var_os("RP_INLOC_REFERENCE_CSV")) {
        (Some(d), Some(c)) => (PathBuf::from(d), PathBuf::from(c)),
        _ => (fixture_dir(), fixture_dir().join("scores.csv")),
    };
    let rows = read_csv(&csv);
    let table = SuperclassTable::builtin();
    let dsift = DsiftConfig::default();
    let cfg = ScoreConfig::default();
    let (mut checked, mut worst) = (0usize, (0.0f64, String::new()));
    for ((q, db), row) in &rows {
        let render_png = dir.join(format!("{q}__{db}.render.png"));
        if row.status != "ok" || !render_png.exists() {
            continue;
        }
        let photo = rgb(&dir.join(format!("{q}.query.png")));
        let render = rgb(&render_png);
        let valid = mask(&dir.join(format!("{q}__{db}.mask.png")));
        assert_eq!(Some(valid.iter().filter(|&&v| v).count()), row.mask_pixels, "{q} {db}: mask pixels");
        let (w, h) = (photo.width, photo.height);
        let gray = rgb_to_gray(&photo);
        let rgray = rgb_to_gray(&render);
        let normals = Grid::filled(w, h, 3, f32::NAN);
        let labels = Grid::filled(w, h, 1, 0u16);
        let qv = QueryView { width: w, height: h, gray: &gray, normals: None, labels: None, keep: None };
        let rv = RenderView { gray: &rgray, valid: &valid, normals: &normals, labels: &labels };
        let (scores, _) = score_candidate(&qv, &rv, None, &dsift, &cfg, &table, PscLevel::Class).unwrap();
        let ours = scores.iter().find(|s| s.method == Method::DensePV).unwrap().value.expect("a score");
        let theirs = row.score.unwrap();
        let rel = (ours - theirs).abs() / theirs.abs();
        println!("{q} {db}: reference {theirs:.9}, ours {ours:.9}, relative difference {rel:.2e}");
        if rel > worst.0 {
            worst = (rel, format!("{q} {db}"));
        }
        checked += 1;
    }
    println!("{checked} candidates, largest relative difference {:.3e} ({})", worst.0, worst.1);
    assert!(checked >= 6, "only {checked} candidates with images in {}", dir.display());
    assert!(worst.0 <= MAX_REL_DIFF, "largest relative difference {:.3e} at {}", worst.0, worst.1);
}
