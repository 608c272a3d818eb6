//! `taxposed train` end to end on the tiny configuration: outputs, bit-exact resume (also after
//! a kill at an arbitrary moment), and bad input.

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

/// The binary under test: `CARGO_BIN_EXE_taxposed`, or `TAXPOSED_BIN` where set (for a copy of
/// the binary when several checkouts share one target directory).
fn bin() -> String {
    std::env::var("TAXPOSED_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_taxposed").to_string())
}

fn train(out: &Path, extra: &[&str]) -> Output {
    train_config("tiny", out, extra)
}

fn train_config(config: &str, out: &Path, extra: &[&str]) -> Output {
    let mut cmd = Command::new(bin());
    cmd.args([
        "train",
        "--config",
        config,
        "--batch",
        "2",
        "--log-every",
        "2",
        "--quiet",
    ])
    .arg("--out")
    .arg(out)
    .args(extra);
    if !extra.contains(&"--snapshot-every") {
        cmd.args(["--snapshot-every", "0"]);
    }
    cmd.output().expect("run taxposed")
}

/// The tensor data of a burnpack file (`.bpk`: 4-byte magic, u16 version, u32 little-endian
/// metadata length, metadata, data). The metadata holds each parameter's random `ParamId`,
/// which differs between processes; the data must be bit-identical.
fn tensor_bytes(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap();
    let meta = u32::from_le_bytes(bytes[6..10].try_into().unwrap()) as usize;
    bytes[10 + meta..].to_vec()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The losses of each log line (timings differ between runs, losses must not).
fn logged_losses(dir: &Path) -> Vec<(u64, String)> {
    let text = std::fs::read_to_string(dir.join("train.jsonl")).unwrap();
    text.lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (v["step"].as_u64().unwrap(), v["losses"].to_string())
        })
        .collect()
}

#[test]
fn train_writes_weights_log_summary_and_recording() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let rrd = tmp.path().join("train.rrd");
    let o = train(
        &out,
        &[
            "--steps",
            "4",
            "--snapshot-every",
            "2",
            "--save",
            rrd.to_str().unwrap(),
        ],
    );
    ok(&o);
    for f in [
        "taxposed.bpk",
        "taxposed.json",
        "train.jsonl",
        "train_summary.json",
        "prior_snapshots.jsonl",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(rrd.is_file() && !tmp.path().join("train.rrd.partial").exists());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("train_summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["steps_done"], 4);
    assert_eq!(summary["data_wait"]["batches"], 4);
    assert_eq!(
        logged_losses(&out)
            .iter()
            .map(|(s, _)| *s)
            .collect::<Vec<_>>(),
        vec![1, 3]
    );
    // The weights load for inference (config beside them).
    let config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("taxposed.json")).unwrap()).unwrap();
    assert_eq!(config["name"], "tiny");
}

#[test]
fn resume_continues_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let straight = tmp.path().join("straight");
    let split = tmp.path().join("split");
    ok(&train(
        &straight,
        &["--steps", "8", "--stage1-steps", "3", "--seed", "5"],
    ));
    ok(&train(
        &split,
        &["--steps", "4", "--stage1-steps", "3", "--seed", "5"],
    ));
    let o = train(&split, &["--resume", "--steps", "8", "--seed", "5"]);
    ok(&o);
    assert_eq!(logged_losses(&straight), logged_losses(&split));
    let a = tensor_bytes(&straight.join("taxposed.bpk"));
    let b = tensor_bytes(&split.join("taxposed.bpk"));
    assert!(a == b, "weights differ after resume");
}

