//! Known-answer tests of rp-eval: thresholds, missing choices, oracle, table strings, curves,
//! PNG plots and submission files.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rp_core::Iso3;
use rp_core::pose::{iso_from_qt, look_at, orientation_error_rad, position_error_m};
use rp_eval::*;

/// Tolerances of recomputed errors and round-tripped poses.
const MAX_ERR_M: f64 = 1e-9;
const MAX_ERR_DEG: f64 = 1e-7;
const MAX_ROUND_TRIP_M: f64 = 1e-8;
const MAX_ROUND_TRIP_RAD: f64 = 1e-8;

fn gt_pose(i: usize) -> Iso3 {
    let eye = Point3::new(i as f64, 2.0 * i as f64, 1.5);
    look_at(&eye, &(eye + Vector3::new(3.0, 1.0 - i as f64 * 0.3, 0.2)), &-Vector3::z())
}

/// `gt` moved by `d_m` metres along world x and turned by `angle_deg` about its own y axis.
fn offset(gt: &Iso3, d_m: f64, angle_deg: f64) -> Iso3 {
    let world_from_camera = gt.inverse();
    let turned = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle_deg.to_radians()),
    );
    (Isometry3::translation(d_m, 0.0, 0.0) * world_from_camera * turned).inverse()
}

fn choice(method: &str, query: &str, pose: Option<Iso3>) -> MethodChoice {
    MethodChoice {
        method: method.to_string(),
        query: query.to_string(),
        chosen: pose.map(|p| Chosen { rank: 0, db_image: format!("db_{query}"), camera_from_world: p }),
    }
}

fn gt_of(n: usize) -> GroundTruth {
    (0..n).map(|i| (format!("q{i}"), gt_pose(i))).collect()
}

fn percents(e: &Evaluation, method: &str) -> Vec<f64> {
    e.method(method).unwrap().localised_percent.clone()
}

#[test]
fn offset_helper_has_the_errors_it_claims() {
    let gt = gt_pose(1);
    let est = offset(&gt, 0.3, 3.0);
    assert!((position_error_m(&est, &gt) - 0.3).abs() < MAX_ERR_M);
    assert!((orientation_error_rad(&est, &gt).to_degrees() - 3.0).abs() < MAX_ERR_DEG);
}

#[test]
fn pose_0_3m_3deg_off_counts_at_half_metre_not_quarter() {
    let gt = gt_of(1);
    let choices = [choice("A", "q0", Some(offset(&gt["q0"], 0.3, 3.0)))];
    let e = evaluate(&choices, &gt, &PAPER_THRESHOLDS).unwrap();
    assert_eq!(percents(&e, "A"), vec![0.0, 100.0, 100.0, 100.0]);
    let c = e.methods[0].queries[0].chosen.as_ref().unwrap();
    assert!((c.position_error_m - 0.3).abs() < MAX_ERR_M);
    assert!((c.orientation_error_deg - 3.0).abs() < MAX_ERR_DEG);
    // The rotation bound matters too: 6 degrees fails both 5-degree pairs.
    let turned = [choice("A", "q0", Some(offset(&gt["q0"], 0.1, 6.0)))];
    assert_eq!(percents(&evaluate(&turned, &gt, &PAPER_THRESHOLDS).unwrap(), "A"), vec![0.0, 0.0, 100.0, 100.0]);
}

#[test]
fn a_missing_choice_counts_as_failed() {
    let gt = gt_of(4);
    let choices = [
        choice("none-for-q1", "q0", Some(gt["q0"])),
        choice("none-for-q1", "q1", None),
        choice("none-for-q1", "q2", Some(gt["q2"])),
        choice("none-for-q1", "q3", Some(gt["q3"])),
        // No entry at all for q2 and q3, and one for a query without ground truth.
        choice("sparse", "q0", Some(gt["q0"])),
        choice("sparse", "q1", Some(offset(&gt["q1"], 0.4, 1.0))),
        choice("sparse", "unknown", Some(gt["q0"])),
    ];
    let e = evaluate(&choices, &gt, &PAPER_THRESHOLDS).unwrap();
    assert_eq!(e.num_queries, 4);
    assert_eq!(percents(&e, "none-for-q1"), vec![75.0; 4]);
    assert_eq!(percents(&e, "sparse"), vec![25.0, 50.0, 50.0, 50.0]);
    assert_eq!(e.method("sparse").unwrap().ignored_without_ground_truth, 1);
    assert_eq!(e.method("sparse").unwrap().queries.len(), 4);
    assert!(e.method("sparse").unwrap().queries[3].chosen.is_none());
}

