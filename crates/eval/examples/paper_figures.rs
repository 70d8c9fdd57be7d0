//! Writes example outputs of rp-eval for a synthetic 329-query evaluation with the paper's method
//! names: `cargo run -p rp-eval --example paper_figures -- OUT_DIR` (default /tmp/rp-eval).

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rp_core::pose::look_at;
use rp_eval::*;

/// Deterministic pseudo-random numbers in [0, 1) (a 64-bit LCG), so the example needs no RNG crate.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "/tmp/rp-eval".into()));
    std::fs::create_dir_all(&out)?;
    let sections: Vec<(String, &str)> = {
        let single = ["DensePE", "DensePV", "PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"];
        let graph = ["DensePV", "PSC", "DensePV+S", "DenseNV", "DenseNV+S", "DensePNV", "DensePNV+S"];
        single
            .iter()
            .map(|m| (m.to_string(), "w/o scan-graph"))
            .chain(graph.iter().map(|m| (format!("{m} w/ scan-graph"), "w/ scan-graph")))
            .chain([("TrainPV (random)".to_string(), "trained"), ("TrainPV (DPE)".to_string(), "trained")])
            .collect()
    };
    let mut rng = Lcg(7);
    let gt: GroundTruth = (0..329)
        .map(|i| {
            let eye = nalgebra::Point3::new(rng.next() * 50.0, rng.next() * 30.0, 1.5);
            let target = eye + Vector3::new(rng.next() - 0.5, rng.next() - 0.5, 0.0);
            (format!("IMG_{:04}.JPG", i), look_at(&eye, &target, &-Vector3::z()))
        })
        .collect();
    let mut choices = Vec::new();
    for (m, (method, _)) in sections.iter().enumerate() {
        let success = 0.55 + 0.2 * ((m * 5) % 7) as f64 / 7.0;
        for (query, pose) in &gt {
            let chosen = if rng.next() < 0.03 {
                None
            } else {
                let right_place = rng.next() < success;
                let d = if right_place { rng.next().powi(2) * 1.5 } else { 3.0 + rng.next() * 20.0 };
                let deg = if right_place { rng.next() * 8.0 } else { rng.next() * 180.0 };
                let world_from_camera = Isometry3::translation(d, 0.0, 0.0) * pose.inverse();
                let turn = Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), deg.to_radians()),
                );
                Some(Chosen {
                    rank: (rng.next() * 10.0) as usize,
                    db_image: format!("cutout_{m}.jpg"),
                    camera_from_world: (world_from_camera * turn).inverse(),
                })
            };
            choices.push(MethodChoice { method: method.clone(), query: query.clone(), chosen });
        }
    }
    let members = ["DensePV", "DensePV w/ scan-graph", "DensePV+S w/ scan-graph", "DensePNV w/ scan-graph"];
    choices.extend(oracle(&choices, &gt, &members, "Oracle (Upper-bound)")?);
    let evaluation = evaluate(&choices, &gt, &PAPER_THRESHOLDS)?;
    let mut rows: Vec<RowSpec> =
        sections.iter().map(|(m, s)| RowSpec::new(m, s).label(m.trim_end_matches(" w/ scan-graph"))).collect();
    rows.push(RowSpec::new("Oracle (Upper-bound)", "oracle"));
    let table = build_table(&evaluation, &rows)?;
    print!("{}", table.to_terminal());
    std::fs::write(out.join("table1.md"), table.to_markdown())?;
    std::fs::write(out.join("table1.csv"), table.to_csv())?;
    std::fs::write(out.join("errors.csv"), errors_csv(&evaluation))?;
    let one: Vec<MethodChoice> = choices.iter().filter(|c| c.method == "DensePNV w/ scan-graph").cloned().collect();
    std::fs::write(out.join("submission_densepnv_sg.txt"), submission(&one)?)?;

    let curves = accuracy_curves(&evaluation, &[], 10.0, 2.0, 200)?;
    std::fs::write(out.join("figure3.png"), accuracy_plot(&curves, 10.0)?)?;

    let epochs = 1..=30;
    let train =
        Series::new("train loss", epochs.clone().map(|e| (e as f64, 0.7 * (-(e as f64) / 8.0).exp() + 0.1)).collect());
    let val = Series::new(
        "validation loss",
        epochs.clone().map(|e| (e as f64, 0.7 * (-(e as f64) / 10.0).exp() + 0.15)).collect(),
    );
    let acc = Series::new(
        "validation accuracy",
        epochs.map(|e| (e as f64, 90.0 - 40.0 * (-(e as f64) / 6.0).exp())).collect(),
    );
    std::fs::write(
        out.join("loss.png"),
        line_plot(&[train.clone(), val.clone()], "epoch", "loss", "TrainPV training loss")?,
    )?;
    let panels = [
        Panel {
            title: "TrainPV loss".into(),
            x_label: "epoch".into(),
            y_label: "loss".into(),
            series: vec![train, val],
            ..Default::default()
        },
        Panel {
            title: "TrainPV accuracy".into(),
            x_label: "epoch".into(),
            y_label: "accuracy [%]".into(),
            series: vec![acc],
            y_range: Some((0.0, 100.0)),
            ..Default::default()
        },
    ];
    std::fs::write(out.join("training.png"), panels_plot(&panels, (900, 800))?)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}
