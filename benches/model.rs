//! Model benchmark: inference time for K = 1 and K = 16, the end-to-end K = 16 call including
//! model load, one training step, and the decoder alone (the network
//! `../shared/bench/torch_reference.py` runs in PyTorch), each case in its own process so its
//! peak RSS is its own.
//!
//! `cargo bench --bench model` runs the default list at `cpu-small`;
//! `cargo bench --bench model -- paper` adds the paper-size cases;
//! `cargo bench --bench model -- case <name> <config> <arg>` runs one case.
//! Threads: set `RAYON_NUM_THREADS` (2 on this project's machines).

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::process::Command;
use std::time::Instant;
use taxposed::episode::{Cloud, Observation};
use taxposed::infer::Predictor;
use taxposed::model::decoder::{Decoder, ObjectInput};
use taxposed::model::training::{LossWeights, OptimSettings, Stage, Trainer, TrainingExample};
use taxposed::model::ModelConfig;

fn config(name: &str) -> ModelConfig {
    // A JSON file in TAXPOSED_BENCH_CONFIG overrides the preset (for choosing sizes).
    if let Ok(path) = std::env::var("TAXPOSED_BENCH_CONFIG") {
        let text = std::fs::read_to_string(&path).expect("TAXPOSED_BENCH_CONFIG readable");
        return serde_json::from_str(&text).expect("TAXPOSED_BENCH_CONFIG is a ModelConfig");
    }
    match name {
        "paper" => ModelConfig::paper(),
        "tiny" => ModelConfig::tiny(),
        "cpu-equi" => ModelConfig::cpu_equi(),
        _ => ModelConfig::cpu_default(),
    }
}

fn cloud(rng: &mut ChaCha8Rng, n: usize, half_m: f32, centre: [f32; 3]) -> Cloud {
    Cloud::from_points(
        (0..n)
            .map(|_| {
                Point3::new(
                    centre[0] + rng.random_range(-half_m..half_m),
                    centre[1] + rng.random_range(-half_m..half_m),
                    centre[2] + rng.random_range(-half_m..half_m),
                )
            })
            .collect(),
    )
}

fn observation(seed: u64) -> Observation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Observation {
        action: cloud(&mut rng, 2000, 0.06, [0.5, 0.0, 0.1]),
        anchor: cloud(&mut rng, 3000, 0.2, [0.0, 0.0, 0.2]),
    }
}

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_runs(warmup: usize, runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    for _ in 0..warmup {
        f();
    }
    let times: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
    (median(times), min)
}

fn runs_for(cfg: &ModelConfig, case: &str) -> (usize, usize) {
    match (cfg.name.as_str(), case) {
        ("paper", "train") => (1, 2),
        ("paper", _) => (1, 3),
        _ => (2, 7),
    }
}

