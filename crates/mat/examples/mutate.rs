//! Mutation harness for the MAT reader (stable Rust; cargo-fuzz needs nightly).
//!
//! Mutates the fixture files and files of our own writer — bit flips, byte overwrites,
//! truncations, byte insertions and deletions, and edits of the length fields of element tags —
//! and reads every mutant completely. Checks, per execution: no panic; no execution slower than
//! `--max-ms` (a watchdog aborts the process on a hang); and, for files whose every variable sits
//! in a zlib-compressed element (v7, which carries an Adler-32 checksum), that a mutant from which
//! the original's variables read by name (as the importers read them) without an error gives
//! exactly the original values. (A file cut at an element boundary or a top-level tag edited to
//! another type loses whole variables, which no checksum covers: reading them by name fails.)
//!
//! ```text
//! cargo run --release -p rp-mat --example mutate -- --execs 1000000 [--seed 1] [--max-ms 2000]
//! ```
//! Prints the count, the time and every finding; exits 1 if there was one.

use std::io::Cursor;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rp_mat::{MatReader, ReadOptions, StructArray, Value, WriteOptions, write_to};

struct Corpus {
    name: String,
    bytes: Vec<u8>,
    /// Every variable in a compressed element: a silent change of values is a finding.
    checksummed: bool,
    /// The original's values, as text.
    original: String,
    /// The original's variable names.
    names: Vec<String>,
    /// Offsets of element tags (candidates for length-field edits).
    tags: Vec<usize>,
}

/// The named variables' values as text (an error if one is missing or damaged).
fn read_text(bytes: &[u8], names: &[String]) -> Result<String, rp_mat::MatError> {
    let mut r = MatReader::new(Cursor::new(bytes), "mutant.mat")?;
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let all = r.read_many(&names, &ReadOptions::default())?;
    Ok(format!("{all:?}"))
}

fn exercise(bytes: &[u8], names: &[String]) -> Result<String, rp_mat::MatError> {
    // Every entry point must not panic.
    let mut r = MatReader::new(Cursor::new(bytes), "mutant.mat")?;
    let _ = r.read_all(&ReadOptions::default());
    if let Ok(vars) = r.variables() {
        for v in vars {
            let _ = r.read_with(&v.name, &ReadOptions { doubles_as_f32: true });
        }
    }
    read_text(bytes, names)
}

/// Offsets of plausible element tags: every 8-aligned position after the header whose type word
/// is a known MAT data type, plus the first tag inside each compressed element is unreachable
/// (compressed), so only file-level tags are found for v7.
fn tag_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut at = 128;
    while at + 8 <= bytes.len() {
        let ty = u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
        let ty_be = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
        if (1..=18).contains(&ty) || (1..=18).contains(&ty_be) || (ty & 0xffff) != 0 && ty >> 16 <= 4 {
            out.push(at);
        }
        at += 4;
    }
    out
}

