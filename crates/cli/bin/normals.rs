//! rp-normals: Bakes per-point scan normals and database-image normal maps (plane fit over the scan-grid neighbourhood).

use std::process::ExitCode;

use clap::Parser;

/// Bakes per-point scan normals and database-image normal maps (plane fit over the scan-grid neighbourhood).
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::stage_main("rp-normals", &cli.common, rp_pipeline::stage::NORMALS)
}
