//! `viz` over 1,000 mutated episodes in one run (byte flips, overwrites, cuts, spliced copies of
//! the reader fixtures and a `taxposed gen` episode): it must run to the end, report every bad
//! file on one `viz: skipped` line naming it, exit 1, and write a recording of the good ones
//! that Rerun's decoder reads back; its peak memory (VmHWM) is printed and bounded.

mod viz_support;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use taxposed::viz::entity_paths as paths;
use taxposed::viz::readback::Readback;

/// Peak memory allowed for the whole run (it reads one file at a time).
const PEAK_RSS_LIMIT_MIB: u64 = 4096;
const MUTANTS: usize = 1000;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bases() -> Vec<Vec<u8>> {
    let mut names: Vec<PathBuf> = [
        "json_zstd",
        "proto_lz4",
        "ros2_none",
        "scene_points",
        "truncated",
    ]
    .iter()
    .map(|n| root().join("tests/fixtures").join(format!("{n}.mcap")))
    .collect();
    names.push(root().join("fuzz/seeds/mcap/gen-2racks.mcap"));
    names.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// One mutant of `base`: 1–3 edits of a random kind.
fn mutate(base: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..rng.random_range(1..=3) {
        if b.is_empty() {
            break;
        }
        let at = rng.random_range(0..b.len());
        match rng.random_range(0..5) {
            0 => {
                for _ in 0..rng.random_range(1..=8) {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            1 => {
                let fill = [0x00, 0xff, 0x7f, 0x80][rng.random_range(0..4)];
                let end = (at + rng.random_range(1..=16)).min(b.len());
                b[at..end].fill(fill);
            }
            2 => b.truncate(at),
            3 => {
                let len = rng.random_range(1..=64).min(b.len() - at);
                let piece = b[at..at + len].to_vec();
                let to = rng.random_range(0..b.len());
                b.splice(to..to, piece);
            }
            _ => {
                let end = (at + rng.random_range(1..=64)).min(b.len());
                b.drain(at..end);
            }
        }
    }
    b
}

/// The kernel's peak resident set of `pid`, MiB (`VmHWM` in /proc).
fn peak_rss_mib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024)
}

#[test]
fn viz_runs_through_a_thousand_mutated_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(20261216);
    let bases = bases();
    let mut inputs = Vec::new();
    for i in 0..MUTANTS {
        let base = &bases[i % bases.len()];
        let p = dir.path().join(format!("mutant-{i:04}.mcap"));
        std::fs::write(&p, mutate(base, &mut rng)).unwrap();
        inputs.push(p);
    }
    let weights = viz_support::weights_in(dir.path());
    let out = dir.path().join("good.rrd");
    let report = dir.path().join("report.json");
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_viz"))
        .args(&inputs)
        .args(["--samples", "2"])
        .arg("--weights")
        .arg(&weights)
        .arg("--save")
        .arg(&out)
        .arg("--report")
        .arg(&report)
        .env_remove("RERUN")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read stderr on a thread; sample the peak memory until the process exits.
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default());
    let mut peak_mib = 0;
    let status = loop {
        if let Some(m) = peak_rss_mib(child.id()) {
            peak_mib = peak_mib.max(m);
        }
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            start.elapsed() < Duration::from_secs(1200),
            "viz ran past 20 minutes"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let took = start.elapsed();
    let err = reader.join().unwrap();
    eprintln!(
        "{MUTANTS} mutants: {took:.1?}, peak RSS {peak_mib} MiB, exit {:?}",
        status.code()
    );

    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let episodes = report["episodes"].as_array().unwrap().len();
    let errors = report["errors"].as_array().unwrap();
    eprintln!("{episodes} read, {} refused", errors.len());
    assert_eq!(
        episodes + errors.len(),
        MUTANTS,
        "every input is read or refused"
    );
    assert!(
        !errors.is_empty() && episodes > 0,
        "the mutants must hold both kinds"
    );
    assert_eq!(status.code(), Some(1), "bad inputs mean exit 1");
    // Every refused file: exactly one `viz: skipped` line that names it.
    let skipped: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("viz: skipped "))
        .collect();
    assert_eq!(skipped.len(), errors.len(), "{err}");
    for e in errors {
        let source = e["source"].as_str().unwrap();
        let named = skipped.iter().filter(|l| l.contains(source)).count();
        assert_eq!(named, 1, "{source}: {named} lines");
    }
    assert!(err.lines().all(|l| !l.contains("panicked")), "{err}");
    // The good ones are in a recording Rerun's decoder reads back.
    let rb = Readback::from_file(&out).expect("the recording decodes");
    assert_eq!(rb.positions(paths::OBSERVATION_ACTION).len(), episodes);
    assert!(
        peak_mib > 0 && peak_mib < PEAK_RSS_LIMIT_MIB,
        "peak RSS {peak_mib} MiB"
    );
}
