//! rp-score: Scores every candidate render with DensePV, DenseNV, DensePNV, their +S variants and PSC.

use std::process::ExitCode;

fn main() -> ExitCode {
    rightplace::stage_main(
        "rp-score",
        "Scores every candidate render with DensePV, DenseNV, DensePNV, their +S variants and PSC.",
        &[rp_pipeline::stage::SCORE],
    )
}
