//! rp-train: TrainPV — builds the (random) and (DPE) training sets, trains the score CNN on each
//! and scores every test candidate with both models (stages trainset, train, trainscore).

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use rp_pipeline::stage;
use rp_store::records::EpochRow;

/// Trains TrainPV on the training queries and scores the test candidates with it.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-train", || {
        let cfg = cli.common.config()?;
        let store = cli.common.store(&cfg)?;
        let ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        for s in [stage::TRAINSET, stage::TRAIN, stage::TRAINSCORE] {
            let report = rp_pipeline::run_stage(&ctx, s).with_context(|| format!("stage {s}"))?;
            rp_pipeline::report(&report);
        }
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
    })
}
