//! Sharded stages and their merge, through the binaries: the tiny preset with every shardable
//! stage run as 3 shards (`--shard I/3`) and merged (`rp-merge`) gives exactly the store an
//! unsharded run writes (heads, fingerprints, blob hashes, records: `rp-inspect dump`) and the
//! same table; merging twice changes nothing; the merge refuses a shard of another config, a
//! shard with a damaged blob, a store that is not a shard store and an unfinished shard, and
//! leaves the main store as it was. (tools/slurm/ runs the same through a real Slurm.)

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::{CONFIG, Out, stage, tiny_dataset};

const N: usize = 3;

/// `(binary, extra flags, shardable)` in pipeline order after import; rp-train's three stages
/// are run one by one, as the Slurm driver does.
const STAGES: [(&str, &[&str], bool); 9] = [
    ("rp-normals", &[], true),
    ("rp-semantics", &[], true),
    ("rp-scangraph", &[], true),
    ("rp-render", &[], true),
    ("rp-score", &[], true),
    ("rp-train", &["--only", "trainset"], true),
    ("rp-train", &["--only", "train"], false),
    ("rp-train", &["--only", "trainscore"], true),
    ("rp-eval", &[], false),
];

fn config() -> &'static Path {
    Path::new(CONFIG)
}

fn dump(cache: &Path) -> String {
    let o = stage("rp-inspect", config(), cache, &["dump"]);
    o.assert_ok();
    o.stdout
}

fn import(cache: &Path) {
    stage("rp-import", config(), cache, &["--dataset", &tiny_dataset().display().to_string()]).assert_ok();
}

/// The label a stage binary's shard stores are filed under (CACHE/shards/LABEL/I-of-N).
fn label(bin: &str, extra: &[&str]) -> String {
    match extra {
        ["--only", s] => s.to_string(),
        _ => bin.trim_start_matches("rp-").to_string(),
    }
}