fn case(name: &str, cfg_name: &str, arg: usize) {
    let cfg = config(cfg_name);
    let (warm, runs) = runs_for(&cfg, name);
    let (med, min, extra) = match name {
        "infer" => {
            let p = Predictor::from_config(&cfg, 0);
            let obs = observation(1);
            let mut last = None;
            let (med, min) = time_runs(warm, runs, || {
                last = Some(p.predict(&obs, arg, 7).expect("predict").timing)
            });
            let t = last.expect("ran");
            (
                med,
                min,
                format!(
                    "prepare_ms={:.1} prior_ms={:.1} decode_ms={:.1}",
                    t.prepare_ms, t.prior_ms, t.decode_ms
                ),
            )
        }
        "e2e" => {
            let dir = tempfile::tempdir().expect("tempdir");
            let w = dir.path().join("w.bpk");
            Trainer::new(cfg.clone(), 0, OptimSettings::default())
                .expect("trainer")
                .save_weights(&w)
                .expect("save");
            let obs = observation(1);
            let t = Instant::now();
            let p = Predictor::load(&w).expect("load");
            let load_ms = t.elapsed().as_secs_f64() * 1e3;
            p.predict(&obs, arg, 7).expect("predict");
            let ms = t.elapsed().as_secs_f64() * 1e3;
            (
                ms,
                ms,
                format!("load_ms={load_ms:.1} (first call in a fresh process)"),
            )
        }
        "train" => {
            let mut trainer =
                Trainer::new(cfg.clone(), 0, OptimSettings::default()).expect("trainer");
            let examples: Vec<TrainingExample> = (0..arg as u64)
                .map(|s| {
                    let pose = Isometry3::from_parts(
                        Translation3::new(-0.4, 0.0, 0.1),
                        UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
                    );
                    TrainingExample::from_observation(observation(s), pose)
                })
                .collect();
            let batch = trainer.batch(&examples).expect("batch");
            let weights = LossWeights::for_stage(cfg.variant, Stage::Prior);
            let (med, min) = time_runs(warm, runs, || {
                trainer.step(&batch, &weights);
            });
            (med, min, "stage=prior (encoder+prior+decoder)".to_string())
        }
        "decoder-infer" | "decoder-train" => {
            let train = name == "decoder-train";
            let dev = if train {
                Device::flex().autodiff()
            } else {
                Device::flex()
            };
            dev.seed(0);
            let mut dec = Decoder::new(&cfg, &dev);
            let n = cfg.points_action;
            let random = |c: usize| {
                Tensor::<3>::random(
                    [arg, n, c],
                    burn::tensor::Distribution::Normal(0.0, 1.0),
                    &dev,
                )
            };
            let object = || ObjectInput {
                centred: random(3),
                distance: cfg.variant.has_latent().then(|| random(1).abs()),
                points: random(3),
                rows_identical: false,
            };
            let (xa, xb) = (object(), object());
            let mut optim = AdamConfig::new().init();
            let (med, min) = time_runs(warm, runs, || {
                let out = dec.forward(&xa, &xb);
                let loss = out.flow_action.square().sum()
                    + out.flow_anchor.square().sum()
                    + out.weights_action.square().sum()
                    + out.weights_anchor.square().sum();
                if train {
                    let g = GradientsParams::from_grads(loss.backward(), &dec);
                    dec = optim.step(1e-4, dec.clone(), g);
                } else {
                    let _ = loss.into_scalar::<f32>();
                }
            });
            (med, min, format!("params={}", dec.num_params()))
        }
        other => {
            eprintln!("unknown case {other}");
            std::process::exit(2);
        }
    };
    println!(
        "RESULT burn case={name} config={cfg_name} arg={arg} median_ms={med:.1} min_ms={min:.1} peak_rss_mb={:.0} threads={} {extra}",
        peak_rss_mb(),
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into()),
    );
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    if args.first().map(String::as_str) == Some("case") {
        let arg = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(1);
        case(
            &args[1],
            args.get(2).map(String::as_str).unwrap_or("cpu-small"),
            arg,
        );
        return;
    }
    let mut list: Vec<(&str, &str, usize)> = vec![
        ("infer", "cpu-small", 1),
        ("infer", "cpu-small", 16),
        ("e2e", "cpu-small", 16),
        ("train", "cpu-small", 8),
        ("decoder-infer", "cpu-small", 16),
        ("decoder-train", "cpu-small", 8),
    ];
    if args.iter().any(|a| a == "paper") {
        list.extend([
            ("infer", "paper", 1),
            ("infer", "paper", 16),
            ("train", "paper", 8),
            ("decoder-infer", "paper", 16),
        ]);
    }
    let exe = std::env::current_exe().expect("own path");
    for (name, cfg, arg) in list {
        let status = Command::new(&exe)
            .args(["case", name, cfg, &arg.to_string()])
            .status();
        if !matches!(status, Ok(s) if s.success()) {
            eprintln!("case {name} {cfg} {arg} failed: {status:?}");
        }
    }
}