/// Trains `config` with `args(total)` in one run and with `args(split_at)` then `--resume` +
/// `args(total)` in two, in `dir`; asserts the two logged the same losses (some) and wrote the
/// same weights. Returns the one-run directory.
fn assert_resumes_bit_for_bit<const N: usize>(
    config: &str,
    dir: &Path,
    args: impl Fn(&'static str) -> [&'static str; N],
    split_at: &'static str,
    total: &'static str,
) -> std::path::PathBuf {
    let straight = dir.join("straight");
    let split = dir.join("split");
    ok(&train_config(config, &straight, &args(total)));
    ok(&train_config(config, &split, &args(split_at)));
    let mut resume = vec!["--resume"];
    resume.extend(args(total));
    ok(&train_config(config, &split, &resume));
    assert_eq!(logged_losses(&straight), logged_losses(&split));
    assert!(!logged_losses(&straight).is_empty());
    let a = tensor_bytes(&straight.join("taxposed.bpk"));
    let b = tensor_bytes(&split.join("taxposed.bpk"));
    assert!(a == b, "weights differ after resume");
    straight
}

/// The same with Vector Neurons (`tiny-equi`), whose edge convolutions run the fused kernel
/// with its hand-written backward.
#[test]
fn resume_continues_bit_for_bit_with_vector_neurons() {
    let tmp = tempfile::tempdir().unwrap();
    let args = |steps: &'static str| ["--steps", steps, "--stage1-steps", "3", "--seed", "5"];
    assert_resumes_bit_for_bit("tiny-equi", tmp.path(), args, "4", "8");
}

/// A data-parallel run (each batch in two shards on two threads) resumes bit for bit, records
/// its shard count, and more shards than examples is one line and no run.
#[test]
fn a_two_shard_run_resumes_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let args = |steps: &'static str| {
        [
            "--steps",
            steps,
            "--stage1-steps",
            "3",
            "--seed",
            "5",
            "--shards",
            "2",
        ]
    };
    let straight = assert_resumes_bit_for_bit("tiny-equi", tmp.path(), args, "4", "8");
    let summary = std::fs::read_to_string(straight.join("train_summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(summary["train_config"]["shards"], 2, "{summary}");

    let bad = tmp.path().join("bad");
    let o = train(&bad, &["--steps", "2", "--shards", "3"]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("shards must be between 1 and the batch size") && err.lines().count() == 1,
        "{err}"
    );
    assert!(
        !bad.exists(),
        "a rejected run leaves no --out directory behind"
    );
}

/// A mixed-rack run (batches of 1 or 3 racks, anchors of different sizes) trains, records its
/// mix, resumes bit for bit; a count the sim cannot build is one line and no run.
#[test]
fn a_rack_mix_run_resumes_bit_for_bit_and_a_bad_count_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let args = |steps: &'static str| {
        [
            "--steps",
            steps,
            "--stage1-steps",
            "2",
            "--seed",
            "6",
            "--rack-mix",
            "1,3",
        ]
    };
    let straight = assert_resumes_bit_for_bit("tiny", tmp.path(), args, "4", "6");
    let summary = std::fs::read_to_string(straight.join("train_summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(
        summary["train_config"]["rack_mix"],
        serde_json::json!([1, 3]),
        "{summary}"
    );

    let bad = tmp.path().join("bad");
    let o = train(&bad, &["--steps", "2", "--rack-mix", "2,9"]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("every rack count of the mix must be between 1 and 8")
            && err.lines().count() == 1,
        "{err}"
    );
    assert!(
        !bad.exists(),
        "a rejected run leaves no --out directory behind"
    );
}

#[test]
fn a_run_killed_at_any_moment_resumes_to_the_same_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let straight = tmp.path().join("straight");
    let killed = tmp.path().join("killed");
    let args = [
        "--steps",
        "40",
        "--stage1-steps",
        "20",
        "--seed",
        "9",
        "--checkpoint-every-s",
        "0.001",
    ];
    ok(&train(&straight, &args));
    let mut child = Command::new(bin())
        .args([
            "train",
            "--config",
            "tiny",
            "--batch",
            "2",
            "--log-every",
            "2",
            "--snapshot-every",
            "0",
            "--quiet",
        ])
        .arg("--out")
        .arg(&killed)
        .args(args)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let _ = child.kill();
    let _ = child.wait();
    let o = train(&killed, &[&["--resume"][..], &args[..]].concat());
    ok(&o);
    let a = tensor_bytes(&straight.join("taxposed.bpk"));
    let b = tensor_bytes(&killed.join("taxposed.bpk"));
    assert!(a == b, "weights differ after kill + resume: {}", stderr(&o));
    assert_eq!(logged_losses(&straight), logged_losses(&killed));
}

