//! rp-merge: brings shard stores (stage runs with `--shard I/N`) into the main store.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;

/// Merges shard stores into the main store (`--cache`): each shard item's blobs are copied and
/// verified, its index rows inserted in one transaction. Refuses shards computed with another
/// config or code version, on another state of the main store, unfinished or damaged. Merging
/// again changes nothing. When all N shards of a stage are merged at once, heads of items no
/// longer in the stage are removed, as an unsharded run does.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
    /// Shard store folders.
    shards: Vec<PathBuf>,
    /// Merge every shard store made for these stages under CACHE/shards/STAGES/ (the default
    /// folder of `--shard`; STAGES as the shard runs name them, e.g. `render` or `trainset`).
    #[arg(long, value_name = "STAGES")]
    stages: Option<String>,
    /// Remove each shard store once it is merged.
    #[arg(long)]
    remove: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-merge", || {
        let cfg = cli.common.config()?;
        let mut roots = cli.shards.clone();
        if let Some(stages) = &cli.stages {
            let dir = cli.common.cache.join("shards").join(stages);
            if !dir.exists() && cli.shards.is_empty() {
                // The shards ran nothing (e.g. rp-predict with [predict] off makes no shard store).
                println!("merge: no shard stores under {}: nothing to merge", dir.display());
                return Ok(());
            }
            let entries = std::fs::read_dir(&dir)
                .with_context(|| format!("{}: cannot list the shard stores of {stages}", dir.display()))?;
            let mut found: Vec<PathBuf> = entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().contains("-of-")))
                .collect();
            found.sort();
            roots.extend(found);
        }
        if roots.is_empty() {
            anyhow::bail!("no shard stores given (name their folders, or --stages STAGES)");
        }
        let store = cli.common.existing_store(&cfg)?;
        let ids = rp_pipeline::stage_identities(&cfg)?;
        let t0 = Instant::now();
        let report = store.merge_shards(&roots, &ids)?;
        let secs = t0.elapsed().as_secs_f64();
        if report.nothing_new() {
            println!("merge: nothing new in {} shard stores ({secs:.2} s): already merged", roots.len());
        }
        for (stage, m) in &report.stages {
            if m.heads == 0 && m.heads_removed == 0 {
                continue;
            }
            println!(
                "merge: {stage}: {} shard(s){}, {} heads set, {} new items, {} blobs copied ({}), {} heads of items gone removed",
                m.shards,
                if m.complete { " (all)" } else { " (not all: heads of items gone from the stage are kept)" },
                m.heads,
                m.new_items,
                m.blobs,
                rp_runner::human_bytes(m.bytes),
                m.heads_removed
            );
        }
        if !report.nothing_new() {
            println!("merge: done in {secs:.2} s");
        }
        if cli.remove {
            for r in &roots {
                std::fs::remove_dir_all(r)
                    .with_context(|| format!("{}: cannot remove the merged shard store", r.display()))?;
            }
        }
        Ok(())
    })
}