#[test]
fn methods_keep_the_order_given() {
    let gt = gt_of(1);
    let names = ["zeta", "alpha", "DensePV w/ scan-graph", "beta"];
    let choices: Vec<_> = names.iter().map(|m| choice(m, "q0", Some(gt["q0"]))).collect();
    let e = evaluate(&choices, &gt, &PAPER_THRESHOLDS).unwrap();
    assert_eq!(e.methods.iter().map(|m| m.method.as_str()).collect::<Vec<_>>(), names);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let gt = gt_of(2);
    let ok = [choice("A", "q0", Some(gt["q0"]))];
    assert_eq!(evaluate(&ok, &GroundTruth::new(), &PAPER_THRESHOLDS), Err(EvalError::EmptyGroundTruth));
    assert!(matches!(evaluate(&ok, &gt, &[(f64::NAN, 5.0)]), Err(EvalError::InvalidThreshold { .. })));
    assert!(matches!(evaluate(&ok, &gt, &[(0.5, -1.0)]), Err(EvalError::InvalidThreshold { .. })));
    let mut nan = gt["q0"];
    nan.translation.vector.x = f64::NAN;
    assert_eq!(
        evaluate(&[choice("A", "q0", Some(nan))], &gt, &PAPER_THRESHOLDS),
        Err(EvalError::NonFinitePose { method: "A".into(), query: "q0".into() })
    );
    let mut bad_gt = gt.clone();
    bad_gt.insert("q9".into(), nan);
    assert!(matches!(evaluate(&ok, &bad_gt, &PAPER_THRESHOLDS), Err(EvalError::NonFiniteGroundTruth { .. })));
    let twice = [choice("A", "q0", None), choice("A", "q0", Some(gt["q0"]))];
    assert!(matches!(evaluate(&twice, &gt, &PAPER_THRESHOLDS), Err(EvalError::DuplicateChoice { .. })));
    // No choices at all: a valid, empty evaluation; no thresholds: no columns.
    assert!(evaluate(&[], &gt, &PAPER_THRESHOLDS).unwrap().methods.is_empty());
    assert!(evaluate(&ok, &gt, &[]).unwrap().methods[0].localised_percent.is_empty());
}

#[test]
fn oracle_picks_the_better_pose() {
    let gt = gt_of(3);
    let choices = [
        choice("A", "q0", Some(offset(&gt["q0"], 0.1, 1.0))),
        choice("B", "q0", Some(offset(&gt["q0"], 3.0, 1.0))),
        choice("A", "q1", Some(offset(&gt["q1"], 3.0, 1.0))),
        choice("B", "q1", Some(offset(&gt["q1"], 0.2, 1.0))),
        choice("A", "q2", None),
        choice("C", "q2", Some(gt["q2"])), // C is not a member
    ];
    let picked = oracle(&choices, &gt, &["A", "B"], "Oracle").unwrap();
    assert_eq!(picked.len(), 3);
    assert!(picked.iter().all(|c| c.method == "Oracle"));
    let e =
        evaluate(&choices.iter().cloned().chain(picked.clone()).collect::<Vec<_>>(), &gt, &PAPER_THRESHOLDS).unwrap();
    let q = &e.method("Oracle").unwrap().queries;
    assert!((q[0].chosen.as_ref().unwrap().position_error_m - 0.1).abs() < MAX_ERR_M);
    assert!((q[1].chosen.as_ref().unwrap().position_error_m - 0.2).abs() < MAX_ERR_M);
    assert!(q[2].chosen.is_none(), "no member chose a pose for q2");
    assert_eq!(percents(&e, "Oracle"), vec![66.66666666666667; 4]);
    assert_eq!(percents(&e, "A"), vec![100.0 / 3.0; 4]);

    // Equal position error: the smaller rotation error wins; fully equal: the first member wins.
    let tie =
        [choice("A", "q0", Some(offset(&gt["q0"], 0.3, 4.0))), choice("B", "q0", Some(offset(&gt["q0"], 0.3, 2.0)))];
    let t = oracle(&tie, &gt, &["A", "B"], "O").unwrap();
    assert_eq!(t[0].chosen.as_ref().unwrap().camera_from_world, tie[1].chosen.as_ref().unwrap().camera_from_world);
    let same =
        [choice("A", "q0", Some(gt["q0"])), MethodChoice { method: "B".into(), ..choice("A", "q0", Some(gt["q0"])) }];
    let mut same = same.to_vec();
    same[1].chosen.as_mut().unwrap().rank = 7;
    assert_eq!(oracle(&same, &gt, &["B", "A"], "O").unwrap()[0].chosen.as_ref().unwrap().rank, 7);

    // C beats the oracle only on q2 (where no member chose); A beats B on q0 and nowhere else.
    assert_eq!(percent_better(&e, "C", "Oracle").unwrap(), 100.0 / 3.0);
    assert_eq!(percent_better(&e, "A", "B").unwrap(), 100.0 / 3.0);
    assert_eq!(percent_better(&e, "Oracle", "Oracle").unwrap(), 0.0);
    assert_eq!(percent_better(&e, "X", "A"), Err(EvalError::UnknownMethod("X".into())));

    assert_eq!(oracle(&choices, &gt, &[], "O"), Err(EvalError::NoOracleMembers));
    assert_eq!(oracle(&choices, &gt, &["A", "Z"], "O"), Err(EvalError::UnknownMethod("Z".into())));
    assert_eq!(oracle(&choices, &gt, &["A", "A"], "O"), Err(EvalError::DuplicateMethod("A".into())));
}

