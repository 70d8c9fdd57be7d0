//! rp-inspect: Looks into a cache: stages, runs, items, artifacts, lineage, why a stage would rerun, PNG export, gc.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Looks into a rightplace cache.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One line per stage: items, last run, what it computed.
    Stages,
    /// Recent runs and why their items were computed.
    Runs {
        /// Only this stage.
        stage: Option<String>,
        #[arg(long, default_value_t = 10)]
        limit: usize,
    },
    /// Items (heads) of a stage.
    Items {
        stage: String,
        /// Only keys starting with this.
        #[arg(default_value = "")]
        prefix: String,
    },
    /// Metadata, artifacts and lineage of one item.
    Show { stage: String, item: String },
    /// What a stage would recompute with the current config, and why (computes nothing).
    Why {
        /// Stages to plan (default: all but import, in order; import only when named).
        stages: Vec<String>,
    },
    /// Exports an image-like artifact as PNG.
    Export {
        stage: String,
        item: String,
        artifact: String,
        #[arg(long, short)]
        out: PathBuf,
    },
    /// A candidate render beside its query: photo | render | depth | normals | labels.
    Compare {
        query: String,
        rank: i64,
        #[arg(long, default_value = "graph")]
        mode: String,
        #[arg(long, short)]
        out: PathBuf,
    },
    /// Why the scan graph changed a query's decision: per candidate its error, rendered fraction
    /// and scores in both modes, each method's top-1, and the scans each merged render drew from.
    Explain {
        query: String,
        /// Methods whose scores are shown, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "DensePV,DensePV+S,DensePNV")]
        methods: Vec<String>,
    },
    /// Removes blobs no index row refers to (and, with --items, items no head needs).
    Gc {
        #[arg(long)]
        items: bool,
    },
    /// Verifies every blob of the cache and the index's references.
    Check,
    /// Prints what the cache holds for its current heads, one sorted line each: heads (with
    /// fingerprints), their artifacts (blob hashes) and their records, without run ids or times,
    /// so `diff` of two dumps says whether two caches hold the same results (e.g. a sharded run
    /// merged against an unsharded one).
    Dump,
    /// Runs a read-only SQL query against the index.
    Sql { query: String },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-inspect", || {
        let cfg = cli.common.config()?;
        // Only gc writes; everything else reads, through a connection that writes nothing.
        let store = match cli.command {
            Command::Gc { .. } => cli.common.existing_store(&cfg)?,
            _ => cli.common.read_only_store(&cfg)?,
        };
        let ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        use rp_pipeline::inspect;
        match &cli.command {
            Command::Stages => print!("{}", inspect::stages(&store)?),
            Command::Runs { stage, limit } => print!("{}", inspect::runs(&store, stage.as_deref(), *limit)?),
            Command::Items { stage, prefix } => print!("{}", inspect::items(&store, stage, prefix)?),
            Command::Show { stage, item } => print!("{}", inspect::show(&store, stage, item)?),
            Command::Why { stages } => {
                // plan every stage in pipeline order so upstream changes reach downstream ones;
                // print the stages asked for (all but import by default). Import reads the
                // dataset folder named on rp-import's command line, which `why` does not know:
                // it is planned (and propagated) only when named.
                let mut changing = inspect::Changing::new();
                for s in rp_pipeline::stage::ALL {
                    let named = stages.iter().any(|x| x == s);
                    if s == rp_pipeline::stage::IMPORT && !named {
                        continue;
                    }
                    let asked = named || stages.is_empty();
                    let text = inspect::why_after(&ctx, s, &mut changing)?;
                    if asked {
                        print!("{text}");
                    }
                }
                for s in stages.iter().filter(|s| !rp_pipeline::stage::ALL.contains(&s.as_str())) {
                    print!("{}", inspect::why(&ctx, s)?);
                }
            }
            Command::Export { stage, item, artifact, out } => {
                inspect::export(&store, stage, item, artifact, out)?;
                eprintln!("wrote {}", out.display());
            }
            Command::Compare { query, rank, mode, out } => {
                inspect::compare(&store, query, *rank, mode, out)?;
                eprintln!("wrote {}", out.display());
            }
            Command::Explain { query, methods } => print!("{}", inspect::explain(&store, query, methods)?),
            Command::Gc { items } => {
                let r = store.gc(*items)?;
                println!(
                    "removed {} items, {} blobs ({} bytes), {} temporary files",
                    r.items_removed, r.blobs_removed, r.bytes_removed, r.temp_files_removed
                );
            }
            Command::Check => {
                let problems = store.check_consistency()?;
                for p in &problems {
                    println!("{p}");
                }
                anyhow::ensure!(problems.is_empty(), "{} problems found", problems.len());
                println!("cache is consistent");
            }
            Command::Dump => {
                for line in store.dump()? {
                    println!("{line}");
                }
            }
            Command::Sql { query } => {
                let (cols, rows) = store.query_strings(query)?;
                println!("{}", cols.join("\t"));
                for r in rows {
                    println!("{}", r.join("\t"));
                }
            }
        }
        Ok(())
    })
}
