//! Times the building and one panoramic scan of a preset: `time_scan <preset> [scan index]`.

use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let cfg = rp_synth::SynthConfig::preset(args.get(1).map(String::as_str).unwrap_or("tiny"))?;
    let index: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let t = Instant::now();
    let building = rp_synth::building::build(&cfg);
    let prims: usize = building.floors.iter().map(|f| f.scan_scene.prims.len()).sum();
    println!(
        "building: {} scans, {prims} scan-time primitives, {:.3} s",
        building.scans.len(),
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let scan = rp_synth::render_one_scan(&cfg, &building, index);
    println!(
        "scan {}: {}x{} = {} points ({} valid) in {:.3} s",
        scan.name,
        scan.xyz.height,
        scan.xyz.width,
        scan.xyz.pixels(),
        scan.valid_points(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
