//! rp-import: Imports a dataset (native folder or InLoc layout) into the store, validating it whole first.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rp_pipeline::source::Source;

/// Imports a dataset into the store. The whole dataset is validated first: a damaged dataset
/// imports nothing.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
    /// Dataset folder (overrides [dataset] path).
    #[arg(long)]
    dataset: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-import", || {
        let cfg = cli.common.config()?;
        // The dataset is opened and validated whole before the store is opened, so a damaged
        // dataset fails without creating (or touching) the cache folder. Nothing is ever removed
        // afterwards: another process may be using a folder this one found missing and created
        // (two imports racing into a new folder), so a failure later leaves the store as it is —
        // consistent, with nothing of this import committed.
        // An existing cache is opened first (a newer format or an unwritable folder is the error
        // then); a missing one must at least be creatable before the dataset is read.
        let existing = if cli.common.cache.exists() {
            Some(cli.common.store(&cfg)?)
        } else {
            check_creatable(&cli.common.cache)?;
            None
        };
        // --dataset is relative to the working directory, [dataset] path to the config's folder.
        let path = cli.dataset.clone().unwrap_or_else(|| cfg.resolve(&cfg.dataset.path));
        let source: Box<dyn Source> = match cfg.dataset.format {
            rp_config::DatasetFormat::Native => Box::new(rp_dataset::NativeDataset::open(&path)?),
            rp_config::DatasetFormat::Inloc => Box::new(rp_inloc::InlocDataset::open(&path, &cfg.dataset.inloc)?),
            rp_config::DatasetFormat::Kapture => {
                Box::new(rp_kapture::KaptureDataset::open(&path, &cfg.dataset.kapture)?)
            }
        };
        for w in source.validate()? {
            eprintln!("rp-import: warning: {w}");
        }
        warn_about_missing_candidates(source.as_ref(), &path)?;
        let store = match existing {
            Some(s) => s,
            None => cli.common.store(&cfg)?,
        };
        let ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        let report = rp_pipeline::import::run_validated(&ctx, source.as_ref())?;
        rp_pipeline::report(&report);
        Ok(())
    })
}

/// Fails as opening the store would if `cache` (which does not exist) cannot be created: its
/// nearest existing ancestor must be a writable folder.
fn check_creatable(cache: &std::path::Path) -> anyhow::Result<()> {
    let mut at = cache.parent();
    while let Some(p) = at {
        let p = if p.as_os_str().is_empty() { std::path::Path::new(".") } else { p };
        if p.exists() {
            let problem = if !p.is_dir() {
                Some(std::io::Error::from(std::io::ErrorKind::NotADirectory))
            } else {
                use std::os::unix::ffi::OsStrExt;
                let c = std::ffi::CString::new(p.as_os_str().as_bytes())?;
                // SAFETY: a valid NUL-terminated path; access only reads it.
                let ok = unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } == 0;
                (!ok).then(std::io::Error::last_os_error)
            };
            return match problem {
                Some(source) => Err(rp_store::StoreError::NotWritable { path: cache.to_path_buf(), source }.into()),
                None => Ok(()),
            };
        }
        at = p.parent();
    }
    Ok(())
}

/// Queries without candidates import (a training query without any trains without it, a test
/// query without any counts as a failure of every method), but rarely on purpose: say so.
fn warn_about_missing_candidates(source: &dyn Source, path: &std::path::Path) -> anyhow::Result<()> {
    let with: std::collections::BTreeSet<String> = source.candidates().into_iter().map(|c| c.query).collect();
    let queries = source.queries()?;
    let without: Vec<&String> = queries.iter().map(|(q, _)| q).filter(|q| !with.contains(*q)).collect();
    if without.is_empty() {
        return Ok(());
    }
    let file = path.join("candidates.txt");
    let shown: Vec<&str> = without.iter().take(5).map(|s| s.as_str()).collect();
    let more = if without.len() > 5 { format!(" and {} more", without.len() - 5) } else { String::new() };
    if with.is_empty() {
        eprintln!(
            "rp-import: warning: {}: no candidates at all; {} queries have no candidates",
            file.display(),
            queries.len()
        );
    } else {
        eprintln!(
            "rp-import: warning: {}: no candidates for {} of {} queries ({}{more})",
            file.display(),
            without.len(),
            queries.len(),
            shown.join(", ")
        );
    }
    Ok(())
}
