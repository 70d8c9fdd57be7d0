//! rp-selftest: Exercises a cache folder with a synthetic stage writing many artifacts (crash and concurrency tests use it).

use std::process::ExitCode;

use clap::Parser;
use rp_runner::{Outcome, Output, RunOptions, StageSpec, WorkItem};
use rp_store::records::ScoreRow;
use rp_store::{Array, Store, StoreOptions};

/// Runs a synthetic stage that writes `--items` items of `--floats` pseudo-random floats each
/// (deterministic in `--seed` and the item index) plus one record per item, through the same
/// runner and store as every real stage. Used to check a cache folder, and by the crash-safety
/// and concurrency tests.
#[derive(Parser)]
#[command(version)]
struct Cli {
    /// The cache folder.
    #[arg(long, default_value = "cache", env = "RP_CACHE")]
    cache: std::path::PathBuf,
    /// Stage name to write under.
    #[arg(long, default_value = "selftest")]
    stage: String,
    #[arg(long, default_value_t = 200)]
    items: usize,
    #[arg(long, default_value_t = 20_000)]
    floats: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

fn values(seed: u64, i: usize, n: usize) -> Vec<f32> {
    // SplitMix64: deterministic, no dependency on an RNG crate's stream.
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (i as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (0..n)
        .map(|_| {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        })
        .collect()
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    rightplace::main_with("rp-selftest", || {
        let store = Store::open(&cli.cache, &StoreOptions::default())?;
        let spec = StageSpec::new(&cli.stage, 1, &serde_json::json!({ "floats": cli.floats, "seed": cli.seed }))?;
        let items: Vec<WorkItem<usize>> = (0..cli.items).map(|i| WorkItem::new(format!("item{i:05}"), i)).collect();
        let report = rp_runner::run(
            &store,
            &spec,
            &items,
            &RunOptions { threads: Some(cli.threads), progress: false, shard: None },
            |&i, _| {
                let v = values(cli.seed, i, cli.floats);
                let sum: f64 = v.iter().map(|&x| x as f64).sum();
                let row = ScoreRow {
                    query: format!("item{i:05}"),
                    rank: i as i64,
                    db_image: "selftest".into(),
                    method: "sum".into(),
                    mode: "single".into(),
                    value: Some(sum),
                    valid_fraction: 1.0,
                };
                Ok(Outcome::Done(
                    Output::new().array("values", &Array::new(vec![v.len()], v).expect("1-d")).record(row),
                ))
            },
        )?;
        eprintln!("{}", report.summary());
        Ok(())
    })
}
