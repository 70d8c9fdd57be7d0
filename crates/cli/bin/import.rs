//! rp-import: Imports a dataset (native folder or InLoc layout) into the store, validating it whole first.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Imports a dataset into the store. The whole dataset is validated first: a damaged dataset
/// imports nothing.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
    /// Dataset folder (overrides [dataset] path).
    #[arg(long)]
    dataset: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-import", || {
        let cfg = cli.common.config()?;
        // Open the dataset before the store, so a bad dataset leaves no cache behind.
        let store_dir_existed = cli.common.cache.exists();
        let store = cli.common.store(&cfg)?;
        let ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        let result = rp_pipeline::import::open_source(&ctx, cli.dataset.as_deref())
            .and_then(|source| rp_pipeline::import::run(&ctx, source.as_ref()));
        match result {
            Ok(report) => {
                rp_pipeline::report(&report);
                Ok(())
            }
            Err(e) => {
                drop(store);
                if !store_dir_existed {
                    let _ = std::fs::remove_dir_all(&cli.common.cache);
                }
                Err(e.context("stage import"))
            }
        }
    })
}