fn run_stage(bin: &str, extra: &[&str], cache: &Path, out: &Path) -> Out {
    let mut args: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    if bin == "rp-eval" {
        args.extend(["--out".to_string(), out.display().to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    stage(bin, config(), cache, &args)
}

struct Runs {
    plain: PathBuf,
    plain_out: PathBuf,
    sharded: PathBuf,
    sharded_out: PathBuf,
    merge_outputs: Vec<Out>,
}

/// The unsharded run and the sharded one (shard stores kept after merging), made once.
fn runs() -> &'static Runs {
    static R: OnceLock<Runs> = OnceLock::new();
    R.get_or_init(|| {
        let dir = common::process_dir("shard");
        let (plain, plain_out) = (dir.join("plain"), dir.join("plain-out"));
        import(&plain);
        for (bin, extra, _) in STAGES {
            run_stage(bin, extra, &plain, &plain_out).assert_ok();
        }
        let (sharded, sharded_out) = (dir.join("sharded"), dir.join("sharded-out"));
        import(&sharded);
        let mut merge_outputs = Vec::new();
        for (bin, extra, shardable) in STAGES {
            if !shardable {
                run_stage(bin, extra, &sharded, &sharded_out).assert_ok();
                continue;
            }
            for i in 0..N {
                let shard = format!("{i}/{N}");
                let mut args: Vec<&str> = extra.to_vec();
                args.extend(["--shard", shard.as_str()]);
                run_stage(bin, &args, &sharded, &sharded_out).assert_ok();
            }
            let m = stage("rp-merge", config(), &sharded, &["--stages", &label(bin, extra)]);
            m.assert_ok();
            merge_outputs.push(m);
        }
        Runs { plain, plain_out, sharded, sharded_out, merge_outputs }
    })
}

#[test]
fn three_shards_merged_equal_the_unsharded_run() {
    let r = runs();
    let (a, b) = (dump(&r.plain), dump(&r.sharded));
    assert!(
        a.lines().filter(|l| l.starts_with("head\trender\t")).count() > 10,
        "the tiny run renders candidates:\n{a}"
    );
    assert!(a.lines().any(|l| l.starts_with("scores\t")), "the dump holds score records");
    assert!(a.lines().any(|l| l.starts_with("head\ttrainscore\t")), "the dump holds trainscore heads");
    if a != b {
        let only_a: Vec<&str> = a.lines().filter(|l| !b.contains(l)).take(10).collect();
        let only_b: Vec<&str> = b.lines().filter(|l| !a.contains(l)).take(10).collect();
        panic!("sharded store differs from the unsharded one:\nonly unsharded: {only_a:#?}\nonly sharded: {only_b:#?}");
    }
    for f in ["table.csv", "errors.csv"] {
        let x = std::fs::read(r.plain_out.join(f)).unwrap();
        let y = std::fs::read(r.sharded_out.join(f)).unwrap();
        assert_eq!(x, y, "{f} differs between the unsharded and the sharded run");
    }
    // Every shardable stage's merge brought 3 shards, all of them.
    for m in &r.merge_outputs {
        assert!(m.stdout.contains("3 shard(s) (all)") || m.stdout.contains("nothing new"), "{}", m.stdout);
    }
    // Each shard did a share of the render items, and together all of them, once.
    let check = stage("rp-inspect", config(), &r.sharded, &["check"]);
    check.assert_ok();
}

#[test]
fn merging_again_changes_nothing() {
    let r = runs();
    let before = dump(&r.sharded);
    let runs_before = stage("rp-inspect", config(), &r.sharded, &["sql", "SELECT COUNT(*) FROM runs"]);
    let m = stage("rp-merge", config(), &r.sharded, &["--stages", "render"]);
    m.assert_ok();
    assert!(m.stdout.contains("nothing new"), "a second merge must find nothing new: {}", m.stdout);
    assert_eq!(dump(&r.sharded), before);
    let runs_after = stage("rp-inspect", config(), &r.sharded, &["sql", "SELECT COUNT(*) FROM runs"]);
    assert_eq!(runs_before.stdout, runs_after.stdout, "a merge that finds nothing new writes no run");
}

/// A fresh main store with import and the `upstream` stages done, and 2 shards of `bin` made
/// with `config_for_shards` in `dir/s0`, `dir/s1`; returns (main, shard folders).
fn make_shards(dir: &Path, bin: &str, upstream: &[&str], config_for_shards: &Path) -> (PathBuf, Vec<PathBuf>) {
    let main = dir.join("main");
    import(&main);
    for up in upstream {
        stage(up, config(), &main, &[]).assert_ok();
    }
    let mut shards = Vec::new();
    for i in 0..2 {
        let root = dir.join(format!("s{i}"));
        let shard = format!("{i}/2");
        let args = ["--shard", shard.as_str(), "--shard-store", root.to_str().unwrap()];
        stage(bin, config_for_shards, &main, &args).assert_ok();
        shards.push(root);
    }
    (main, shards)
}

fn merge(main: &Path, shards: &[PathBuf]) -> Out {
    let mut args: Vec<&str> = Vec::new();
    for s in shards {
        args.push(s.to_str().unwrap());
    }
    stage("rp-merge", config(), main, &args)
}

#[test]
fn merge_refuses_a_shard_of_another_config_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(CONFIG).unwrap();
    let edited = text.replacen("window_size = 5", "window_size = 7", 1);
    assert_ne!(edited, text);
    let other = common::write_config(dir.path(), "other.toml", &edited);
    let (main, shards) = make_shards(dir.path(), "rp-normals", &[], &other);
    let before = dump(&main);
    let m = merge(&main, &shards);
    m.assert_failed();
    assert!(m.stderr.contains("another config") && m.stderr.contains("window_size"), "{}", m.stderr);
    assert!(m.stderr.contains(shards[0].to_str().unwrap()), "the error names the shard store: {}", m.stderr);
    assert_eq!(dump(&main), before, "a refused merge leaves the main store as it was");
}

#[test]
fn merge_refuses_a_damaged_blob_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (main, shards) = make_shards(dir.path(), "rp-normals", &[], config());
    // Damage one blob the shard wrote (flip a byte in its compressed payload).
    let blobs: Vec<PathBuf> = common::list_files(&shards[0].join("blobs"))
        .into_iter()
        .filter(|(name, _)| !name.ends_with('/'))
        .map(|(name, _)| shards[0].join("blobs").join(name))
        .collect();
    assert!(!blobs.is_empty(), "the shard wrote blobs of its own");
    let victim = &blobs[0];
    let mut bytes = std::fs::read(victim).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x5a;
    std::fs::write(victim, &bytes).unwrap();
    let before = dump(&main);
    let m = merge(&main, &shards);
    m.assert_failed();
    assert!(m.stderr.contains("damaged") && m.stderr.contains(shards[0].to_str().unwrap()), "{}", m.stderr);
    assert_eq!(dump(&main), before, "a refused merge leaves the main store as it was");
    assert!(stage("rp-inspect", config(), &main, &["check"]).success());
    // Rerun the damaged shard afresh and the merge goes through.
    std::fs::remove_dir_all(&shards[0]).unwrap();
    let args = ["--shard", "0/2", "--shard-store", shards[0].to_str().unwrap()];
    stage("rp-normals", config(), &main, &args).assert_ok();
    merge(&main, &shards).assert_ok();
}