/// A small evaluation with four methods in three sections and an oracle.
fn table_fixture() -> (Evaluation, Vec<RowSpec>) {
    let gt = gt_of(4);
    let mut choices = Vec::new();
    // DensePE: 1 of 4 within 0.25 m; DensePV: 2 of 4; "DensePV w/ sg": 3 of 4 at 1 m; oracle: all.
    let errors: [(&str, [f64; 4]); 4] = [
        ("DensePE", [0.1, 0.3, 0.9, 5.0]),
        ("DensePV", [0.1, 0.2, 0.4, 5.0]),
        ("DensePV w/ sg", [0.1, 0.3, 0.6, 1.5]),
        ("Oracle", [0.1, 0.1, 0.1, 0.1]),
    ];
    for (method, errs) in errors {
        for (i, d) in errs.iter().enumerate() {
            let q = format!("q{i}");
            choices.push(choice(method, &q, Some(offset(&gt[&q], *d, 1.0))));
        }
    }
    let e = evaluate(&choices, &gt, &PAPER_THRESHOLDS).unwrap();
    let rows = vec![
        RowSpec::new("DensePE", "w/o scan-graph"),
        RowSpec::new("DensePV", "w/o scan-graph"),
        RowSpec::new("DensePV w/ sg", "w/ scan-graph").label("DensePV"),
        RowSpec::new("Oracle", "oracle").label("Oracle (Upper-bound)"),
    ];
    (e, rows)
}

#[test]
fn table_renderings_have_the_numbers_and_markers() {
    let (e, rows) = table_fixture();
    let t = build_table(&e, &rows).unwrap();
    assert_eq!(t.columns, vec!["[0.25, 5]", "[0.50, 5]", "[1.00, 10]", "[2.00, 10]"]);
    assert_eq!(
        t.sections.iter().map(|s| s.label.as_str()).collect::<Vec<_>>(),
        ["w/o scan-graph", "w/ scan-graph", "oracle"]
    );

    let expected_terminal = "\
Method                [0.25, 5]   [0.50, 5]   [1.00, 10]   [2.00, 10]
----------------------------------------------------------------------
-- w/o scan-graph --
DensePE                    25.0        50.0         75.0*        75.0
DensePV                    50.0*       75.0*        75.0*        75.0
-- w/ scan-graph --
DensePV                    25.0        50.0         75.0*       100.0*
-- oracle --
Oracle (Upper-bound)      100.0       100.0        100.0        100.0
----------------------------------------------------------------------
% of 4 queries localised within [m, deg]; * best per column (oracle rows excluded)
";
    assert_eq!(t.to_terminal(), expected_terminal);

    let md = t.to_markdown();
    assert!(
        md.starts_with("| Method | [0.25, 5] | [0.50, 5] | [1.00, 10] | [2.00, 10] |\n|:---|---:|---:|---:|---:|\n")
    );
    assert!(md.contains("| **w/o scan-graph** | | | | |\n"));
    assert!(md.contains("| DensePV | **50.0** | **75.0** | **75.0** | 75.0 |\n"));
    assert!(md.contains("| DensePV | 25.0 | 50.0 | **75.0** | **100.0** |\n"));
    assert!(md.contains("| Oracle (Upper-bound) | 100.0 | 100.0 | 100.0 | 100.0 |\n"), "oracle never bold");

    let expected_csv = "\
section,method,within_0.25m_5deg,within_0.50m_5deg,within_1.00m_10deg,within_2.00m_10deg,queries,tied_top1,note
w/o scan-graph,DensePE,25.0,50.0,75.0,75.0,4,,
w/o scan-graph,DensePV,50.0,75.0,75.0,75.0,4,,
w/ scan-graph,DensePV,25.0,50.0,75.0,100.0,4,,
oracle,Oracle (Upper-bound),100.0,100.0,100.0,100.0,4,,
";
    assert_eq!(t.to_csv(), expected_csv);
    // The [1.00, 10] column is a three-way tie: every non-oracle row is marked.
    assert!(t.sections.iter().flat_map(|s| &s.rows).filter(|r| !r.is_oracle).all(|r| r.best[2]));
    // Deterministic.
    assert_eq!(build_table(&e, &rows).unwrap().to_terminal(), expected_terminal);
}

