//! Model benchmark: inference time for K = 1 and K = 16, the end-to-end K = 16 call including
//! model load, one training step, and the decoder alone (the network
//! `../shared/bench/torch_reference.py` runs in PyTorch), each case in its own process so its
//! peak RSS is its own.
//!
//! `cargo bench --bench model` runs the default list at `cpu-small`;
//! `cargo bench --bench model -- paper` adds the paper-size cases;
//! `cargo bench --bench model -- case <name> <config> <arg>` runs one case; `train-shards`
//! is `train` with the batch split into one shard per thread of the pool (data-parallel).
//! Both print the step's forward multiply-adds (q(z|Y) + p(z|X) + decoder, counted from the
//! configuration and the batch's sizes: [`stage2_forward_macs`]) and its GFLOP/s (3 forwards a
//! step); compare them with `case gemm-peak cpu-small 1024` run beside. `infer` has no rate: its
//! time holds host-side work besides the network (the collision-aware push, the sampling).
//! `cargo bench --bench model -- vs-torch [cpu-equi|cpu-small]` runs the decoder cases
//! (decoder-train B = 8, decoder-infer B = 16) beside their PyTorch twins
//! (`benches/torch_equi.py` for the Vector Neurons decoder, `../shared/bench/torch_reference.py`
//! for the DGCNN one), three rounds interleaved, each run in its own process, and prints each
//! side's median, the ratio, and GFLOP/s against this machine's one-thread gemm peak (see
//! [`vs_torch`]). Not part of CI: without PyTorch it says how to install it.
//! Threads: set `RAYON_NUM_THREADS` (2 on this project's machines).

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;
use taxposed::episode::{Cloud, Observation};
use taxposed::infer::Predictor;
use taxposed::model::decoder::{Decoder, ObjectInput};
use taxposed::model::encoder::EncoderChannels;
use taxposed::model::training::{LossWeights, OptimSettings, Stage, Trainer, TrainingExample};
use taxposed::model::{ModelConfig, Variant};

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
        "train" | "train-shards" => {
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
            // `train-shards`: the batch in one shard per thread of the pool (data-parallel;
            // `shard_batches` makes no more shards than examples).
            let shards = if name == "train-shards" {
                rayon::current_num_threads()
            } else {
                1
            };
            let batches =
                taxposed::model::sharded::shard_batches(&examples, &cfg, trainer.device(), shards)
                    .expect("batches");
            let weights = LossWeights::for_stage(cfg.variant, Stage::Prior);
            let (med, min) = time_runs(warm, runs, || {
                trainer.step_shards(&batches, &weights);
            });
            // Multiply-adds from the batches' own sizes (the anchor's count follows its
            // spacing); a training step counts as 3 forwards, as in `vs-torch`.
            let with_prior = cfg.variant == Variant::LearnedPrior && weights.jsd > 0.0;
            let macs: f64 = batches
                .iter()
                .map(|sb| {
                    let [b, n_a, _] = sb.action.dims();
                    let n_b = sb.anchor.dims()[1];
                    stage2_forward_macs(&cfg, b, n_a, n_b, with_prior)
                })
                .sum();
            (
                med,
                min,
                format!(
                    "stage=prior (encoder+prior+decoder) shards={} threads={} gmac_forward={:.3} gflops={:.1}",
                    batches.len(),
                    rayon::current_num_threads(),
                    macs / 1e9,
                    2.0 * 3.0 * macs / (med * 1e6)
                ),
            )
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
        "gemm-peak" => {
            // An `arg`³ f32 matmul through burn: the gemm rate the network's linear layers can
            // reach at most on this machine (run with RAYON_NUM_THREADS=1 for one thread).
            let dev = Device::flex();
            dev.seed(0);
            let random = || {
                Tensor::<2>::random(
                    [arg, arg],
                    burn::tensor::Distribution::Normal(0.0, 1.0),
                    &dev,
                )
            };
            let (a, b) = (random(), random());
            let (med, min) = time_runs(warm, runs, || {
                let _ = a.clone().matmul(b.clone()).into_data();
            });
            let flops = 2.0 * (arg as f64).powi(3);
            (med, min, format!("gflops={:.1}", flops / (med * 1e6)))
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
    // As `taxposed train` runs (`src/malloc_tuning.rs`), so the steps timed here are its steps.
    taxposed::malloc_tuning::keep_freed_memory();
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    if args.first().map(String::as_str) == Some("case") {
        let arg = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(1);
        // On rayon's pool, as `taxposed train` and `viz` run their model (`model::on_pool`).
        taxposed::model::on_pool::on_pool(|| {
            case(
                &args[1],
                args.get(2).map(String::as_str).unwrap_or("cpu-small"),
                arg,
            )
        });
        return;
    }
    if args.first().map(String::as_str) == Some("vs-torch") {
        vs_torch(args.get(1).map(String::as_str).unwrap_or("cpu-equi"));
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

/// Forward multiply-adds of one decoder call, counted analytically from the configuration.
///
/// Counted: every matmul and linear layer (VN linear maps: `3 · C_in · C_out` per point), the
/// VN first layer's per-edge `[3, 3] × [3, 2C]` mix, the DGCNN per-edge 1×1 convolutions, the
/// kNN distances (`N² · C` per item: a host loop in ours, a matmul in torch, counted alike), the
/// attention projections and its QKᵀ and AV products, the soft correspondences (`S · points`)
/// and the frame residuals. Not counted: element-wise work (norms, softmax, leaky ReLUs, cross
/// products, gathers, means, the Adam update). Two flops per multiply-add everywhere. A
/// training step (forward + backward) counts as 3 × forward, the usual convention (the backward
/// pass computes the gradients with respect to both the inputs and the weights).
#[derive(Clone, Copy, Debug)]
struct DecoderMacs {
    /// The two objects' embeddings (VN or DGCNN), kNN included.
    embeddings: f64,
    /// The two cross transformers.
    transformers: f64,
    /// The two heads, the correspondences and the residuals.
    heads: f64,
}

impl DecoderMacs {
    fn total(&self) -> f64 {
        self.embeddings + self.transformers + self.heads
    }
}

/// Multiply-adds of [`taxposed::model::layers::Mlp`]-shaped layers `c_in → hidden… → c_out` on
/// one row.
fn mlp_macs(c_in: usize, hidden: &[usize], c_out: usize) -> usize {
    let mut dims = vec![c_in];
    dims.extend_from_slice(hidden);
    dims.push(c_out);
    dims.windows(2).map(|w| w[0] * w[1]).sum()
}

/// One object's embedding of `n` points, one batch item: a DGCNN on `dgcnn_in` input channels
/// per point, or (with Vector Neurons) a VN embedding whose read-out takes `vn_extra` invariant
/// scalars per point besides its own.
fn embedding_macs(c: &ModelConfig, n: usize, dgcnn_in: usize, vn_extra: usize) -> usize {
    let k = c.k.min(n);
    let ch = &c.edge_channels;
    let w = c.width;
    if c.vector_neurons.is_none() {
        // DGCNN on [centred, distance]: edge feature [x_j, x_i], 1×1 convolutions on every edge,
        // the concatenated maxima projected to W.
        let d = dgcnn_in;
        let mut m = n * n * d;
        let mut c_prev = 2 * d;
        for &co in ch {
            m += n * k * c_prev * co;
            c_prev = co;
        }
        return m + n * ch.iter().sum::<usize>() * w;
    }
    let c0 = ch[0];
    // kNN on the centred xyz; the first edge convolution's per-edge mix of x_i, x_j, x_i × x_j
    // (3 vector components × 3 inputs × 2C), then its per-point VN leaky block C → 2C.
    let mut m = n * n * 3 + n * k * 3 * 3 * 2 * c0 + n * 3 * c0 * 2 * c0;
    let mut c_in = c0;
    for &co in &ch[1..] {
        // Own and neighbour maps C_in → 2C per point (gathered, not recomputed per edge), then
        // the per-point block.
        m += 2 * n * 3 * c_in * 2 * co + n * 3 * co * 2 * co;
        c_in = co;
    }
    let total = ch.iter().sum::<usize>().max(c0);
    let last = c_in;
    m += n * 3 * (2 * total) * (2 * 2 * last); // the global-mean mix (VN leaky 2·ΣC → 2·C_last)
    m += 3 * (2 * last) * (2 * last) + 3 * last * 3; // the frame (on the pooled features)
    m += n * (2 * last) * 3 * 3; // the read-out V^T F
    m + n * mlp_macs(3 * 2 * last + vn_extra, &[2 * w], w)
}

/// The decoder's embedding of one object of `n` points (its inputs carry the distance feature
/// where the variant has a latent).
fn decoder_embedding_macs(c: &ModelConfig, n: usize) -> usize {
    embedding_macs(
        c,
        n,
        c.decoder_in_dims(),
        usize::from(c.variant.has_latent()),
    )
}

/// Attention with `lq` queries over `lk` keys, width `w`: the four projections, QKᵀ and AV.
fn attention_macs(lq: usize, lk: usize, w: usize) -> usize {
    2 * lq * w * w + 2 * lk * w * w + 2 * lq * lk * w
}

/// One cross transformer: the encoder over the other object (`m` points), the decoder over the
/// object itself (`n` points).
fn transformer_macs(c: &ModelConfig, n: usize, m: usize) -> usize {
    let (w, ff) = (c.width, c.ff);
    attention_macs(m, m, w)
        + 2 * m * w * ff
        + attention_macs(n, n, w)
        + attention_macs(n, m, w)
        + 2 * n * w * ff
}

/// The decoder's forward multiply-adds at batch `b`, `n_a` action and `n_b` anchor points.
fn decoder_forward_macs(c: &ModelConfig, b: usize, n_a: usize, n_b: usize) -> DecoderMacs {
    let head = |n: usize| n * mlp_macs(c.width, &c.head_hidden, 4);
    let residual = |n: usize| usize::from(c.vector_neurons.is_some()) * n * 3 * 3;
    let per_item = |x: usize| (b * x) as f64;
    DecoderMacs {
        embeddings: per_item(decoder_embedding_macs(c, n_a) + decoder_embedding_macs(c, n_b)),
        transformers: per_item(transformer_macs(c, n_a, n_b) + transformer_macs(c, n_b, n_a)),
        heads: per_item(head(n_a) + head(n_b) + 2 * n_a * n_b * 3 + residual(n_a) + residual(n_b)),
    }
}

/// p(z|X)'s forward multiply-adds at batch `b` (`model::prior`): an embedding per object on its
/// xyz alone, a cross transformer per direction, the per-point logit head.
fn prior_forward_macs(c: &ModelConfig, b: usize, n_a: usize, n_b: usize) -> f64 {
    let one = |n: usize, m: usize| {
        embedding_macs(c, n, 3, 0)
            + transformer_macs(c, n, m)
            + n * mlp_macs(c.width, &c.prior_hidden, 1)
    };
    (b * (one(n_a, n_b) + one(n_b, n_a))) as f64
}

/// A [`taxposed::model::layers::ConvStack`] `c_in → channels…` on one row.
fn stack_macs(c_in: usize, channels: &[usize]) -> usize {
    mlp_macs(
        c_in,
        &channels[..channels.len() - 1],
        channels[channels.len() - 1],
    )
}

/// q(z|Y)'s forward multiply-adds at batch `b` over the joint demo cloud of `n` points
/// (`model::encoder`, PointNet++ SSG with the channels of [`EncoderChannels`]): the
/// shared MLPs of the two set abstractions (on every grouped point), the global MLP, the three
/// feature propagations (with their interpolation weights' distances and sums) and the head.
/// Farthest-point sampling and the ball queries run on the host and are not counted.
fn encoder_forward_macs(c: &ModelConfig, b: usize, n: usize) -> f64 {
    let e = EncoderChannels::new(c);
    let m1 = ((n as f64 * c.sa1_ratio).round() as usize).clamp(1, n);
    let m2 = ((m1 as f64 * c.sa2_ratio).round() as usize).clamp(1, m1);
    let (s1, s2) = (c.ball_neighbours.min(n), c.ball_neighbours.min(m1));
    let interp = |dense: usize, coarse: usize, ch: usize| {
        let k = 3.min(coarse);
        dense * coarse * 3 + dense * k * ch
    };
    let m = m1 * s1 * stack_macs(3, &e.sa1)
        + m2 * s2 * stack_macs(e.sa1[2] + 3, &e.sa2)
        + m2 * stack_macs(e.sa2[2] + 3, &e.global)
        + m2 * stack_macs(e.global[2] + e.sa2[2], &e.fp_global)
        + interp(m1, m2, e.fp_global[1])
        + m1 * stack_macs(e.fp_global[1] + e.sa1[2], &e.fp2)
        + interp(n, m1, e.fp2[1])
        + n * stack_macs(e.fp2[1], &e.fp1)
        + n * mlp_macs(e.fp1[2], &e.head_hidden, 1);
    (b * m) as f64
}

/// The stage-2 training step's forward multiply-adds (`model::training::compute_loss`): q(z|Y)
/// on the demo, p(z|X) on the observation, the decoder; `n_a`, `n_b` the batch's action and
/// anchor points (the demo has as many); `with_prior` where the step runs p(z|X) (a learned
/// prior and a JSD weight above zero).
fn stage2_forward_macs(c: &ModelConfig, b: usize, n_a: usize, n_b: usize, with_prior: bool) -> f64 {
    let prior = if with_prior {
        prior_forward_macs(c, b, n_a, n_b)
    } else {
        0.0
    };
    let encoder = if c.variant.has_latent() {
        encoder_forward_macs(c, b, n_a + n_b)
    } else {
        0.0
    };
    decoder_forward_macs(c, b, n_a, n_b).total() + prior + encoder
}

/// `key=value` of a RESULT line, as a number.
fn field(line: &str, key: &str) -> Option<f64> {
    line.split_whitespace()
        .find_map(|t| t.strip_prefix(key)?.strip_prefix('=')?.parse().ok())
}

/// Runs `cmd` (one benchmark process), echoes and returns its RESULT line.
fn result_line(mut cmd: Command, what: &str) -> Option<String> {
    match cmd.stderr(Stdio::inherit()).output() {
        Ok(out) if out.status.success() => {
            let text = String::from_utf8_lossy(&out.stdout);
            let line = text.lines().find(|l| l.starts_with("RESULT"));
            match line {
                Some(l) => println!("  {l}"),
                None => eprintln!("  {what}: no RESULT line in\n{text}"),
            }
            line.map(str::to_string)
        }
        other => {
            eprintln!("  {what} failed: {other:?}");
            None
        }
    }
}

/// The python that runs the torch side: `TAXPOSED_TORCH_PYTHON`, else `/work/torchenv/bin/python`
/// where it exists, else `python3`.
fn torch_python() -> String {
    std::env::var("TAXPOSED_TORCH_PYTHON").unwrap_or_else(|_| {
        let env = "/work/torchenv/bin/python";
        if Path::new(env).exists() {
            env
        } else {
            "python3"
        }
        .to_string()
    })
}

/// `torch.__version__` from `python`, or `None` where `import torch` fails.
fn torch_version(python: &str) -> Option<String> {
    let out = Command::new(python)
        .args(["-c", "import torch; print(torch.__version__)"])
        .stderr(Stdio::null())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Median of `v` as text with the values it came from, or `n/a`.
fn median_of(v: &[f64], unit: &str) -> (Option<f64>, String) {
    if v.is_empty() {
        return (None, "n/a".into());
    }
    let each: Vec<String> = v.iter().map(|x| format!("{x:.1}")).collect();
    let m = median(v.to_vec());
    (Some(m), format!("{m:.1}{unit} ({})", each.join("/")))
}

/// `vs-torch`: our decoder cases and their PyTorch twins for `cfg_name`, three rounds
/// interleaved (ours first in rounds 1 and 3, torch first in round 2), every run in its own
/// process at the same thread count (`RAYON_NUM_THREADS`, default 1, passed to torch as
/// `--threads`). Each round starts with the one-thread f32 gemm peak through burn (and
/// through torch, for reference). Both sides read the same sizes: the configuration is written
/// to a JSON file for the torch side.
fn vs_torch(cfg_name: &str) {
    let cfg = config(cfg_name);
    let python = torch_python();
    let Some(version) = torch_version(&python) else {
        println!(
            "vs-torch: `{python} -c 'import torch'` failed; install PyTorch with `python3 -m venv venv-torch && venv-torch/bin/pip install torch numpy`, then set TAXPOSED_TORCH_PYTHON=$PWD/venv-torch/bin/python"
        );
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let equi = cfg.vector_neurons.is_some();
    let script = if equi {
        root.join("benches/torch_equi.py")
    } else {
        root.join("../shared/bench/torch_reference.py")
    };
    let gemm_script = root.join("benches/torch_equi.py");
    for s in [&script, &gemm_script] {
        if !s.exists() {
            println!("vs-torch: {} not found", s.display());
            return;
        }
    }
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "1".into());
    let nthreads: f64 = threads.parse().unwrap_or(1.0);
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg_path = dir.path().join("config.json");
    std::fs::write(
        &cfg_path,
        serde_json::to_string_pretty(&cfg).expect("config to JSON"),
    )
    .expect("write config");
    let exe = std::env::current_exe().expect("own path");
    let n = cfg.points_action;
    // (our case, torch mode, batch)
    let cases = [
        ("decoder-train", "train", 8usize),
        ("decoder-infer", "infer", 16),
    ];
    const GEMM_N: usize = 1024;
    const ROUNDS: usize = 3;
    println!(
        "vs-torch {}: decoder B = 8 train / B = 16 infer, N = {n} points per object, {threads} thread(s), {ROUNDS} interleaved rounds; {python} (torch {version}), {}",
        cfg.name,
        script.display()
    );

    let ours_cmd = |case: &str, arg: usize, threads: &str| {
        let mut c = Command::new(&exe);
        c.args(["case", case, cfg_name, &arg.to_string()])
            .env("RAYON_NUM_THREADS", threads);
        c
    };
    let torch_cmd = |mode: &str, batch: usize| {
        let mut c = Command::new(&python);
        c.arg(&script)
            .args([
                "--mode",
                mode,
                "--batch",
                &batch.to_string(),
                "--threads",
                &threads,
            ])
            .args(["--warmup", "2", "--runs", "7"])
            .env("OMP_NUM_THREADS", &threads)
            .env("MKL_NUM_THREADS", &threads);
        if equi {
            c.arg("--config").arg(&cfg_path);
        } else {
            let list = |v: &[usize]| v.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
            let d = cfg.decoder_in_dims().to_string();
            c.args([
                "--points",
                &n.to_string(),
                "--width",
                &cfg.width.to_string(),
            ])
            .args([
                "--edge",
                &list(&cfg.edge_channels),
                "--ff",
                &cfg.ff.to_string(),
            ])
            .args([
                "--head",
                &list(&cfg.head_hidden),
                "--heads",
                &cfg.heads.to_string(),
            ])
            .args(["--k", &cfg.k.to_string(), "--in-dims", &d]);
        }
        c
    };

    let mut gemm = [Vec::new(), Vec::new()]; // ms: [burn, torch]
    let mut times = vec![[Vec::new(), Vec::new()]; cases.len()]; // ms: [ours, torch]
    let mut params = [None, None];
    for round in 0..ROUNDS {
        println!("round {}/{ROUNDS}", round + 1);
        let burn_gemm = result_line(ours_cmd("gemm-peak", GEMM_N, "1"), "burn gemm");
        let mut tg = Command::new(&python);
        tg.arg(&gemm_script)
            .args([
                "--mode",
                "gemm",
                "--gemm-n",
                &GEMM_N.to_string(),
                "--threads",
                "1",
            ])
            .env("OMP_NUM_THREADS", "1");
        let torch_gemm = result_line(tg, "torch gemm");
        for (side, line) in [burn_gemm, torch_gemm].into_iter().enumerate() {
            gemm[side].extend(line.and_then(|l| field(&l, "median_ms")));
        }
        for (i, &(case, mode, batch)) in cases.iter().enumerate() {
            let torch_first = round % 2 == 1;
            for side in [usize::from(torch_first), usize::from(!torch_first)] {
                let line = if side == 0 {
                    result_line(ours_cmd(case, batch, &threads), case)
                } else {
                    result_line(torch_cmd(mode, batch), &format!("torch {mode}"))
                };
                if let Some(l) = line {
                    times[i][side].extend(field(&l, "median_ms"));
                    params[side] = params[side].or(field(&l, "params"));
                }
            }
        }
    }

    let gflops = |macs: f64, ms: f64| 2.0 * macs / (ms * 1e6);
    let gemm_macs = (GEMM_N as f64).powi(3);
    println!(
        "summary: median of the {ROUNDS} rounds' medians; GFLOP/s = 2 × multiply-adds (counted analytically from the configuration: matmuls, linear layers, VN/edge mixes, kNN distances, attention QKᵀ and AV) / time; train = 3 × forward"
    );
    let (burn_peak_ms, burn_text) = median_of(&gemm[0], " ms");
    let (torch_peak_ms, torch_text) = median_of(&gemm[1], " ms");
    let peak = burn_peak_ms.map(|ms| gflops(gemm_macs, ms));
    let fmt_rate = |r: Option<f64>| r.map_or("n/a".to_string(), |r| format!("{r:.1}"));
    println!(
        "gemm peak, f32 {GEMM_N}×{GEMM_N}×{GEMM_N}, 1 thread: burn {} GFLOP/s [{burn_text}], torch {} GFLOP/s [{torch_text}]",
        fmt_rate(peak),
        fmt_rate(torch_peak_ms.map(|ms| gflops(gemm_macs, ms))),
    );
    println!(
        "{:<14} {:>3} {:>10}  {:<26} {:<26} {:>10} {:>10} {:>10} {:>9} {:>9}",
        "case",
        "B",
        "GMAC/step",
        "ours ms",
        "torch ms",
        "ours/torch",
        "ours GF/s",
        "torch GF/s",
        "ours %pk",
        "torch %pk"
    );
    for (i, &(case, mode, batch)) in cases.iter().enumerate() {
        let fwd = decoder_forward_macs(&cfg, batch, n, n);
        let macs = if mode == "train" { 3.0 } else { 1.0 } * fwd.total();
        let (ours, ours_text) = median_of(&times[i][0], "");
        let (torch, torch_text) = median_of(&times[i][1], "");
        let rate = |ms: Option<f64>| ms.map(|ms| gflops(macs, ms));
        let pct = |r: Option<f64>| match (r, peak) {
            (Some(r), Some(p)) => format!("{:.0}%", 100.0 * r / (p * nthreads)),
            _ => "n/a".into(),
        };
        let ratio = match (ours, torch) {
            (Some(o), Some(t)) => format!("{:.2}", o / t),
            _ => "n/a".into(),
        };
        println!(
            "{case:<14} {batch:>3} {:>10.3}  {ours_text:<26} {torch_text:<26} {ratio:>10} {:>10} {:>10} {:>9} {:>9}",
            macs / 1e9,
            fmt_rate(rate(ours)),
            fmt_rate(rate(torch)),
            pct(rate(ours)),
            pct(rate(torch)),
        );
        println!(
            "{:<14}     forward GMAC: embeddings {:.3}, transformers {:.3}, heads + correspondences {:.3}",
            "",
            fwd.embeddings / 1e9,
            fwd.transformers / 1e9,
            fwd.heads / 1e9
        );
    }
    let p = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.0}"));
    println!(
        "params: ours {}, torch {}{} (%pk: against the burn gemm peak × {threads} thread(s))",
        p(params[0]),
        p(params[1]),
        match params {
            [Some(a), Some(b)] if a == b => " (equal)",
            [Some(_), Some(_)] if !equi => {
                " (differ: torch_reference.py's transformer layers lack our two final LayerNorms, \
                 and burn's num_params counts the BatchNorm running statistics)"
            }
            [Some(_), Some(_)] => " (DIFFERENT)",
            _ => "",
        }
    );
}
