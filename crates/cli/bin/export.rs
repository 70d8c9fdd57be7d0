//! rp-export: Writes a native dataset in the InLoc layout, or a re-ranked InLoc `ImgList`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

/// Exports to InLoc's formats.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Writes a native dataset folder (what `rp-synth` makes) in the InLoc layout: scans as
    /// `ptx.mat`, cut-outs as JPEG + `.jpg.mat`, alignments, queries and the candidates as an
    /// `ImgList` `.mat`, so the InLoc import path can be exercised and compared with the native one.
    Layout {
        /// Native dataset folder.
        #[arg(long)]
        dataset: PathBuf,
        /// Output folder (must not exist).
        #[arg(long)]
        out: PathBuf,
    },
    /// Writes the candidates of every scored query re-ranked by one method as an InLoc `ImgList`
    /// `.mat` (queryname, topNname, topNscore = the method's score, P), for InLoc's MATLAB tools.
    /// With `[dataset] format = "inloc"`, names are InLoc's (cut-out paths, query file names).
    Imglist {
        #[command(flatten)]
        common: rightplace::Common,
        /// Method and render mode, e.g. `DensePV+S@graph` (or `DensePE`).
        #[arg(long)]
        method: String,
        /// The `.mat` file to write.
        #[arg(long)]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-export", || match &cli.command {
        Command::Layout { dataset, out } => {
            anyhow::ensure!(!out.exists(), "{}: already exists", out.display());
            let native = rp_dataset::NativeDataset::open(dataset)?;
            let r = rp_inloc::export_native_as_inloc(&native, out)
                .with_context(|| format!("exporting to {}", out.display()))?;
            eprintln!("rp-export: {} scans, {} database images -> {}", r.scans, r.db_images, out.display());
            Ok(())
        }
        Command::Imglist { common, method, out } => {
            let cfg = common.config()?;
            let store = common.existing_store(&cfg)?;
            let ranked = rp_pipeline::eval::reranked(&store, method)?;
            let tmp = out.with_extension("mat.tmp");
            match cfg.dataset.format {
                rp_config::DatasetFormat::Inloc => {
                    let ds = rp_inloc::InlocDataset::open(&cfg.resolve(&cfg.dataset.path), &cfg.dataset.inloc)?;
                    ds.write_imglist(&tmp, &ranked)?;
                }
                rp_config::DatasetFormat::Native | rp_config::DatasetFormat::Kapture => {
                    rp_inloc::write_imglist(&tmp, &ranked)?
                }
            }
            std::fs::rename(&tmp, out).with_context(|| format!("{}", out.display()))?;
            eprintln!("rp-export: {} queries re-ranked by {method} -> {}", ranked.len(), out.display());
            Ok(())
        }
    })
}
