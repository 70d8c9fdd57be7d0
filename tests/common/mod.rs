//! Helpers shared by the integration tests: running the stage binaries the way a user does (from
//! the package folder, with the package's `pipeline.toml`), capturing exit codes and output,
//! parsing the stage summaries, the tiny dataset generated once per test process, and a small
//! PNG structure check.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

/// The package folder: every binary runs from here (the config names files relative to it).
pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// The package's pipeline configuration.
pub const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/pipeline.toml");

/// Path of one of the package's binaries.
pub fn exe(name: &str) -> &'static str {
    match name {
        "rp-synth" => env!("CARGO_BIN_EXE_rp-synth"),
        "rp-import" => env!("CARGO_BIN_EXE_rp-import"),
        "rp-predict" => env!("CARGO_BIN_EXE_rp-predict"),
        "rp-normals" => env!("CARGO_BIN_EXE_rp-normals"),
        "rp-semantics" => env!("CARGO_BIN_EXE_rp-semantics"),
        "rp-scangraph" => env!("CARGO_BIN_EXE_rp-scangraph"),
        "rp-render" => env!("CARGO_BIN_EXE_rp-render"),
        "rp-score" => env!("CARGO_BIN_EXE_rp-score"),
        "rp-train" => env!("CARGO_BIN_EXE_rp-train"),
        "rp-merge" => env!("CARGO_BIN_EXE_rp-merge"),
        "rp-eval" => env!("CARGO_BIN_EXE_rp-eval"),
        "rp-inspect" => env!("CARGO_BIN_EXE_rp-inspect"),
        "rp-selftest" => env!("CARGO_BIN_EXE_rp-selftest"),
        other => panic!("no binary {other}"),
    }
}

/// A binary's command, run from the package folder, without the variables that would override
/// the flags the tests pass.
pub fn command(bin: &str) -> Command {
    let mut c = Command::new(exe(bin));
    c.current_dir(ROOT).env_remove("RP_CONFIG").env_remove("RP_CACHE").env_remove("RAYON_NUM_THREADS");
    c
}

/// What a finished binary did.
#[derive(Debug, Clone)]
pub struct Out {
    pub what: String,
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

impl Out {
    pub fn success(&self) -> bool {
        self.code == Some(0)
    }

    /// Panics (showing the output) unless the binary exited 0.
    pub fn assert_ok(&self) -> &Self {
        assert!(
            self.success(),
            "{} failed ({:?}):\nstdout:\n{}\nstderr:\n{}",
            self.what,
            self.code,
            self.stdout,
            self.stderr
        );
        self
    }

    /// Panics unless the binary failed with a non-zero exit code.
    pub fn assert_failed(&self) -> &Self {
        assert!(
            self.code.is_some_and(|c| c != 0),
            "{} should have failed but exited {:?}:\nstdout:\n{}\nstderr:\n{}",
            self.what,
            self.code,
            self.stdout,
            self.stderr
        );
        self
    }
}

/// Runs a binary to completion with these arguments.
pub fn run<S: AsRef<std::ffi::OsStr>>(bin: &str, args: &[S]) -> Out {
    let mut c = command(bin);
    c.args(args).stdin(Stdio::null());
    let what = format!(
        "{bin} {}",
        args.iter().map(|a| a.as_ref().to_string_lossy().to_string()).collect::<Vec<_>>().join(" ")
    );
    let o = c.output().unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
    Out {
        what,
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).to_string(),
        stderr: String::from_utf8_lossy(&o.stderr).to_string(),
    }
}

/// Runs a stage binary with `--config <config> --cache <cache>` and extra arguments.
pub fn stage(bin: &str, config: &Path, cache: &Path, extra: &[&str]) -> Out {
    let mut args: Vec<String> =
        vec!["--config".into(), config.display().to_string(), "--cache".into(), cache.display().to_string()];
    args.extend(extra.iter().map(|s| s.to_string()));
    run(bin, &args)
}

/// Every stage from import to eval on `dataset`, as `make demo` runs them (each must succeed), then
/// the score rows as `rp-inspect sql` prints them.
pub fn pipeline_scores(config: &Path, cache: &Path, dataset: &Path, out: &Path) -> String {
    stage("rp-import", config, cache, &["--dataset", &dataset.display().to_string()]).assert_ok();
    for s in ["rp-normals", "rp-semantics", "rp-scangraph", "rp-render", "rp-score"] {
        stage(s, config, cache, &[]).assert_ok();
    }
    stage("rp-eval", config, cache, &["--out", &out.display().to_string()]).assert_ok();
    let q = "SELECT query, rank, method, mode, value, valid_fraction FROM current_scores ORDER BY 1, 2, 3, 4";
    let o = stage("rp-inspect", config, cache, &["sql", q]);
    o.assert_ok();
    o.stdout
}

/// The summary line a stage prints: "<stage>: N items, C computed, K cached, S skipped in T s [...]".
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    pub items: usize,
    pub computed: usize,
    pub cached: usize,
    pub skipped: usize,
    /// The bracketed reasons, empty when there are none.
    pub reasons: String,
}

