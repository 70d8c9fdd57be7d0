//! Generates a synth preset into a folder in the native format: `generate <preset> <dir>`.

use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map(String::as_str).unwrap_or("tiny");
    let dir = std::path::PathBuf::from(args.get(2).map(String::as_str).unwrap_or("target/synth-tiny"));
    let cfg = rp_synth::SynthConfig::preset(preset)?;
    let start = Instant::now();
    let summary = rp_dataset::generate_to_dir(&cfg, &dir)?;
    println!("{preset}: {summary:?} in {:.2} s -> {}", start.elapsed().as_secs_f64(), dir.display());
    Ok(())
}