/// Issue 13, item 2: a method without any score shows "n/a" in every rendering (never 0.0, never
/// best), with one note per reason; tie counts reach the CSV.
#[test]
fn methods_without_scores_show_na_with_a_note() {
    let (e, mut rows) = table_fixture();
    let why = "no query has predicted normals (DenseNV, DensePNV need them)";
    // DensePV has the best [0.25, 5] value; as n/a it is neither shown nor marked.
    rows[1] = rows[1].clone().missing(why);
    rows[2] = rows[2].clone().missing(why).tied_top1(2);
    rows[0] = rows[0].clone().tied_top1(0);
    let t = build_table(&e, &rows).unwrap();
    assert_eq!(t.notes, vec![format!("n/a: {why}")]);
    let term = t.to_terminal();
    let line = term.lines().find(|l| l.starts_with("DensePV ")).unwrap();
    assert_eq!(line.split_whitespace().collect::<Vec<_>>(), ["DensePV", "n/a", "n/a", "n/a", "n/a"], "{term}");
    assert!(!term.contains("75.0*       100.0*"), "the n/a row's numbers are hidden:\n{term}");
    let pe = term.lines().find(|l| l.starts_with("DensePE ")).unwrap();
    assert_eq!(pe.matches('*').count(), 4, "DensePE is now best everywhere: {term}");
    assert!(term.ends_with(&format!("(oracle rows excluded)\nn/a: {why}\n")), "{term}");
    let md = t.to_markdown();
    assert!(md.contains("| DensePV | n/a | n/a | n/a | n/a |\n"), "{md}");
    assert!(md.ends_with(&format!("\nn/a: {why}\n")), "{md}");
    let csv = t.to_csv();
    assert!(csv.contains("\nw/o scan-graph,DensePE,25.0,50.0,75.0,75.0,4,0,\n"), "{csv}");
    assert!(
        csv.contains(&format!(
            "\nw/ scan-graph,DensePV,n/a,n/a,n/a,n/a,4,2,{}\n",
            "\"no query has predicted normals (DenseNV, DensePNV need them)\""
        )),
        "{csv}"
    );
    // Extra notes the caller adds come after the n/a lines.
    let mut t = t;
    t.notes.push("tied top-1: none".into());
    assert!(t.to_terminal().ends_with(&format!("n/a: {why}\ntied top-1: none\n")));
}

#[test]
fn table_rejects_unknown_and_repeated_methods_and_quotes_csv() {
    let (e, rows) = table_fixture();
    assert_eq!(build_table(&e, &[RowSpec::new("nope", "x")]), Err(EvalError::UnknownMethod("nope".into())));
    assert_eq!(build_table(&e, &[rows[0].clone(), rows[0].clone()]), Err(EvalError::DuplicateMethod("DensePE".into())));
    let t = build_table(&e, &[RowSpec::new("DensePE", "a, b").label("PE \"x\" | y")]).unwrap();
    assert!(t.to_csv().contains("\n\"a, b\",\"PE \"\"x\"\" | y\",25.0,"));
    assert!(t.to_markdown().contains("| PE \"x\" \\| y |"));
    // Nothing listed: only the header.
    assert_eq!(build_table(&e, &[]).unwrap().to_csv().lines().count(), 1);
    assert_eq!(column_labels(&[(0.5, 2.5), (1.0, 10.0)]), vec!["[0.50, 2.5]", "[1.00, 10]"]);
}

