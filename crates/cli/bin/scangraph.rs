//! rp-scangraph: Builds the image-scan graph: each database image linked to the nearby scans that explain its pixels.

use std::process::ExitCode;

fn main() -> ExitCode {
    rightplace::stage_main(
        "rp-scangraph",
        "Builds the image-scan graph: each database image linked to the nearby scans that explain its pixels.",
        &[rp_pipeline::stage::SCANGRAPH],
    )
}