#[test]
fn refuses_to_overwrite_a_run_and_checks_the_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    ok(&train(&out, &["--steps", "2"]));
    let o = train(&out, &["--steps", "2"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    let o = train(&out, &["--resume", "--steps", "3", "--seed", "7"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--seed 0"), "{}", stderr(&o));
}

#[test]
fn bad_config_and_corrupt_checkpoint_are_one_clear_line() {
    let tmp = tempfile::tempdir().unwrap();
    let o = Command::new(bin())
        .args(["train", "--config", "huge", "--out"])
        .arg(tmp.path().join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("unknown preset") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");

    let out = tmp.path().join("run");
    ok(&train(&out, &["--steps", "2"]));
    std::fs::write(out.join("checkpoints/latest.json"), "garbage").unwrap();
    let o = train(&out, &["--resume", "--steps", "3"]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("latest.json") && err.lines().count() == 1,
        "{err}"
    );
}

#[test]
fn trains_from_episode_files_and_rejects_an_empty_data_dir() {
    let tmp = tempfile::tempdir().unwrap();
    let recordings = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings");
    let out = tmp.path().join("run");
    let data = recordings.to_str().unwrap();
    ok(&train(
        &out,
        &["--steps", "2", "--data", data, "--data-share", "1.0"],
    ));
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let o = train(
        &tmp.path().join("run2"),
        &["--steps", "2", "--data", empty.to_str().unwrap()],
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("no .mcap or .npz") && err.lines().count() == 1,
        "{err}"
    );
}

/// The losses of the first log line (steps 0 and 1 with `--log-every 2`).
fn first_losses(dir: &Path) -> String {
    logged_losses(dir)
        .into_iter()
        .next()
        .unwrap_or_else(|| panic!("no log line in {}", dir.display()))
        .1
}

#[test]
fn init_starts_from_given_weights_and_rejects_other_configs_or_missing_files() {
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path().join("base");
    ok(&train(&base, &["--steps", "3", "--lr", "1e-2"]));
    let weights = base.join("taxposed.bpk");
    let weights_arg = weights.to_str().unwrap();

    // Same seed, so the same batches and Gumbel noise: only the starting weights differ.
    let tuned = tmp.path().join("tuned");
    ok(&train(&tuned, &["--steps", "2", "--init", weights_arg]));
    assert_ne!(first_losses(&tuned), first_losses(&base));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tuned.join("train_summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["train_config"]["init_weights"], weights_arg);
    // Resuming a fine-tune keeps its schedule and its record of the init.
    let lines_before = logged_losses(&tuned).len();
    ok(&train(&tuned, &["--resume", "--steps", "4"]));
    assert!(logged_losses(&tuned).len() > lines_before);
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tuned.join("checkpoints/step-000000004/manifest.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["train_config"]["init_weights"], weights_arg);

    // Weights of another configuration: one line naming the file, nothing written.
    let other = tmp.path().join("other");
    let o = Command::new(bin())
        .args([
            "train",
            "--config",
            "tiny-taxpose",
            "--steps",
            "1",
            "--quiet",
            "--out",
        ])
        .arg(&other)
        .args(["--init", weights_arg])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("taxposed.bpk") && err.contains("differs") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!other.join("taxposed.bpk").exists());

    // A missing file: one line naming it.
    let o = train(
        &tmp.path().join("missing"),
        &["--steps", "1", "--init", "/nonexistent/w.bpk"],
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("/nonexistent/w") && err.lines().count() == 1 && !err.contains("panicked"),
        "{err}"
    );
    // The cause is said once, not once by the error and again by its source.
    assert_eq!(err.matches("(os error").count(), 1, "{err}");
}