fn column_labels(t: &[(f64, f64)]) -> Vec<String> {
    t.iter().map(|&(m, d)| rp_eval::table::column_label(m, d)).collect()
}

#[test]
fn curves_count_queries_within_distance_and_rotation() {
    let gt = gt_of(4);
    let choices = [
        choice("A", "q0", Some(offset(&gt["q0"], 0.1, 1.0))),
        choice("A", "q1", Some(offset(&gt["q1"], 0.5, 9.0))),
        choice("A", "q2", Some(offset(&gt["q2"], 0.2, 11.0))), // fails the 10-degree bound
        choice("A", "q3", None),
    ];
    let e = evaluate(&choices, &gt, &PAPER_THRESHOLDS).unwrap();
    let c = accuracy_curves(&e, &[], 10.0, 2.0, 200).unwrap();
    assert_eq!(c.len(), 1);
    assert_eq!(c[0].name, "A");
    let p = &c[0].points;
    assert_eq!(p.len(), 201);
    assert_eq!(p[0], (0.0, 0.0));
    assert_eq!(p[10].1, 25.0); // x = 0.10 m
    assert_eq!(p[49].1, 25.0);
    assert_eq!(p[51].1, 50.0);
    assert_eq!(p[200], (2.0, 50.0));
    assert!(p.windows(2).all(|w| w[1].1 >= w[0].1 && w[1].0 > w[0].0));
    assert_eq!(accuracy_curves(&e, &["B"], 10.0, 2.0, 10), Err(EvalError::UnknownMethod("B".into())));
    assert!(matches!(accuracy_curves(&e, &[], 10.0, 2.0, 0), Err(EvalError::InvalidCurve { .. })));
    assert!(matches!(accuracy_curves(&e, &[], f64::NAN, 2.0, 5), Err(EvalError::InvalidCurve { .. })));
}

/// The 18 method names of the paper's Table 1 plus its oracle.
fn paper_method_names() -> Vec<String> {
    let single = ["DensePE", "DensePV", "PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"];
    let graph = ["DensePV", "PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"];
    single
        .iter()
        .map(|m| m.to_string())
        .chain(graph.iter().map(|m| format!("{m} w/ scan-graph")))
        .chain(["TrainPV (random)", "TrainPV (DPE)", "Oracle"].iter().map(|m| m.to_string()))
        .collect()
}

/// Curves that rise like the paper's Figure 3, one per method, each a little different.
fn paper_like_curves() -> Vec<Series> {
    paper_method_names()
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let top = 58.0 + (i as f64 * 7.3) % 23.0;
            let pts = (0..=200).map(|k| {
                let x = k as f64 * 0.01;
                (x, top * (1.0 - (-x * (3.0 + (i % 5) as f64)).exp()))
            });
            Series::new(name, pts.collect())
        })
        .collect()
}

fn decode(png: &[u8]) -> image::RgbImage {
    image::load_from_memory_with_format(png, image::ImageFormat::Png).unwrap().to_rgb8()
}

fn distinct_colours(img: &image::RgbImage) -> usize {
    img.pixels().map(|p| p.0).collect::<std::collections::HashSet<_>>().len()
}

/// Dark (text) pixels in the columns `x0..x1` of the image.
fn dark_pixels(img: &image::RgbImage, x0: u32, x1: u32) -> usize {
    (x0..x1)
        .flat_map(|x| (0..img.height()).map(move |y| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 90))
        .count()
}