fn corpus() -> Vec<Corpus> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mat"))
        .map(|p| (p.file_name().unwrap().to_string_lossy().to_string(), std::fs::read(&p).unwrap()))
        .collect();
    files.sort();
    let s = StructArray::row(
        &["queryname", "topNname", "P"],
        (0..3)
            .map(|i| {
                vec![
                    Value::string(&format!("q{i}.jpg")),
                    Value::cell_row(vec![Value::string("a.jpg"), Value::string("b.jpg")]),
                    Value::cell_row(vec![
                        Value::numeric(vec![3, 4], (0..12).map(|k| k as f64 * 0.5).collect::<Vec<_>>()).unwrap(),
                    ]),
                ]
            })
            .collect(),
    )
    .unwrap();
    let v = Value::cell_row(vec![
        Value::string("abc"),
        Value::column(vec![1.0f64, f64::NAN, 3.0]),
        Value::numeric(vec![2, 2, 2], vec![1u8, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
    ]);
    for compress in [false, true] {
        for endian in [rp_mat::Endian::Little, rp_mat::Endian::Big] {
            let opts = WriteOptions { compress, endian, ..WriteOptions::default() };
            let bytes = write_to(Vec::new(), "w", &[("A", &v), ("ImgList", &Value::Struct(s.clone()))], &opts).unwrap();
            files.push((format!("writer compress={compress} {endian:?}"), bytes));
        }
    }
    let mut out = Vec::new();
    for (name, bytes) in files {
        let names: Vec<String> = MatReader::new(Cursor::new(&bytes), "x")
            .and_then(|mut r| r.variables())
            .map(|v| v.into_iter().map(|i| i.name).collect())
            .unwrap_or_default();
        let Ok(original) = read_text(&bytes, &names).and_then(|t| {
            MatReader::new(Cursor::new(&bytes), "x")?.read_all(&ReadOptions::default())?;
            Ok(t)
        }) else {
            // Fixtures of unsupported kinds (v7.3, complex, sparse) are mutated for panics only.
            out.push(Corpus {
                tags: tag_offsets(&bytes),
                name,
                bytes,
                checksummed: false,
                original: String::new(),
                names,
            });
            continue;
        };
        let checksummed = {
            let mut r = MatReader::new(Cursor::new(&bytes), "x").unwrap();
            let vars = r.variables().unwrap();
            !vars.is_empty() && vars.iter().all(|v| v.compressed)
        };
        out.push(Corpus { tags: tag_offsets(&bytes), name, bytes, checksummed, original, names });
    }
    out
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    BitFlip,
    ByteSet,
    Truncate,
    Insert,
    Delete,
    LengthEdit,
}

const KINDS: [Kind; 6] = [Kind::BitFlip, Kind::ByteSet, Kind::Truncate, Kind::Insert, Kind::Delete, Kind::LengthEdit];

fn mutate(c: &Corpus, rng: &mut ChaCha8Rng) -> (Kind, String, Vec<u8>) {
    let mut b = c.bytes.clone();
    let n = b.len();
    let kind = KINDS[rng.random_range(0..KINDS.len())];
    // Half of the mutations land in the last 64 bytes or the first 256 after the header, where
    // the stream ends and the tags are.
    let pos = |rng: &mut ChaCha8Rng| -> usize {
        match rng.random_range(0..4) {
            0 => n.saturating_sub(1 + rng.random_range(0..64.min(n))),
            1 => (128 + rng.random_range(0..256)).min(n - 1),
            _ => rng.random_range(0..n),
        }
    };
    let what = match kind {
        Kind::BitFlip => {
            let k = rng.random_range(1..=3);
            let mut at = Vec::new();
            for _ in 0..k {
                let p = pos(rng);
                let bit = rng.random_range(0..8);
                b[p] ^= 1 << bit;
                at.push(format!("{p}.{bit}"));
            }
            format!("flip {}", at.join(","))
        }
        Kind::ByteSet => {
            let p = pos(rng);
            let v = [0u8, 0xff, 0x7f, 0x80, rng.random()][rng.random_range(0..5)];
            b[p] = v;
            format!("set {p}={v:#04x}")
        }
        Kind::Truncate => {
            let l = rng.random_range(0..n);
            b.truncate(l);
            format!("truncate to {l}")
        }
        Kind::Insert => {
            let p = pos(rng);
            let k = rng.random_range(1..=8);
            for _ in 0..k {
                b.insert(p, rng.random());
            }
            format!("insert {k} at {p}")
        }
        Kind::Delete => {
            let p = pos(rng);
            let k = rng.random_range(1..=8).min(n - p);
            b.drain(p..p + k);
            format!("delete {k} at {p}")
        }
        Kind::LengthEdit => {
            if c.tags.is_empty() {
                b[pos(rng)] ^= 1;
                "flip (no tags)".to_string()
            } else {
                let t = c.tags[rng.random_range(0..c.tags.len())];
                let le = c.bytes.get(126..128) == Some(b"IM".as_slice());
                let at = t + 4;
                if at + 4 <= n {
                    let old = if le {
                        u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
                    } else {
                        u32::from_be_bytes(b[at..at + 4].try_into().unwrap())
                    };
                    let new = match rng.random_range(0..6) {
                        0 => old.wrapping_add(1),
                        1 => old.wrapping_sub(1),
                        2 => old.wrapping_add(8),
                        3 => old.wrapping_sub(8),
                        4 => old.wrapping_mul(2),
                        _ => rng.random(),
                    };
                    let bytes = if le { new.to_le_bytes() } else { new.to_be_bytes() };
                    b[at..at + 4].copy_from_slice(&bytes);
                    format!("length at {at}: {old} -> {new}")
                } else {
                    "length (none)".to_string()
                }
            }
        }
    };
    (kind, what, b)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |flag: &str, default: u64| -> u64 {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let execs = arg("--execs", 1_000_000);
    let seed = arg("--seed", 1);
    let max_ms = arg("--max-ms", 2000);
    let corpus = corpus();
    let checksummed = corpus.iter().filter(|c| c.checksummed).count();
    eprintln!("corpus: {} files ({} with every variable compressed)", corpus.len(), checksummed);

    // Watchdog: a single execution running longer than max_ms is a hang.
    let started_exec = Arc::new(AtomicU64::new(0));
    let current = Arc::new(Mutex::new(String::new()));
    let t0 = Instant::now();
    {
        let started_exec = started_exec.clone();
        let current = current.clone();
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(Duration::from_millis(200));
                let s = started_exec.load(Ordering::Relaxed);
                let now = t0.elapsed().as_millis() as u64;
                if s != 0 && now.saturating_sub(s) > max_ms {
                    eprintln!("HANG: an execution ran over {max_ms} ms: {}", current.lock().unwrap());
                    std::process::exit(2);
                }
            }
        });
    }
    std::panic::set_hook(Box::new(|_| {}));

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut findings: Vec<String> = Vec::new();
    let mut errors = 0u64;
    let mut same = 0u64;
    let mut changed_unchecked = 0u64;
    let mut slowest = Duration::ZERO;
    let mut per_kind = [0u64; KINDS.len()];
    for i in 0..execs {
        let c = &corpus[(i as usize) % corpus.len()];
        let (kind, what, bytes) = mutate(c, &mut rng);
        per_kind[kind as usize] += 1;
        if i % 4096 == 0 {
            *current.lock().unwrap() = format!("{}: {what}", c.name);
        }
        let t = Instant::now();
        started_exec.store(t0.elapsed().as_millis().max(1) as u64, Ordering::Relaxed);
        let got = std::panic::catch_unwind(|| exercise(&bytes, &c.names));
        started_exec.store(0, Ordering::Relaxed);
        slowest = slowest.max(t.elapsed());
        match got {
            Err(_) => findings.push(format!("PANIC {}: {what}", c.name)),
            Ok(Err(_)) => errors += 1,
            Ok(Ok(text)) => {
                if c.original.is_empty() || text == c.original {
                    same += 1;
                } else if c.checksummed {
                    findings.push(format!("SILENT CHANGE {}: {what}", c.name));
                } else {
                    changed_unchecked += 1;
                }
            }
        }
        if findings.len() > 50 {
            break;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "executions: {execs} in {secs:.1} s ({:.0}/s); errors {errors}, same values {same}, changed values in files without a checksum {changed_unchecked}; slowest execution {:.1} ms",
        execs as f64 / secs,
        slowest.as_secs_f64() * 1000.0
    );
    println!(
        "by mutation: {}",
        KINDS.iter().zip(per_kind).map(|(k, n)| format!("{k:?} {n}")).collect::<Vec<_>>().join(", ")
    );
    println!("findings: {}", findings.len());
    for f in &findings {
        println!("  {f}");
    }
    if !findings.is_empty() {
        std::process::exit(1);
    }
}