/// Finds and parses the summary line of `stage_name` in a binary's stderr.
pub fn summary(stderr: &str, stage_name: &str) -> Summary {
    let prefix = format!("{stage_name}: ");
    let line = stderr
        .lines()
        .find(|l| l.starts_with(&prefix) && l.contains(" computed, "))
        .unwrap_or_else(|| panic!("no summary line of stage {stage_name} in stderr:\n{stderr}"));
    let rest = &line[prefix.len()..];
    let num = |label: &str| -> usize {
        let pos = rest.find(label).unwrap_or_else(|| panic!("no '{label}' in summary '{line}'"));
        let before = rest[..pos].trim_end();
        let start = before.rfind(|c: char| !c.is_ascii_digit()).map_or(0, |i| i + 1);
        before[start..].parse().unwrap_or_else(|_| panic!("bad number before '{label}' in '{line}'"))
    };
    let reasons = match (rest.find(" ["), rest.rfind(']')) {
        (Some(a), Some(b)) if b > a => rest[a + 2..b].to_string(),
        _ => String::new(),
    };
    Summary {
        items: num(" items,"),
        computed: num(" computed,"),
        cached: num(" cached,"),
        skipped: num(" skipped in"),
        reasons,
    }
}

/// A folder below the target's temporary folder that lives as long as this test process and is
/// removed by a later test process once this one is gone (statics are never dropped, so a
/// `TempDir` in a `OnceLock` would leak).
pub fn process_dir(prefix: &str) -> PathBuf {
    let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("rp-it");
    std::fs::create_dir_all(&base).expect("create target tmp folder");
    if let Ok(entries) = std::fs::read_dir(&base) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            let Some(pid) = name.rsplit('-').next().and_then(|p| p.parse::<u32>().ok()) else { continue };
            if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let dir = base.join(format!("{prefix}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create process folder");
    dir
}

/// The tiny dataset, generated once per test process with `rp-synth --preset tiny`.
pub fn tiny_dataset() -> &'static Path {
    static DS: OnceLock<PathBuf> = OnceLock::new();
    DS.get_or_init(|| {
        let dir = process_dir("tiny").join("ds");
        let out = run("rp-synth", &["--config", CONFIG, "--preset", "tiny", "--out", &dir.display().to_string()]);
        out.assert_ok();
        assert!(dir.join("dataset.json").is_file(), "rp-synth wrote no dataset.json: {}", out.stderr);
        dir
    })
}

/// Copies a folder tree (files and folders only).
pub fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap_or_else(|e| panic!("{}: {e}", dst.display()));
    for e in std::fs::read_dir(src).unwrap_or_else(|e| panic!("{}: {e}", src.display())) {
        let e = e.unwrap();
        let to = dst.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to)
                .unwrap_or_else(|err| panic!("{} -> {}: {err}", e.path().display(), to.display()));
        }
    }
}

/// Every file below `dir`, relative, sorted, with its length.
pub fn list_files(dir: &Path) -> Vec<(String, u64)> {
    fn walk(base: &Path, dir: &Path, out: &mut Vec<(String, u64)>) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.push((format!("{}/", p.strip_prefix(base).unwrap().display()), 0));
                walk(base, &p, out);
            } else {
                let len = e.metadata().map(|m| m.len()).unwrap_or(0);
                out.push((p.strip_prefix(base).unwrap().display().to_string(), len));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// Checks a PNG's structure (signature, chunk lengths and CRCs, IHDR first, IDAT present, IEND
/// last) and returns its width, height and colour type.
pub fn png_info(path: &Path) -> (u32, u32, u8) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(b.len() > 8 && b[..8] == *b"\x89PNG\r\n\x1a\n", "{}: not a PNG (signature)", path.display());
    let mut off = 8;
    let mut chunks = Vec::new();
    let mut ihdr = None;
    while off < b.len() {
        assert!(off + 12 <= b.len(), "{}: truncated chunk at {off}", path.display());
        let len = u32::from_be_bytes(b[off..off + 4].try_into().unwrap()) as usize;
        assert!(off + 12 + len <= b.len(), "{}: chunk at {off} runs past the end", path.display());
        let kind = String::from_utf8_lossy(&b[off + 4..off + 8]).to_string();
        let crc = u32::from_be_bytes(b[off + 8 + len..off + 12 + len].try_into().unwrap());
        assert_eq!(crc32(&b[off + 4..off + 8 + len]), crc, "{}: bad CRC of chunk {kind}", path.display());
        if kind == "IHDR" {
            let d = &b[off + 8..off + 8 + len];
            ihdr = Some((
                u32::from_be_bytes(d[0..4].try_into().unwrap()),
                u32::from_be_bytes(d[4..8].try_into().unwrap()),
                d[9],
            ));
        }
        chunks.push(kind);
        off += 12 + len;
    }
    assert_eq!(chunks.first().map(String::as_str), Some("IHDR"), "{}: first chunk", path.display());
    assert_eq!(chunks.last().map(String::as_str), Some("IEND"), "{}: last chunk", path.display());
    assert!(chunks.iter().any(|c| c == "IDAT"), "{}: no image data", path.display());
    let (w, h, colour) = ihdr.unwrap();
    assert!(w > 0 && h > 0, "{}: empty image", path.display());
    (w, h, colour)
}

/// The `[w, h]` of a query from a native dataset's manifest.
pub fn query_size(dataset: &Path, query: &str) -> (u32, u32) {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dataset.join("dataset.json")).unwrap()).unwrap();
    let q = m["queries"].as_array().unwrap().iter().find(|q| q["name"] == query).expect("query in manifest");
    (q["intrinsics"]["width"].as_u64().unwrap() as u32, q["intrinsics"]["height"].as_u64().unwrap() as u32)
}

/// Writes a config file `name` into `dir` with the package's `data` folder linked beside it: the
/// config's relative paths (resolved against its own folder, issue 13 item 5) then name the same
/// files with the same text, so the fingerprints equal those of the package's `pipeline.toml`.
pub fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let data = dir.join("data");
    if !data.exists() {
        std::os::unix::fs::symlink(Path::new(ROOT).join("data"), &data)
            .unwrap_or_else(|e| panic!("{}: {e}", data.display()));
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    path
}
