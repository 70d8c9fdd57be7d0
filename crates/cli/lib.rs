//! What every rightplace binary shares: the common flags (`--config`, `--cache`, `--threads`),
//! opening the config and the store, and printing an error once, as one line, with a non-zero
//! exit. Each binary in `bin/` is a thin front of one `rp-pipeline` function.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use rp_config::PipelineConfig;
use rp_store::Store;

/// Flags every stage binary takes.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// The pipeline configuration.
    #[arg(long, default_value = "pipeline.toml", env = "RP_CONFIG")]
    pub config: PathBuf,
    /// The cache folder (artifact store).
    #[arg(long, default_value = "cache", env = "RP_CACHE")]
    pub cache: PathBuf,
    /// Worker threads (overrides [run] threads; 0 = all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

impl Common {
    /// Reads the config, applying command-line overrides.
    pub fn config(&self) -> anyhow::Result<PipelineConfig> {
        let mut cfg = PipelineConfig::load(&self.config)?;
        if let Some(t) = self.threads {
            cfg.run.threads = t;
        }
        Ok(cfg)
    }

    /// [`Common::config`] for a binary that runs stages: also refuses a config that needs what
    /// this build leaves out (the ONNX runtime, the candle reference), before any work.
    pub fn stage_config(&self) -> anyhow::Result<PipelineConfig> {
        let cfg = self.config()?;
        cfg.check_build(rp_config::BuildFeatures::THIS_BUILD)
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.config.display()))?;
        Ok(cfg)
    }

    /// Opens (creating if needed) the store.
    pub fn store(&self, cfg: &PipelineConfig) -> anyhow::Result<Store> {
        Ok(Store::open(&self.cache, &cfg.store)?)
    }

    /// Opens an existing store (for inspection).
    pub fn existing_store(&self, cfg: &PipelineConfig) -> anyhow::Result<Store> {
        Ok(Store::open_existing(&self.cache, &cfg.store)?)
    }

    /// Opens an existing store for reading only (writes nothing, so it works on a full disk).
    pub fn read_only_store(&self, cfg: &PipelineConfig) -> anyhow::Result<Store> {
        Ok(Store::open_read_only(&self.cache, &cfg.store)?)
    }
}

/// Runs a binary's body: errors are printed once as `<binary>: error: <chain>` and give exit 1.
/// A closed stdout (`rp-inspect items … | head`) ends the process quietly, as for other Unix tools.
pub fn main_with(name: &str, body: impl FnOnce() -> anyhow::Result<()>) -> ExitCode {
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts; Rust's
    // runtime ignores it, which turns a closed pipe into a panic inside `print!`.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    match body() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = one_line(&e);
            eprintln!("{name}: error: {msg}");
            ExitCode::FAILURE
        }
    }
}

/// Flags of the stage binaries whose stages can be sharded.
#[derive(Args, Debug, Clone)]
pub struct ShardArgs {
    /// Compute only shard I of N (0-based: I = 0 … N-1, as Slurm's array task ids) of each
    /// stage's items, into a shard store of its own (the main store is only read); `rp-merge`
    /// brings the shards back into the main store.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<rp_store::Shard>,
    /// The shard store's folder [default: CACHE/shards/STAGES/I-of-N].
    #[arg(long, value_name = "DIR", requires = "shard")]
    pub shard_store: Option<PathBuf>,
}

