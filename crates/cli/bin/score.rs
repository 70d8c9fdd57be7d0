//! rp-score: Scores every candidate render with DensePV, DenseNV, DensePNV, their +S variants and PSC.

use std::process::ExitCode;

use clap::Parser;

/// Scores every candidate render with DensePV, DenseNV, DensePNV, their +S variants and PSC.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::stage_main("rp-score", &cli.common, rp_pipeline::stage::SCORE)
}
