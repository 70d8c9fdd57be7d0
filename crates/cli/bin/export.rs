//! rp-export: Writes a native dataset (e.g. the built-in building) in the InLoc dataset layout.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;

/// Writes a native dataset folder (what `rp-synth` makes) in the InLoc layout: scans as
/// `ptx.mat`, cut-outs as JPEG + `.jpg.mat`, alignments, queries and the candidates as an
/// `ImgList` `.mat`, so the InLoc import path can be exercised and compared with the native one.
#[derive(Parser)]
#[command(version)]
struct Cli {
    /// Native dataset folder.
    #[arg(long)]
    dataset: PathBuf,
    /// Output folder (must not exist).
    #[arg(long)]
    out: PathBuf,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-export", || {
        anyhow::ensure!(!cli.out.exists(), "{}: already exists", cli.out.display());
        let native = rp_dataset::NativeDataset::open(&cli.dataset)?;
        let r = rp_inloc::export_native_as_inloc(&native, &cli.out)
            .with_context(|| format!("exporting to {}", cli.out.display()))?;
        eprintln!("rp-export: {} scans, {} database images -> {}", r.scans, r.db_images, cli.out.display());
        Ok(())
    })
}
