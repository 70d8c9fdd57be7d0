//! rp-normals: Bakes per-point scan normals and database-image normal maps (plane fit over the scan-grid neighbourhood).

use std::process::ExitCode;

fn main() -> ExitCode {
    rightplace::stage_main(
        "rp-normals",
        "Bakes per-point scan normals and database-image normal maps (plane fit over the scan-grid neighbourhood).",
        &[rp_pipeline::stage::NORMALS],
    )
}
