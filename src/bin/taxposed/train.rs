//! `taxposed train`: parse the flags, resolve the configuration, call `taxposed::train::run`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use taxposed::model::{ModelConfig, Variant};
use taxposed::sim::MugPose;
use taxposed::train::run::{run, RunOptions};
use taxposed::train::schedule::TrainConfig;

/// Arguments of `taxposed train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Model configuration: a preset (`cpu-small`, `cpu-equi`, `paper`, `tiny`, `tiny-equi`), optionally with a variant
    /// suffix (`-uniform`: uniform prior, `-taxpose`: the TAX-Pose baseline), or a JSON file.
    #[arg(long, default_value = "cpu-small")]
    pub config: String,
    /// Output directory: checkpoints, `train.jsonl`, final `taxposed.bpk` + `.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the newest checkpoint in --out (starts fresh if there is none).
    #[arg(long)]
    pub resume: bool,
    /// Seed of everything random (initialisation, data, Gumbel noise).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Total optimiser steps (on --resume: a new total; default: the checkpoint's).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Write a Rerun recording of the loss curves and prior snapshots here.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Also draw examples from the demos of these episode files (.mcap, .npz).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Share of examples from --data.
    #[arg(long, default_value_t = 0.5)]
    pub data_share: f64,
    /// Examples per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Adam learning rate (the peak, with --lr-final / --warmup-steps).
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Learning rate at the last step: cosine decay from --lr after the warm-up (default:
    /// constant --lr).
    #[arg(long)]
    pub lr_final: Option<f64>,
    /// Steps of linear warm-up from --lr / 10.
    #[arg(long, default_value_t = 0)]
    pub warmup_steps: u64,
    /// Global gradient-norm clip.
    #[arg(long, default_value_t = 1e-3)]
    pub clip: f64,
    /// Weight of KL(q(z|Y) ‖ uniform) (the reference: 1).
    #[arg(long, default_value_t = 1.0)]
    pub kl_weight: f64,
    /// Steps over which the KL weight rises from 0 to --kl-weight (KL annealing).
    #[arg(long, default_value_t = 0)]
    pub kl_warmup_steps: u64,
    /// Steps of stage 1 (default: half of --steps).
    #[arg(long)]
    pub stage1_steps: Option<u64>,
    /// Racks per training scene.
    #[arg(long, default_value_t = 2)]
    pub racks: usize,
    /// A mixed-rack training set, e.g. `1,2,3`: each batch draws its rack count from the list,
    /// at the anchor density of a --racks scene (default: every scene has --racks racks).
    #[arg(long, value_delimiter = ',')]
    pub rack_mix: Vec<usize>,
    /// How sim examples pose the mug in X: `arbitrary` (a uniform rotation, the paper's
    /// augmentation) or `upright` (standing on the table at a random yaw).
    #[arg(long, default_value = "arbitrary")]
    pub mug_pose: MugPose,
    /// Rotation curriculum: over the first N steps the mug's axis (arbitrary pose) tilts at
    /// most 180°·step/N from upright, then any rotation (0: none).
    #[arg(long, default_value_t = 0)]
    pub tilt_curriculum_steps: u64,
    /// Share of sim examples, in [0, 1], whose mug cloud is what the episodes' four depth
    /// cameras see of the mug in its X pose, instead of the paper's whole-surface samples under
    /// a random plane occlusion (0: the paper's only).
    #[arg(long, default_value_t = 0.0)]
    pub camera_views: f64,
    /// Share of those camera-view examples, in [0, 1], with the mug standing upright in X (the
    /// others posed by --mug-pose).
    #[arg(long, default_value_t = 0.0)]
    pub camera_upright: f64,
    /// Start from these weights (`.bpk`, trained with the same --config) instead of a random
    /// initialisation: fine-tuning, with a fresh optimiser and schedule.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Seconds between checkpoints.
    #[arg(long, default_value_t = 300.0)]
    pub checkpoint_every_s: f64,
    /// Steps between log records.
    #[arg(long, default_value_t = 10)]
    pub log_every: u64,
    /// Steps between prior snapshots on the fixed scene (0: none).
    #[arg(long, default_value_t = 200)]
    pub snapshot_every: u64,
    /// Data producer threads.
    #[arg(long, default_value_t = 2)]
    pub producers: usize,
    /// Split each batch into this many shards, each shard's forward and backward on its own
    /// core (data-parallel; set `RAYON_NUM_THREADS` to the same count). 1: one core.
    #[arg(long, default_value_t = 1)]
    pub shards: usize,
    /// Stop with a checkpoint after this many minutes (resume later with --resume).
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

/// A preset name (with an optional `-uniform` / `-taxpose` suffix) or a JSON file.
pub fn resolve_config(name: &str) -> anyhow::Result<ModelConfig> {
    let path = std::path::Path::new(name);
    if name.ends_with(".json") || path.is_file() {
        let text = std::fs::read_to_string(path).with_context(|| format!("--config {name}"))?;
        let config: ModelConfig = serde_json::from_str(&text)
            .with_context(|| format!("--config {name}: not a model configuration"))?;
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("--config {name}: {e}"))?;
        return Ok(config);
    }
    // The refiners are TAX-Poses by construction (no latent): no variant suffix.
    if name == "cpu-refine" {
        return Ok(ModelConfig::cpu_refine());
    }
    if name == "cpu-refine-placed" {
        return Ok(ModelConfig::cpu_refine_placed());
    }
    let (base, variant) = if let Some(b) = name.strip_suffix("-uniform") {
        (b, Variant::UniformPrior)
    } else if let Some(b) = name.strip_suffix("-taxpose") {
        (b, Variant::TaxPose)
    } else {
        (name, Variant::LearnedPrior)
    };
    let mut config = match base {
        "cpu-small" | "cpu-default" | "cpu" => ModelConfig::cpu_default(),
        "cpu-equi" => ModelConfig::cpu_equi(),
        "paper" => ModelConfig::paper(),
        "tiny" => ModelConfig::tiny(),
        "tiny-equi" => ModelConfig::tiny_equi(),
        other => anyhow::bail!(
            "--config {other}: unknown preset (cpu-small, cpu-equi, cpu-refine, cpu-refine-placed, paper, tiny, tiny-equi, each optionally with -uniform or -taxpose, or a .json file)"
        ),
    };
    if variant != Variant::LearnedPrior {
        config.name = format!("{}-{}", config.name, name.rsplit('-').next().unwrap_or(""));
    }
    Ok(config.with_variant_set(variant))
}