#[test]
fn merge_refuses_what_is_not_a_finished_shard_store() {
    let dir = tempfile::tempdir().unwrap();
    let (main, shards) = make_shards(dir.path(), "rp-normals", &[], config());
    // A main store is not a shard store.
    let other = dir.path().join("other");
    import(&other);
    let m = merge(&main, std::slice::from_ref(&other));
    m.assert_failed();
    assert!(m.stderr.contains("not a shard store"), "{}", m.stderr);
    // An empty folder is not a store.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let m = merge(&main, std::slice::from_ref(&empty));
    m.assert_failed();
    assert!(m.stderr.contains("not a store"), "{}", m.stderr);
    // A shard store made but never run (its job killed before its stage started).
    let idle = dir.path().join("idle");
    let args = ["--shard", "1/2", "--shard-store", idle.to_str().unwrap(), "--only", "trainset"];
    // rp-train --only trainset on a store without renders fails after the shard store is made.
    stage("rp-train", config(), &main, &args).assert_failed();
    let m = merge(&main, std::slice::from_ref(&idle));
    m.assert_failed();
    assert!(m.stderr.contains("has no run of its own"), "{}", m.stderr);
    // Unsharded stages refuse --shard.
    let o = stage("rp-train", config(), &main, &["--shard", "0/2"]);
    o.assert_failed();
    assert!(o.stderr.contains("cannot be sharded"), "{}", o.stderr);
    let o = stage("rp-normals", config(), &main, &["--shard", "2/2"]);
    o.assert_failed();
    assert!(o.stderr.contains("0 <= I < N"), "{}", o.stderr);
    // The good shards still merge.
    merge(&main, &shards).assert_ok();
}

#[test]
fn merge_refuses_a_shard_made_before_the_main_store_changed() {
    let dir = tempfile::tempdir().unwrap();
    let (main, shards) = make_shards(dir.path(), "rp-scangraph", &["rp-normals"], config());
    // The main store's normals change after the shards were made: their scan graphs were made
    // from normals the main store no longer holds.
    let text = std::fs::read_to_string(CONFIG).unwrap();
    let edited = text.replacen("window_size = 5", "window_size = 7", 1);
    assert_ne!(edited, text);
    let other = common::write_config(dir.path(), "other.toml", &edited);
    stage("rp-normals", &other, &main, &[]).assert_ok();
    let before = dump(&main);
    let m = stage("rp-merge", &other, &main, &[shards[0].to_str().unwrap(), shards[1].to_str().unwrap()]);
    m.assert_failed();
    assert!(m.stderr.contains("the main store changed after the shard was made"), "{}", m.stderr);
    assert_eq!(dump(&main), before);
    // Back to the normals the shards read: the merge goes through.
    stage("rp-normals", config(), &main, &[]).assert_ok();
    merge(&main, &shards).assert_ok();
}
