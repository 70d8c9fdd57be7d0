//! rp-render: Renders every candidate pose from its database image's own scan and from the scan graph.

use std::process::ExitCode;

fn main() -> ExitCode {
    rightplace::stage_main(
        "rp-render",
        "Renders every candidate pose from its database image's own scan and from the scan graph.",
        &[rp_pipeline::stage::RENDER],
    )
}
