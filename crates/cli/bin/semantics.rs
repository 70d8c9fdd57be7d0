//! rp-semantics: Maps ADE20K labels to superclasses: verification masks A/B/C for queries, labelled scan points for PSC.

use std::process::ExitCode;

use clap::Parser;

/// Maps ADE20K labels to superclasses: verification masks A/B/C for queries, labelled scan points for PSC.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::stage_main("rp-semantics", &cli.common, rp_pipeline::stage::SEMANTICS)
}