#[test]
fn figure_png_decodes_has_size_colours_and_legend_text() {
    let curves = paper_like_curves();
    let png = accuracy_plot(&curves, 10.0).unwrap();
    let img = decode(&png);
    assert_eq!(img.dimensions(), (900, 600));
    // Ten palette colours plus greys, grid lines and anti-aliased text.
    assert!(distinct_colours(&img) > 20);
    for colour in [[31u8, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [23, 190, 207]] {
        assert!(img.pixels().any(|p| p.0 == colour), "series colour {colour:?} drawn");
    }
    // The legend (right part) holds text; so do the y tick labels (left margin).
    assert!(dark_pixels(&img, 760, 900) > 500, "legend text");
    assert!(dark_pixels(&img, 0, 60) > 100, "y axis title and tick labels");
    assert_eq!(accuracy_plot(&curves, 10.0).unwrap(), png, "same data, same bytes");
}

#[test]
fn line_plot_and_panels_for_training_curves() {
    let loss = Series::new("train loss", (1..=20).map(|e| (e as f64, 1.0 / e as f64)).collect());
    let val = Series::new("validation loss", (1..=20).map(|e| (e as f64, 1.2 / e as f64 + 0.05)).collect());
    let png = line_plot(&[loss.clone(), val.clone()], "epoch", "loss", "TrainPV loss").unwrap();
    let img = decode(&png);
    assert_eq!(img.dimensions(), (900, 600));
    assert!(distinct_colours(&img) > 10);
    assert_eq!(line_plot(&[loss.clone(), val.clone()], "epoch", "loss", "TrainPV loss").unwrap(), png);

    let acc = Series::new("validation accuracy", (1..=20).map(|e| (e as f64, 50.0 + e as f64 * 2.0)).collect());
    let panels = [
        Panel {
            title: "loss".into(),
            x_label: "epoch".into(),
            y_label: "loss".into(),
            series: vec![loss.clone(), val],
            ..Default::default()
        },
        Panel {
            title: "accuracy".into(),
            x_label: "epoch".into(),
            y_label: "%".into(),
            series: vec![acc],
            y_range: Some((0.0, 100.0)),
            ..Default::default()
        },
    ];
    let two = decode(&panels_plot(&panels, (900, 800)).unwrap());
    assert_eq!(two.dimensions(), (900, 800));

    // One point, a constant series, unnamed series: still drawn.
    assert!(line_plot(&[Series::new("", vec![(3.0, 3.0)])], "x", "y", "").is_ok());
    assert_eq!(line_plot(&[], "x", "y", "t"), Err(PlotError::Empty));
    assert_eq!(line_plot(&[Series::new("e", vec![])], "x", "y", "t"), Err(PlotError::Empty));
    assert_eq!(
        line_plot(&[Series::new("bad", vec![(0.0, f64::NAN)])], "x", "y", "t"),
        Err(PlotError::NonFinite { series: "bad".into() })
    );
    assert!(matches!(panels_plot(&panels, (10, 10)), Err(PlotError::Size { .. })));
    let reversed = Panel { x_range: Some((1.0, 0.0)), ..panels[0].clone() };
    assert!(matches!(panels_plot(&[reversed], (900, 600)), Err(PlotError::Draw(_))));
}

#[test]
fn submission_lines_round_trip() {
    let gt = gt_of(3);
    let choices = [
        choice("A", "q2", Some(gt["q2"])),
        choice("A", "q0", Some(offset(&gt["q0"], 0.3, 170.0))),
        choice("A", "q1", None),
    ];
    let text = submission(&choices).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "no line for q1");
    assert!(lines[0].starts_with("q0 ") && lines[1].starts_with("q2 "), "sorted by name");
    assert!(text.ends_with('\n'));
    for (line, original) in lines.iter().zip([&choices[1], &choices[0]]) {
        let f: Vec<&str> = line.split(' ').collect();
        assert_eq!(f.len(), 8);
        assert!(f[1..].iter().all(|v| v.split('.').nth(1).map(str::len) == Some(9)), "fixed decimals: {line}");
        let v: Vec<f64> = f[1..].iter().map(|s| s.parse().unwrap()).collect();
        assert!(v[0] >= 0.0, "w >= 0");
        let back = iso_from_qt([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]]).unwrap();
        let orig = original.chosen.as_ref().unwrap().camera_from_world;
        assert!(position_error_m(&back, &orig) < MAX_ROUND_TRIP_M);
        // The acos of the benchmark's measure cannot resolve below ~1e-8 rad, so compare quaternions.
        assert!(back.rotation.angle_to(&orig.rotation) < MAX_ROUND_TRIP_RAD);
    }
    assert_eq!(submission(&[]).unwrap(), "");
    assert_eq!(
        submission(&[choice("A", "q0", None), choice("B", "q1", None)]),
        Err(EvalError::MixedMethods { first: "A".into(), second: "B".into() })
    );
    assert_eq!(
        submission(&[choice("A", "my query.jpg", None)]),
        Err(EvalError::InvalidQueryName("my query.jpg".into()))
    );
    assert!(matches!(
        submission(&[choice("A", "q0", None), choice("A", "q0", None)]),
        Err(EvalError::DuplicateChoice { .. })
    ));
    // An identity pose prints without negative zeros.
    let id = submission(&[choice("A", "id", Some(Iso3::identity()))]).unwrap();
    assert_eq!(id, "id 1.000000000 0.000000000 0.000000000 0.000000000 0.000000000 0.000000000 0.000000000\n");
}