pub fn run_train(args: TrainArgs) -> anyhow::Result<ExitCode> {
    let model_config = resolve_config(&args.config)?;
    let steps = args.steps.unwrap_or(4000);
    let mut train = TrainConfig::cpu_default(steps);
    train.stage1_steps = args.stage1_steps.unwrap_or(steps / 2);
    train.batch_size = args.batch;
    train.learning_rate = args.lr;
    train.final_learning_rate = args.lr_final;
    train.warmup_steps = args.warmup_steps;
    train.clip_norm = args.clip;
    train.kl_weight = args.kl_weight;
    train.kl_warmup_steps = args.kl_warmup_steps;
    train.racks = args.racks;
    train.rack_mix = args.rack_mix.clone();
    train.mug_pose = args.mug_pose;
    train.tilt_curriculum_steps = args.tilt_curriculum_steps;
    train.camera_view_share = args.camera_views;
    train.camera_upright_share = args.camera_upright;
    train.init_weights = args.init.clone();
    train.data_dir = args.data.clone();
    train.episode_share = args.data_share;
    train.checkpoint_every_s = args.checkpoint_every_s;
    train.log_every = args.log_every;
    train.snapshot_every = args.snapshot_every;
    train.producers = args.producers;
    train.shards = args.shards;
    let opts = RunOptions {
        model_config,
        train,
        out: args.out.clone(),
        resume: args.resume,
        steps_override: args.steps,
        seed: args.seed,
        save: args.save.clone(),
        time_limit_s: args.time_limit_min.map(|m| m * 60.0),
        quiet: args.quiet,
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let summary = run(&opts).with_context(|| format!("train --out {}", args.out.display()))?;
    eprintln!(
        "trained {} ({}) to step {}/{} in {:.0} s this session ({:.0} s in all); waited for data on {} of {} steps ({:.1} s); weights: {}",
        summary.config,
        summary.variant,
        summary.steps_done,
        summary.steps_planned,
        summary.session_wall_s,
        summary.elapsed_s,
        summary.data_wait.waited_batches,
        summary.data_wait.batches,
        summary.data_wait.wait_s,
        summary.weights.display()
    );
    Ok(ExitCode::SUCCESS)
}
