//! rp-eval: Evaluates every method's top-1 pose against ground truth: Table 1, Figure 3, submission file.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Evaluates every method's top-1 pose against the reference poses and writes the paper's
/// Table 1 (txt, md, csv), the Figure 3 curves (PNG), per-query errors and the benchmark
/// submission file into `--out`, then prints the table.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    common: rightplace::Common,
    /// Folder for the table, curves, errors and submission files.
    #[arg(long, default_value = "out")]
    out: PathBuf,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-eval", || {
        let cfg = cli.common.config()?;
        let store = cli.common.store(&cfg)?;
        let ctx = rp_pipeline::Ctx::new(&store, &cfg, cli.common.config.clone());
        let report = rp_pipeline::eval::run(&ctx)?;
        rp_pipeline::report(&report);
        let table = rp_pipeline::eval::write_outputs(&ctx, &cli.out)?;
        println!("{table}");
        for w in rp_pipeline::eval::warnings(&store)? {
            eprintln!("rp-eval: warning: {w}");
        }
        eprintln!("wrote {}", rp_pipeline::eval::FILES.map(|f| cli.out.join(f).display().to_string()).join(", "));
        Ok(())
    })
}
