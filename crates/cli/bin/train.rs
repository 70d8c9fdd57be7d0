//! rp-train: TrainPV — builds the (random) and (DPE) training sets, trains the score CNN on each
//! and scores every test candidate with both models (stages trainset, train, trainscore).

use std::process::ExitCode;

use rp_pipeline::stage;
use rp_store::records::EpochRow;

fn main() -> ExitCode {
    rightplace::stage_main_then(
        "rp-train",
        "Trains TrainPV on the training queries and scores the test candidates with it.",
        &[stage::TRAINSET, stage::TRAIN, stage::TRAINSCORE],
        |store| {
            let mut rows = store.current_records::<EpochRow>(stage::TRAIN)?;
            rows.sort_by(|a, b| (&a.variant, a.epoch).cmp(&(&b.variant, b.epoch)));
            if !rows.is_empty() {
                println!(
                    "{:<8} {:>5} {:>11} {:>9} {:>10} {:>5}",
                    "variant", "epoch", "train_loss", "val_loss", "val_top1", "best"
                );
                for r in rows {
                    println!(
                        "{:<8} {:>5} {:>11.4} {:>9.4} {:>10.3} {:>5}",
                        r.variant,
                        r.epoch,
                        r.train_loss,
                        r.val_loss,
                        r.val_top1,
                        if r.best == 1 { "*" } else { "" }
                    );
                }
            }
            Ok(())
        },
    )
}
