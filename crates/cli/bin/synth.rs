//! rp-synth: Generates the built-in InLoc-like dataset (a preset of [synth]) as a native dataset folder.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;

/// Generates a built-in InLoc-like building (two floors, scans, database cut-outs, queries with
/// predicted labels and normals, DensePE-like candidates) into a native dataset folder. The
/// folder is written aside and renamed into place; an existing folder made from the same preset
/// is left as it is.
#[derive(Parser)]
#[command(version)]
struct Cli {
    /// The pipeline configuration (holds the presets).
    #[arg(long, default_value = "pipeline.toml", env = "RP_CONFIG")]
    config: PathBuf,
    /// Preset name (overrides [dataset] preset).
    #[arg(long)]
    preset: Option<String>,
    /// Output folder (overrides [dataset] path).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Regenerate even if the folder is up to date.
    #[arg(long)]
    force: bool,
}

/// File in the dataset folder recording the canonical preset it was made from.
const STAMP: &str = ".rp-synth-config.json";

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-synth", || {
        let cfg = rp_config::PipelineConfig::load(&cli.config)?;
        let name = cli.preset.clone().unwrap_or_else(|| cfg.dataset.preset.clone());
        let preset = cfg.preset(&name).map_err(anyhow::Error::msg).with_context(|| cli.config.display().to_string())?;
        let out = cli.out.clone().unwrap_or_else(|| cfg.resolve(&cfg.dataset.path));
        let stamp = rp_store::canonical_json(preset)?;
        if !cli.force
            && std::fs::read_to_string(out.join(STAMP)).is_ok_and(|s| s == stamp)
            && out.join("dataset.json").exists()
        {
            eprintln!("rp-synth: {} is up to date (preset {name})", out.display());
            return Ok(());
        }
        let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
        std::fs::create_dir_all(parent).with_context(|| format!("{}: cannot create", parent.display()))?;
        let tmp = parent.join(format!(
            ".{}.tmp-{}",
            out.file_name().and_then(|n| n.to_str()).unwrap_or("dataset"),
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&tmp);
        let t0 = std::time::Instant::now();
        let summary = rp_dataset::generate_to_dir(preset, &tmp).with_context(|| format!("generating preset {name}"))?;
        std::fs::write(tmp.join(STAMP), &stamp).with_context(|| format!("{}", tmp.display()))?;
        if out.exists() {
            std::fs::remove_dir_all(&out).with_context(|| format!("{}: cannot replace", out.display()))?;
        }
        std::fs::rename(&tmp, &out).with_context(|| format!("{}: cannot move into place", out.display()))?;
        eprintln!(
            "rp-synth: preset {name}: {} scans ({} points), {} database images, {} queries, {} candidates in {:.1} s -> {}",
            summary.scans,
            summary.scan_points,
            summary.db_images,
            summary.queries,
            summary.candidates,
            t0.elapsed().as_secs_f64(),
            out.display()
        );
        Ok(())
    })
}
