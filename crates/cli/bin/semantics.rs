//! rp-semantics: Maps ADE20K labels to superclasses: verification masks A/B/C for queries, labelled scan points for PSC.

use std::process::ExitCode;

fn main() -> ExitCode {
    rightplace::stage_main(
        "rp-semantics",
        "Maps ADE20K labels to superclasses: verification masks A/B/C for queries, labelled scan points for PSC.",
        &[rp_pipeline::stage::SEMANTICS],
    )
}
