//! Replays every fuzz input kept in the repository (the seeds `fuzz/seeds/<target>/`, the crash
//! and hang files `tests/fixtures/fuzz/<target>/`, and the reader fixtures the corpora start
//! from) through the same readers the fuzz targets drive (`fuzz/src/bin/*.rs`), in-process: none may
//! panic, and each must answer (an episode or an error) quickly. No fuzzer needed.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
mod viz_support;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The files of `dir`, sorted; none when it does not exist.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    v.retain(|p| {
        p.file_name()
            .is_some_and(|n| !n.to_string_lossy().starts_with('.'))
    });
    v.sort();
    v
}

/// Run `f` on every input of `target` (its seeds, crash fixtures and reader fixtures), each
/// under 10 s. `f` says whether the reader accepted the input. Returns (ran, accepted).
fn replay(target: &str, mut f: impl FnMut(&[u8], &Path) -> bool) -> (usize, usize) {
    let scratch = tempfile::tempdir().unwrap();
    let mut inputs = files(&root().join("fuzz/seeds").join(target));
    inputs.extend(files(&root().join("tests/fixtures/fuzz").join(target)));
    let ext = format!(".{target}");
    inputs.extend(
        files(&root().join("tests/fixtures"))
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(&ext)),
    );
    let mut accepted = 0;
    for input in &inputs {
        let data = std::fs::read(input).unwrap();
        let start = Instant::now();
        accepted += usize::from(f(&data, scratch.path()));
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "{}: took {:?}",
            input.display(),
            start.elapsed()
        );
    }
    (inputs.len(), accepted)
}

/// Every target has inputs, and the real files among them are read: the harness reaches the
/// reader (a broken harness would answer every input with an error).
fn check(target: &str, (ran, accepted): (usize, usize)) {
    assert!(ran > 0, "no {target} inputs");
    assert!(accepted > 0, "no {target} input was accepted ({ran} ran)");
}

#[test]
fn mcap_inputs_never_panic() {
    let opts = taxposed::episode::ReadOptions::default();
    let n = replay("mcap", |data, dir| {
        let p = dir.join("input.mcap");
        std::fs::write(&p, data).unwrap();
        taxposed::episode::read_episode(&p, &opts).is_ok()
    });
    check("mcap", n);
}

#[test]
fn ply_inputs_never_panic() {
    let n = replay("ply", |data, dir| {
        let p = dir.join("input.ply");
        std::fs::write(&p, data).unwrap();
        taxposed::episode::ply::read_ply_cloud(&p).is_ok()
    });
    check("ply", n);
}

#[test]
fn npz_inputs_never_panic() {
    let opts = taxposed::episode::ReadOptions::default();
    let n = replay("npz", |data, dir| {
        let p = dir.join("input.npz");
        std::fs::write(&p, data).unwrap();
        taxposed::episode::read_episode(&p, &opts).is_ok()
    });
    check("npz", n);
}

#[test]
fn weights_inputs_never_panic() {
    let n = replay("weights", |data, dir| {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            std::fs::remove_file(e.path()).ok();
        }
        for (name, bytes) in taxposed::packed_files::unpack(data) {
            if name == "w.bpk" || name == "w.json" {
                std::fs::write(dir.join(&name), bytes).unwrap();
            }
        }
        taxposed::infer::Predictor::load(&dir.join("w.bpk")).is_ok()
    });
    check("weights", n);
}

#[test]
fn checkpoint_inputs_never_panic() {
    let device = taxposed::infer::inference_device();
    let n = replay("checkpoint", |data, dir| {
        std::fs::remove_dir_all(dir).ok();
        let ckpt = dir.join("step-000000001");
        std::fs::create_dir_all(&ckpt).unwrap();
        for (name, bytes) in taxposed::packed_files::unpack(data) {
            let at = if name == "latest.json" { dir } else { &ckpt };
            std::fs::write(at.join(&name), bytes).unwrap();
        }
        matches!(
            taxposed::train::run::load_latest_checkpoint(dir, &device),
            Ok(Some(_))
        )
    });
    check("checkpoint", n);
}

/// The `viz` target's inputs (`fuzz/src/bin/viz.rs`: reader, model, oracle, logging), given to
/// the real `viz` in one run: it never panics, logs every episode it can read and finishes in
/// bounded time. Its seeds are all readable episodes; a finding kept later may be refused (one
/// `skipped` line, exit 1).
#[test]
fn viz_inputs_run_end_to_end_through_the_real_binary() {
    let mut inputs = files(&root().join("fuzz/seeds/viz"));
    inputs.extend(files(&root().join("tests/fixtures/fuzz/viz")));
    assert!(!inputs.is_empty(), "no viz inputs");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.rrd");
    let start = Instant::now();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_viz"))
        .args(&inputs)
        .args(["--samples", "2", "--weights"])
        .arg(viz_support::weights_in(dir.path()))
        .arg("--save")
        .arg(&out)
        .env_remove("RERUN")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let skipped = err
        .lines()
        .filter(|l| l.starts_with("viz: skipped"))
        .count();
    let seeds = files(&root().join("fuzz/seeds/viz")).len();
    assert!(skipped <= inputs.len() - seeds, "a seed was skipped: {err}");
    assert!(out.is_file(), "no recording: {err}");
    assert!(
        start.elapsed() < Duration::from_secs(120),
        "{:?}",
        start.elapsed()
    );
}

/// Each crash or hang file found by fuzzing (`tests/fixtures/fuzz/`), given to the real
/// `taxposed info`: one line, naming the file, and a non-zero exit, within 10 s.
#[test]
fn fuzz_findings_get_one_error_line_from_the_real_binary() {
    let mut ran = 0;
    for target in ["mcap", "npz"] {
        for input in files(&root().join("tests/fixtures/fuzz").join(target)) {
            let start = Instant::now();
            let o = std::process::Command::new(env!("CARGO_BIN_EXE_taxposed"))
                .arg("info")
                .arg(&input)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{}: accepted", input.display());
            assert_eq!(err.lines().count(), 1, "{}: {err}", input.display());
            assert!(err.contains(&input.display().to_string()), "{err}");
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "{}",
                input.display()
            );
            ran += 1;
        }
    }
    assert!(ran > 0, "no fuzz findings kept");
}