#[test]
fn error_listing_csv() {
    let gt = gt_of(2);
    let mut choices =
        vec![choice("A, quoted", "q0", Some(offset(&gt["q0"], 0.3, 3.0))), choice("A, quoted", "q1", None)];
    choices[0].chosen.as_mut().unwrap().rank = 3;
    let e = evaluate(&choices, &gt, &PAPER_THRESHOLDS).unwrap();
    assert_eq!(
        errors_csv(&e),
        "method,query,rank,db_image,position_error_m,orientation_error_deg\n\
         \"A, quoted\",q0,3,db_q0,0.300000,3.000000\n\
         \"A, quoted\",q1,,,,\n"
    );
}

#[test]
fn candidate_recall_counts_queries_with_any_candidate_within_each_threshold() {
    let gt = gt_of(4);
    let cand = |q: &str, rank: usize, d: f64, a: f64| Chosen {
        rank,
        db_image: format!("db_{q}_{rank}"),
        camera_from_world: offset(&gt[q], d, a),
    };
    let mut c: std::collections::BTreeMap<String, Vec<Chosen>> = std::collections::BTreeMap::new();
    // q0: one candidate inside every threshold, listed after a far one.
    c.insert("q0".into(), vec![cand("q0", 0, 5.0, 1.0), cand("q0", 1, 0.1, 1.0)]);
    // q1: 0.3 m / 3 deg (inside from [0.5, 5] on) and 0.2 m / 8 deg (inside from [1, 10] on only).
    c.insert("q1".into(), vec![cand("q1", 0, 0.2, 8.0), cand("q1", 1, 0.3, 3.0)]);
    // q2: nothing near; q3: no candidates at all; a query without ground truth is ignored.
    c.insert("q2".into(), vec![cand("q2", 0, 3.0, 1.0)]);
    c.insert("extra".into(), vec![cand("q2", 0, 0.0, 0.0)]);
    let r = candidate_recall(&c, &gt, &PAPER_THRESHOLDS, "Candidate recall").unwrap();
    assert_eq!(r.localised_percent, vec![25.0, 50.0, 50.0, 50.0]);
    assert_eq!(r.ignored_without_ground_truth, 1);
    // The per-query entry is the candidate within the finest threshold (q1: rank 1, inside from
    // [0.5, 5] on, not the nearer rank 0, inside from [1, 10] only), else the nearest.
    let ranks: Vec<Option<usize>> = r.queries.iter().map(|q| q.chosen.as_ref().map(|c| c.rank)).collect();
    assert_eq!(ranks, vec![Some(1), Some(1), Some(0), None]);
    // So the entries reproduce every column of the row (the paper's thresholds are nested).
    for (i, &(m, deg)) in PAPER_THRESHOLDS.iter().enumerate() {
        let n = r
            .queries
            .iter()
            .filter(|q| q.chosen.as_ref().is_some_and(|c| c.position_error_m <= m && c.orientation_error_deg <= deg))
            .count();
        assert_eq!(100.0 * n as f64 / 4.0, r.localised_percent[i], "threshold {i}");
    }
    // The recall bounds every method that picks one of the candidates, the oracle included.
    let picks: Vec<MethodChoice> =
        ["q0", "q1", "q2"].iter().map(|q| choice("M", q, Some(c[*q][0].camera_from_world))).collect();
    let e = evaluate(&picks, &gt, &PAPER_THRESHOLDS).unwrap();
    for (m, rc) in percents(&e, "M").iter().zip(&r.localised_percent) {
        assert!(m <= rc, "{m} > {rc}");
    }
    let mut nan = Chosen { rank: 0, db_image: "x".into(), camera_from_world: Iso3::identity() };
    nan.camera_from_world.translation.vector.x = f64::NAN;
    c.insert("q3".into(), vec![nan]);
    assert!(candidate_recall(&c, &gt, &PAPER_THRESHOLDS, "R").is_err());
}
