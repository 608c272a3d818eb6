//! `viz` end to end (the numbers of the viz issue), on the real binary:
//!
//! 1. `viz recordings/2racks.mcap --save out.rrd --samples 16`: wall time including process
//!    start and model load (median of 5), recording size, peak RSS (`/usr/bin/time -f %M`),
//!    and the report's per-stage times.
//! 2. 50 episodes (recordings/*.mcap cycled) in one run vs 50 separate runs.
//! 3. `viz recordings/2racks.mcap --sweep --samples 16`: the latent sweep (every anchor point
//!    the model sees decoded and judged; target < 5 s for 160 anchor points, issue 16), its
//!    own stage time from the report, against the same run without `--sweep`.
//!
//! `cargo bench --bench viz` runs all; `cargo bench --bench viz -- sweep` only the third. Weights: `VIZ_BENCH_WEIGHTS`, else the shipped default, else
//! random weights of the CPU default config (same cost as trained ones). Targets (issue 6):
//! ≤ 1.5 s, ≤ 10 MB, ≤ 1 GB on 2 cores. Not a test: it reports, it does not fail on slow machines.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn weights(dir: &Path) -> PathBuf {
    if let Some(w) = std::env::var_os("VIZ_BENCH_WEIGHTS") {
        return PathBuf::from(w);
    }
    let shipped = taxposed::infer::Predictor::default_weights();
    if shipped.is_file() {
        return shipped;
    }
    eprintln!(
        "bench: no trained weights at {}; using random weights",
        shipped.display()
    );
    let path = dir.join("random.bpk");
    let config = taxposed::model::config::ModelConfig::cpu_default();
    let p = taxposed::infer::Predictor::from_config(&config, 7);
    taxposed::model::training::save_weights(p.network(), p.config(), &path)
        .expect("save random weights");
    path
}

struct Run {
    wall_s: f64,
    peak_rss_kb: Option<u64>,
}

/// The binary: `VIZ_BIN` if set (the shared target directory may be rebuilt by others while a
/// bench runs), else the one cargo built for this bench.
fn viz_bin() -> PathBuf {
    std::env::var_os("VIZ_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_viz")))
}

