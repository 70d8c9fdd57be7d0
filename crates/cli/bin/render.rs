//! rp-render: Renders every candidate pose from its database image's own scan and from the scan graph.

use std::process::ExitCode;

use clap::Parser;

/// Renders every candidate pose from its database image's own scan and from the scan graph.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::stage_main("rp-render", &cli.common, rp_pipeline::stage::RENDER)
}