impl ShardArgs {
    /// Opens the store the stages write: the main store, or with `--shard` the shard store made
    /// from it (refusing stages that cannot be sharded).
    pub fn open(
        &self,
        common: &Common,
        cfg: &PipelineConfig,
        stages: &[&str],
    ) -> anyhow::Result<(Store, Option<rp_store::Shard>)> {
        let Some(shard) = self.shard else { return Ok((common.store(cfg)?, None)) };
        if let Some(s) = stages.iter().find(|s| !rp_pipeline::shardable(s)) {
            anyhow::bail!(
                "stage {s} cannot be sharded (its items read every item of the stage before it): run it without --shard{}",
                if stages.len() > 1 { ", or choose the other stages with --only" } else { "" }
            );
        }
        let label = stages.join("+");
        let root = self.shard_store.clone().unwrap_or_else(|| {
            common.cache.join("shards").join(&label).join(format!("{}-of-{}", shard.index, shard.count))
        });
        let store = Store::open_shard(&common.cache, &root, shard, &label, &cfg.store)
            .with_context(|| format!("shard {shard} of {label}"))?;
        eprintln!("shard {shard} of {label}: shard store {}", root.display());
        Ok((store, Some(shard)))
    }
}

/// The command line of a stage binary: the common flags, sharding and the choice of stages.
#[derive(clap::Parser, Debug)]
#[command(version)]
pub struct StageCli {
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub shard: ShardArgs,
    /// Run only these of the binary's stages (repeatable), e.g. `rp-train --only trainset`.
    #[arg(long, value_name = "STAGE")]
    pub only: Vec<String>,
}

/// `main` of a stage binary: parses [`StageCli`] (with `about` as its help text), then runs
/// `stages` in order, printing each report.
pub fn stage_main(name: &'static str, about: &'static str, stages: &[&str]) -> ExitCode {
    stage_main_then(name, about, stages, |_| Ok(()))
}

/// [`stage_main`], then `after` on the store (e.g. rp-train's epoch table).
pub fn stage_main_then(
    name: &'static str,
    about: &'static str,
    stages: &[&str],
    after: impl FnOnce(&Store) -> anyhow::Result<()>,
) -> ExitCode {
    use clap::{CommandFactory, FromArgMatches};
    let matches = StageCli::command().name(name).about(about).get_matches();
    let cli = match StageCli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    main_with(name, || {
        if let Some(o) = cli.only.iter().find(|o| !stages.contains(&o.as_str())) {
            anyhow::bail!("--only {o}: {name} runs the stages {}", stages.join(", "));
        }
        let chosen: Vec<&str> =
            stages.iter().copied().filter(|s| cli.only.is_empty() || cli.only.iter().any(|o| o == s)).collect();
        let cfg = cli.common.stage_config()?;
        let (store, shard) = cli.shard.open(&cli.common, &cfg, &chosen)?;
        let mut ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        ctx.run.shard = shard;
        for &stage in &chosen {
            let report = rp_pipeline::run_stage(&ctx, stage).with_context(|| format!("stage {stage}"))?;
            rp_pipeline::report(&report);
        }
        // What follows the stages reads the whole stage (e.g. rp-train's epoch table).
        if shard.is_none() && chosen.len() == stages.len() { after(&store) } else { Ok(()) }
    })
}

/// An error and its causes on one line, `outer: inner: …`, leaving out a cause whose text the
/// message already shows (errors that print their source would otherwise repeat it).
pub fn one_line(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if c.starts_with(&msg) {
            // The cause repeats the context as its own prefix (`stage score` over
            // `stage score: item … failed`): keep the cause alone.
            msg = c;
        } else if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg.replace('\n', " ")
}

#[cfg(test)]
mod tests {
    #[test]
    fn causes_already_shown_are_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        #[derive(Debug, thiserror::Error)]
        #[error("x.toml: cannot read: {source}")]
        struct Read {
            source: std::io::Error,
        }
        let e = anyhow::Error::new(Read { source: io }).context("stage normals");
        assert_eq!(super::one_line(&e), "stage normals: x.toml: cannot read: No such file");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(super::one_line(&e), "outer: inner");
        // A cause starting with the context is not prefixed with it again.
        let e = anyhow::anyhow!("stage score: item 'q/01' failed: boom").context("stage score");
        assert_eq!(super::one_line(&e), "stage score: item 'q/01' failed: boom");
    }
}
