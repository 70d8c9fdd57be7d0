//! rp-scangraph: Builds the image-scan graph: each database image linked to the nearby scans that explain its pixels.

use std::process::ExitCode;

use clap::Parser;

/// Builds the image-scan graph: each database image linked to the nearby scans that explain its pixels.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::stage_main("rp-scangraph", &cli.common, rp_pipeline::stage::SCANGRAPH)
}
