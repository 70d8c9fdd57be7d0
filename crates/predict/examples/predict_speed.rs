//! Speed of one segmentation model on 504×378 photos (InLoc's working size): load and optimise
//! once, then time `Model::labels` (preprocess, network, resampling to 504×378, argmax) per image,
//! first one image at a time on one thread, then two images at once on two threads (tract runs an
//! image on one thread; the predict stage runs photos in parallel).
//!
//! ```sh
//! cargo run --release -p rp-predict --example predict_speed                      # segformer_mini fixture
//! cargo run --release -p rp-predict --example predict_speed -- /tmp/segformer_b0_random.onnx 512 512 5
//! ```
//! Arguments: model file (`.onnx`, or `.onnx.zst`), input width, input height, repetitions.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use rp_predict::{Model, ModelKind};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/models/segformer_mini.onnx.zst"));
    let num = |i: usize, d: usize| args.get(i).map_or(d, |s| s.parse().expect("a number"));
    let (iw, ih, reps) = (num(1, 512), num(2, 512), num(3, 5).max(1));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let bytes =
        if path.extension().is_some_and(|e| e == "zst") { zstd::decode_all(&bytes[..]).unwrap() } else { bytes };
    let cfg = common::segformer_config(path.display().to_string(), iw, ih);
    let t = Instant::now();
    let model = Model::from_bytes(&bytes, &path.display().to_string(), &cfg, ModelKind::Segmentation)
        .unwrap_or_else(|e| panic!("{e}"));
    println!("{}: loaded and optimised for {iw}x{ih} in {:.2} s", path.display(), t.elapsed().as_secs_f64());
    let photo = common::test_photo();
    let one = |_: usize| model.labels(&photo, "photo").unwrap_or_else(|e| panic!("{e}"));
    one(0); // warm-up
    let t = Instant::now();
    for i in 0..reps {
        one(i);
    }
    let single = t.elapsed().as_secs_f64() / reps as f64;
    println!("1 thread:  {:.3} s per 504x378 image ({reps} images)", single);
    let t = Instant::now();
    std::thread::scope(|s| {
        let h: Vec<_> = (0..2).map(|k| s.spawn(move || (0..reps).for_each(|i| drop(one(k * reps + i))))).collect();
        h.into_iter().for_each(|h| h.join().unwrap());
    });
    let both = t.elapsed().as_secs_f64() / (2 * reps) as f64;
    println!("2 threads: {:.3} s per 504x378 image ({} images, 2 at a time)", both, 2 * reps);
}