fn run_viz(args: &[&std::ffi::OsStr]) -> Run {
    let have_time = Path::new("/usr/bin/time").exists();
    let rss_file = std::env::temp_dir().join(format!("viz-bench-rss-{}", std::process::id()));
    let mut cmd = if have_time {
        let mut c = Command::new("/usr/bin/time");
        c.arg("-f")
            .arg("%M")
            .arg("-o")
            .arg(&rss_file)
            .arg(viz_bin());
        c
    } else {
        Command::new(viz_bin())
    };
    cmd.args(args);
    let t = Instant::now();
    let out = cmd.output().expect("run viz");
    let wall_s = t.elapsed().as_secs_f64();
    if !out.status.success() {
        eprintln!("viz failed: {}", String::from_utf8_lossy(&out.stderr));
        std::process::exit(1);
    }
    let peak_rss_kb = std::fs::read_to_string(&rss_file)
        .ok()
        .and_then(|s| s.lines().last().and_then(|l| l.trim().parse().ok()));
    std::fs::remove_file(&rss_file).ok();
    Run {
        wall_s,
        peak_rss_kb,
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Case 3: the latent sweep against the same run without it (median of 3 each).
fn sweep_case(w: &Path, dir: &Path) {
    let episode = root().join("recordings/2racks.mcap");
    let out = dir.join("sweep.rrd");
    let report = dir.join("sweep.json");
    let mut stats = Vec::new();
    for sweep in [false, true] {
        let mut walls = Vec::new();
        let mut stage = Vec::new();
        for _ in 0..3 {
            let mut args: Vec<&std::ffi::OsStr> = vec![
                episode.as_os_str(),
                "--save".as_ref(),
                out.as_os_str(),
                "--samples".as_ref(),
                "16".as_ref(),
                "--weights".as_ref(),
                w.as_os_str(),
                "--report".as_ref(),
                report.as_os_str(),
            ];
            if sweep {
                args.push("--sweep".as_ref());
            }
            walls.push(run_viz(&args).wall_s);
            let v: serde_json::Value = std::fs::read_to_string(&report)
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or_default();
            stage.push(v["timing_ms"]["sweep"].as_f64().unwrap_or(0.0));
            if sweep {
                let n = v["episodes"][0]["model_points"]["anchor"]
                    .as_u64()
                    .unwrap_or(0);
                if walls.len() == 1 {
                    println!("sweep: {n} anchor points decoded and judged per run");
                }
            }
        }
        stats.push((median(walls), median(stage)));
    }
    println!(
        "2racks, K = 16: without --sweep {:.2} s; with --sweep {:.2} s, of which the sweep (decode + oracle) {:.2} s (target < 5 s)",
        stats[0].0,
        stats[1].0,
        stats[1].1 / 1e3
    );
}

fn main() {
    let dir = tempfile::tempdir().expect("tempdir");
    let only_sweep = std::env::args().skip(1).any(|a| a == "sweep");
    let w = weights(dir.path());
    let episode = root().join("recordings/2racks.mcap");
    let out = dir.path().join("out.rrd");
    let report = dir.path().join("report.json");
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    println!(
        "viz bench: {} cores available, weights {}",
        cores,
        w.display()
    );
    if only_sweep {
        sweep_case(&w, dir.path());
        return;
    }

    let mut walls = Vec::new();
    let mut rss = Vec::new();
    for _ in 0..5 {
        let r = run_viz(&[
            episode.as_os_str(),
            "--save".as_ref(),
            out.as_os_str(),
            "--samples".as_ref(),
            "16".as_ref(),
            "--weights".as_ref(),
            w.as_os_str(),
            "--report".as_ref(),
            report.as_os_str(),
        ]);
        walls.push(r.wall_s);
        rss.extend(r.peak_rss_kb);
    }
    let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    println!(
        "single episode, K = 16: wall median {:.3} s (min {:.3}, max {:.3}; target ≤ 1.5 s)",
        median(walls.clone()),
        walls.iter().copied().fold(f64::MAX, f64::min),
        walls.iter().copied().fold(0.0, f64::max)
    );
    println!("recording: {:.2} MB (target ≤ 10 MB)", size as f64 / 1e6);
    if let Some(max) = rss.iter().max() {
        println!("peak RSS: {:.0} MB (target ≤ 1 GB)", *max as f64 / 1024.0);
    }
    if let Ok(text) = std::fs::read_to_string(&report) {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
            println!("stages of the last run, ms: {}", v["timing_ms"]);
        }
    }

    // 50 episodes: one run vs 50 runs.
    let mut sources: Vec<PathBuf> = std::fs::read_dir(root().join("recordings"))
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    sources.sort();
    if sources.is_empty() {
        println!("no recordings/*.mcap: skipping the 50-episode comparison");
        return;
    }
    let inputs: Vec<PathBuf> = (0..50)
        .map(|i| sources[i % sources.len()].clone())
        .collect();
    let many = dir.path().join("many.rrd");
    let mut args: Vec<&std::ffi::OsStr> = inputs.iter().map(|p| p.as_os_str()).collect();
    let tail: [&std::ffi::OsStr; 6] = [
        "--save".as_ref(),
        many.as_os_str(),
        "--samples".as_ref(),
        "16".as_ref(),
        "--weights".as_ref(),
        w.as_os_str(),
    ];
    args.extend(tail);
    let one = run_viz(&args);
    let t = Instant::now();
    for p in &inputs {
        run_viz(&[
            p.as_os_str(),
            "--save".as_ref(),
            out.as_os_str(),
            "--samples".as_ref(),
            "16".as_ref(),
            "--weights".as_ref(),
            w.as_os_str(),
        ]);
    }
    let separate = t.elapsed().as_secs_f64();
    println!(
        "50 episodes ({} distinct files), K = 16: one run {:.2} s ({:.0} ms/episode, peak RSS {} MB, {:.1} MB file) vs 50 runs {:.2} s ({:.0} ms/episode)",
        sources.len(),
        one.wall_s,
        one.wall_s * 1e3 / 50.0,
        one.peak_rss_kb.map(|k| format!("{:.0}", k as f64 / 1024.0)).unwrap_or_else(|| "?".into()),
        std::fs::metadata(&many).map(|m| m.len() as f64 / 1e6).unwrap_or(0.0),
        separate,
        separate * 1e3 / 50.0
    );
    sweep_case(&w, dir.path());
}
