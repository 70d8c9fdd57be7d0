//! rp-predict: Predicts ADE20K labels and camera-frame surface normals for query photos (and database cut-outs) with the ONNX models of [predict].

use std::process::ExitCode;

use clap::Parser;

/// Predicts per-pixel ADE20K labels and camera-frame normals for the imported photos with the
/// ONNX models named in `[predict]` (tract, CPU). The models are loaded and checked, and every
/// photo's size against their resize policy, before anything is written.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
    #[command(flatten)]
    shard: rightplace::ShardArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-predict", || {
        let cfg = cli.common.stage_config()?;
        if !rp_pipeline::predict::in_use(&cfg) {
            eprintln!("predict: nothing to do ([predict] is disabled or names no model)");
            return Ok(());
        }
        // Models first: a missing or bad model fails before the store is opened.
        let models = rp_pipeline::predict::load_models(&cfg)?;
        let (store, shard) = match cli.shard.shard {
            Some(_) => cli.shard.open(&cli.common, &cfg, &[rp_pipeline::stage::PREDICT])?,
            None => (cli.common.existing_store(&cfg)?, None),
        };
        let mut ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        ctx.run.shard = shard;
        let report = rp_pipeline::predict::run_with(&ctx, &models)?;
        rp_pipeline::report(&report);
        Ok(())
    })
}
