//! The training loop of `taxposed train`: batches from the pipeline, the loss of the stage,
//! backward, global-norm clipping, Adam; logs, snapshots, checkpoints, final weights.
//!
//! Resume is bit-for-bit: the batch and the Gumbel noise of step `s` come from
//! `step_seed(seed, s, ·)` only, and a checkpoint holds the exact f32 weights (BatchNorm
//! statistics included) and Adam state after `s` steps.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use burn::store::RecordError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::eval::metrics::{mass_per_rack, rack_regions_from_meshes, racks_of};
use crate::infer::Predictor;
use crate::model::sharded::{shard_batches, sharded_loss_and_grads, Shard};
use crate::model::training::{
    clip_global_norm, init_network, load_config, load_network, save_weights, LossValues,
    LossWeights, Stage,
};
use crate::model::{ModelConfig, ModelError, TaxPoseD, Variant};
use crate::sim::{episode_with_pose, SampleOptions, Split};
use crate::train::checkpoint::{Checkpoints, LogWindow, Manifest, CHECKPOINT_FORMAT, RNG_SCHEME};
use crate::train::data::{Demos, ExampleMaker};
use crate::train::log::{JsonlLog, LogRecord};
use crate::train::pipeline::{model_stream, step_seed, Pipeline, PipelineConfig, WaitStats};
use crate::train::progress::{Progress, ProgressLine};
use crate::train::recording::{PriorSnapshot, SnapshotLog, TrainRecording};
use crate::train::schedule::TrainConfig;

/// File stem of the final weights in the output directory (`taxposed.bpk` + `taxposed.json`).
pub const WEIGHTS_STEM: &str = "taxposed";
/// Seed of the fixed (training-split) scene the prior snapshots are taken on.
pub const SNAPSHOT_SCENE_SEED: u64 = 0;

/// Errors of a training run; each names what and where.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Checkpoint read/write.
    #[error(transparent)]
    Checkpoint(#[from] crate::train::checkpoint::CheckpointError),
    /// Training log.
    #[error(transparent)]
    Log(#[from] crate::train::log::LogError),
    /// Training recording.
    #[error(transparent)]
    Recording(#[from] crate::train::recording::RecordingError),
    /// Data pipeline.
    #[error(transparent)]
    Pipeline(#[from] crate::train::pipeline::PipelineError),
    /// Episode files of `--data`.
    #[error(transparent)]
    Data(#[from] crate::train::data::DataError),
    /// The model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The sim (snapshot scene).
    #[error("sim: {0}")]
    Sim(#[from] crate::sim::SimError),
    /// The loss or the gradients stopped being finite.
    #[error("step {step}: the loss is not finite ({losses}); stopping without saving this state")]
    NonFinite {
        /// The step.
        step: u64,
        /// The loss terms.
        losses: String,
    },
    /// The run cannot start as asked.
    #[error("{0}")]
    Setup(String),
    /// A file outside the checkpoints.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// What `taxposed train` asked for, resolved.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The model to train (ignored on resume: the checkpoint's is used).
    pub model_config: ModelConfig,
    /// The schedule (ignored on resume except `steps_override`).
    pub train: TrainConfig,
    /// Output directory.
    pub out: PathBuf,
    /// Continue from the newest checkpoint in `out` (starts fresh when there is none).
    pub resume: bool,
    /// With `resume`: a new total step count.
    pub steps_override: Option<u64>,
    /// The run's seed (must match the checkpoint's on resume).
    pub seed: u64,
    /// Write the Rerun training recording here.
    pub save: Option<PathBuf>,
    /// Stop (with a checkpoint and weights) after this many seconds of this session.
    pub time_limit_s: Option<f64>,
    /// No progress output.
    pub quiet: bool,
    /// The command line, recorded in the summary.
    pub command_line: String,
}

/// What a run did (`OUT/train_summary.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSummary {
    /// The command line of the last session.
    pub command_line: String,
    /// Model configuration name.
    pub config: String,
    /// Variant.
    pub variant: String,
    /// The seed.
    pub seed: u64,
    /// Steps completed in total.
    pub steps_done: u64,
    /// Steps planned.
    pub steps_planned: u64,
    /// Steps of stage 1.
    pub stage1_steps: u64,
    /// Step this session started at (0 unless resumed).
    pub session_start_step: u64,
    /// Whether the session stopped at its time limit before `steps_planned`.
    pub stopped_at_time_limit: bool,
    /// Training wall time across all sessions, seconds.
    pub elapsed_s: f64,
    /// This session's wall time, seconds.
    pub session_wall_s: f64,
    /// This session's data wait statistics.
    pub data_wait: WaitStatsJson,
    /// The final weights (`.bpk`; config beside it as `.json`).
    pub weights: PathBuf,
    /// Mean loss terms of the last logged window.
    pub last_losses: std::collections::BTreeMap<String, f64>,
    /// The training configuration.
    pub train_config: TrainConfig,
}

/// [`WaitStats`] as JSON.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct WaitStatsJson {
    /// Batches taken.
    pub batches: u64,
    /// Batches the loop had to wait for.
    pub waited_batches: u64,
    /// Total seconds waited.
    pub wait_s: f64,
    /// Longest wait, seconds.
    pub max_wait_s: f64,
}

impl From<WaitStats> for WaitStatsJson {
    fn from(w: WaitStats) -> Self {
        Self {
            batches: w.batches,
            waited_batches: w.waited_batches,
            wait_s: w.wait_s,
            max_wait_s: w.max_wait_s,
        }
    }
}

fn loss_pairs(v: &LossValues) -> Vec<(String, f64)> {
    vec![
        ("total".into(), v.total),
        ("displacement".into(), v.displacement),
        ("direct".into(), v.direct),
        ("consistency".into(), v.consistency),
        ("kl_uniform".into(), v.kl_uniform),
        ("jsd".into(), v.jsd),
    ]
}

/// Running mean of the loss terms over a log window.
#[derive(Default)]
struct Window {
    sum: Vec<(String, f64)>,
    /// Steps in the window (including those before a resume).
    steps: u64,
    /// Steps of the window timed in this session.
    timed_steps: u64,
    started: Option<Instant>,
}

impl Window {
    fn add(&mut self, v: &LossValues) {
        let pairs = loss_pairs(v);
        if self.sum.is_empty() {
            self.sum = pairs;
        } else {
            for (s, (_, x)) in self.sum.iter_mut().zip(pairs) {
                s.1 += x;
            }
        }
        self.steps += 1;
        self.timed_steps += 1;
    }

    fn means(&self) -> Vec<(String, f64)> {
        let n = self.steps.max(1) as f64;
        self.sum.iter().map(|(k, v)| (k.clone(), v / n)).collect()
    }
}

/// The loss terms the progress line shows: the total, the displacement, and the JSD in stage 2.
fn shown_losses(means: &[(String, f64)], stage: u8) -> Vec<(String, f64)> {
    means
        .iter()
        .filter(|(k, _)| k == "total" || k == "displacement" || (k == "jsd" && stage == 2))
        .cloned()
        .collect()
}

fn adam(train: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(train.adam_epsilon).init()
}

fn stage_enum(stage: u8) -> Stage {
    if stage >= 2 {
        Stage::Prior
    } else {
        Stage::Posterior
    }
}

struct State {
    model: TaxPoseD,
    optim: ModuleOptimizer,
    config: ModelConfig,
    train: TrainConfig,
    step: u64,
    elapsed_before_s: f64,
    wait_before_s: f64,
    window: LogWindow,
}

/// One configuration stored in a checkpoint's manifest; the error names the directory and `what`.
fn from_manifest<T: serde::de::DeserializeOwned>(
    value: &serde_json::Value,
    what: &str,
    dir: &Path,
) -> Result<T, TrainError> {
    serde_json::from_value(value.clone())
        .map_err(|e| TrainError::Setup(format!("{}: {what} in the manifest: {e}", dir.display())))
}

/// Load a checkpoint directory as `train --resume` does: the model and training configs from
/// its manifest, the network weights (`model.bpk` + `model.json`) and the optimiser state
/// (`optim.bpk`). Every failure names the file.
fn resume_state(manifest: &Manifest, dir: &Path, device: &Device) -> Result<State, TrainError> {
    let config: ModelConfig = from_manifest(&manifest.model_config, "model config", dir)?;
    let train: TrainConfig = from_manifest(&manifest.train_config, "train config", dir)?;
    let model = load_network(&config, &dir.join("model"), device)?;
    let optim_path = dir.join("optim.bpk");
    // burn-optim panics on a record whose tensors lack parameter ids (found by fuzzing).
    let loaded = crate::panic_guard::catch_quietly(|| adam(&train).load(&optim_path))
        .unwrap_or_else(|| Err(RecordError::Io("a tensor without a parameter id".into())));
    let optim = loaded.map_err(|e| {
        TrainError::Setup(format!(
            "{}: optimizer state does not load: {e}",
            optim_path.display()
        ))
    })?;
    Ok(State {
        model,
        optim,
        config,
        train,
        step: manifest.step,
        elapsed_before_s: manifest.elapsed_s,
        wait_before_s: manifest.data_wait_s,
        window: manifest.log_window.clone().unwrap_or_default(),
    })
}

/// The reader behind `train --resume`: find the newest complete checkpoint under `root` (its
/// `latest.json`) and load it, weights and optimiser state included. Returns its step, or `None`
/// when `root` holds no checkpoint. (`train` itself also checks the seed and continues the run;
/// this is the part that reads files, for the fuzz target and tests.)
pub fn load_latest_checkpoint(root: &Path, device: &Device) -> Result<Option<u64>, TrainError> {
    let checkpoints = Checkpoints::new(root, 1);
    match checkpoints.latest()? {
        Some((manifest, dir)) => Ok(Some(resume_state(&manifest, &dir, device)?.step)),
        None => Ok(None),
    }
}

fn setup(
    opts: &RunOptions,
    checkpoints: &Checkpoints,
    device: &Device,
) -> Result<State, TrainError> {
    let latest = checkpoints.latest()?;
    match (opts.resume, latest) {
        (true, Some((manifest, dir))) => {
            if manifest.seed != opts.seed {
                return Err(TrainError::Setup(format!(
                    "{}: the checkpoint was made with --seed {}, not {}; resume with the same seed",
                    dir.display(),
                    manifest.seed,
                    opts.seed
                )));
            }
            let mut state = resume_state(&manifest, &dir, device)?;
            if let Some(steps) = opts.steps_override {
                state.train.steps = steps;
            }
            Ok(state)
        }
        (false, Some((manifest, dir))) => Err(TrainError::Setup(format!(
            "{} already holds a run (checkpoint at step {}); pass --resume to continue it or choose another --out",
            dir.display(),
            manifest.step
        ))),
        (_, None) => {
            check_fresh_configs(opts)?;
            let model = match &opts.train.init_weights {
                Some(init) => init_from_weights(&opts.model_config, init, device)?,
                None => init_network(&opts.model_config, opts.seed, device),
            };
            Ok(State {
                model,
                optim: adam(&opts.train),
                config: opts.model_config.clone(),
                train: opts.train.clone(),
                step: 0,
                elapsed_before_s: 0.0,
                wait_before_s: 0.0,
                window: LogWindow::default(),
            })
        }
    }
}

/// The network of `config` with the weights at `init` (`.bpk`, its `.json` config beside it),
/// which must have been trained with the same network ([`ModelConfig::same_network_as`]: the
/// loss recipe may differ).
fn init_from_weights(
    config: &ModelConfig,
    init: &Path,
    device: &Device,
) -> Result<TaxPoseD, TrainError> {
    let trained_with = load_config(init)?;
    if !config.same_network_as(&trained_with) {
        return Err(TrainError::Setup(format!(
            "--init {}: the network of these weights ({} {}) differs from the one asked for ({} {}); pass the --config they were trained with",
            init.display(),
            trained_with.name,
            trained_with.variant.as_str(),
            config.name,
            config.variant.as_str(),
        )));
    }
    Ok(load_network(config, init, device)?)
}

fn save_checkpoint(
    checkpoints: &Checkpoints,
    state: &State,
    window: &Window,
    seed: u64,
    elapsed_s: f64,
    wait_s: f64,
) -> Result<PathBuf, TrainError> {
    let learned = state.config.variant == Variant::LearnedPrior;
    let manifest = Manifest {
        format: CHECKPOINT_FORMAT.into(),
        step: state.step,
        stage: state.train.stage_of(state.step, learned),
        seed,
        rng: RNG_SCHEME.into(),
        model_config: serde_json::to_value(&state.config).expect("plain config"),
        train_config: serde_json::to_value(&state.train).expect("plain config"),
        elapsed_s,
        data_wait_s: wait_s,
        files: vec!["model.bpk".into(), "model.json".into(), "optim.bpk".into()],
        log_window: Some(LogWindow {
            sums: window.sum.clone(),
            steps: window.steps,
        }),
    };
    Ok(
        checkpoints.save(&manifest, |dir: &Path| -> Result<(), String> {
            save_weights(&state.model, &state.config, &dir.join("model"))
                .map_err(|e| e.to_string())?;
            state
                .optim
                .save(dir.join("optim.bpk"))
                .map_err(|e| format!("optimizer state: {e}"))
        })?,
    )
}

/// The prior on the snapshot scene: (points, probabilities, mass per rack).
fn snapshot(
    model: &TaxPoseD,
    config: &ModelConfig,
    scene: &crate::episode::Episode,
    step: u64,
) -> Result<Option<PriorSnapshot>, TrainError> {
    if config.variant != Variant::LearnedPrior {
        return Ok(None);
    }
    let predictor = Predictor::from_network(model.clone(), config.clone());
    let p = predictor.predict(&scene.observation, 1, 0)?;
    let racks = racks_of(&scene.targets);
    let regions = rack_regions_from_meshes(&scene.meshes.anchor);
    let mass = mass_per_rack(&p.anchor_points_m, &p.prior_anchor, &regions, &racks);
    Ok(Some(PriorSnapshot {
        step,
        action_points_m: p.action_points_m.iter().map(|q| [q.x, q.y, q.z]).collect(),
        prior_action: p.prior_action,
        anchor_points_m: p.anchor_points_m.iter().map(|q| [q.x, q.y, q.z]).collect(),
        prior_anchor: p.prior_anchor,
        mass_per_rack: racks.into_iter().zip(mass).collect(),
    }))
}

/// The model and training configurations of a fresh run (a resumed one takes its checkpoint's).
fn check_fresh_configs(opts: &RunOptions) -> Result<(), TrainError> {
    opts.model_config
        .validate()
        .map_err(ModelError::InvalidConfig)?;
    opts.train
        .validate()
        .map_err(|e| TrainError::Setup(format!("training config: {e}")))
}

/// Runs (or resumes) a training run to its last step or its time limit.
pub fn run(opts: &RunOptions) -> Result<RunSummary, TrainError> {
    let session_start = Instant::now();
    // Where `--out` does not exist yet there is no checkpoint to resume, so the run is a fresh one
    // and its configuration is checked before anything is created: a rejected flag leaves no
    // directory behind. (`setup` checks it again; a resumed run takes the checkpoint's.)
    if !opts.out.exists() {
        check_fresh_configs(opts)?;
    }
    std::fs::create_dir_all(&opts.out).map_err(|source| TrainError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let checkpoints = Checkpoints::new(opts.out.join("checkpoints"), 2);
    let device = Device::flex().autodiff();
    let mut state = setup(opts, &checkpoints, &device)?;
    let seed = opts.seed;
    let start_step = state.step;
    let total = state.train.steps;
    let learned = state.config.variant == Variant::LearnedPrior;

    let (mut log, kept) = if start_step > 0 {
        JsonlLog::resume(&opts.out.join("train.jsonl"), start_step)?
    } else {
        (JsonlLog::create(&opts.out.join("train.jsonl"))?, Vec::new())
    };
    let snapshots_on = state.train.snapshot_every > 0 && learned;
    let (mut snap_log, kept_snaps) = if snapshots_on {
        let (l, k) = SnapshotLog::open(&opts.out.join("prior_snapshots.jsonl"), start_step)?;
        (Some(l), k)
    } else {
        (None, Vec::new())
    };
    let recording = match &opts.save {
        Some(path) => {
            let rec =
                TrainRecording::create(path, &format!("train-{}-seed{seed}", state.config.name))?;
            for r in &kept {
                rec.log_record(r)?;
            }
            for s in &kept_snaps {
                rec.log_snapshot(s)?;
            }
            Some(rec)
        }
        None => None,
    };
    let scene = if snapshots_on {
        Some(episode_with_pose(
            state.train.racks,
            SNAPSHOT_SCENE_SEED,
            Split::Train,
            state.train.mug_pose,
        )?)
    } else {
        None
    };

    let demos = match &state.train.data_dir {
        Some(dir) if state.config.refine_crop.is_some() => {
            return Err(crate::train::data::DataError::RefinerData { path: dir.clone() }.into())
        }
        Some(dir) => Some(Arc::new(Demos::load(dir)?)),
        None => None,
    };
    let maker = ExampleMaker {
        sim: SampleOptions {
            racks: state.train.racks,
            points_action: state.config.points_action,
            points_anchor: state.config.points_anchor,
            augment: true,
            mug_pose: state.train.mug_pose,
            max_tilt_rad: None,
            crop: state.config.refine_crop,
            camera_view_share: state.train.camera_view_share,
            camera_upright_share: state.train.camera_upright_share,
        },
        demos,
        episode_share: state.train.episode_share,
        rack_mix: state.train.rack_mix.clone(),
    };
    let batch_size = state.train.batch_size;
    let mut pipeline = Pipeline::start(
        seed,
        start_step,
        total,
        PipelineConfig {
            producers: state.train.producers,
            queue_batches: state.train.queue_batches,
        },
        {
            let schedule = state.train.clone();
            move |step, rng| {
                Ok::<_, String>(maker.batch_with_max_tilt(
                    batch_size,
                    schedule.max_tilt_at(step),
                    rng,
                ))
            }
        },
    )?;

    let progress = Progress::new(total, start_step, opts.quiet);
    if start_step > 0 {
        progress.println(&format!("resuming at step {start_step} of {total}"));
    }
    let mut window = Window {
        sum: state.window.sums.clone(),
        steps: state.window.steps,
        timed_steps: 0,
        started: Some(Instant::now()),
    };
    let mut last_wait = WaitStats::default();
    let mut last_checkpoint = Instant::now();
    let mut last_losses = Vec::new();
    let mut stopped_at_limit = false;
    let elapsed = |before: f64| before + session_start.elapsed().as_secs_f64();

    while let Some(next) = pipeline.next_batch() {
        let (step, examples) = next?;
        debug_assert_eq!(step, state.step);
        let stage = state.train.stage_of(step, learned);
        let mut weights = LossWeights::for_stage(state.config.variant, stage_enum(stage));
        weights.kl_uniform *= state.train.kl_weight_at(step);
        let batches = shard_batches(&examples, &state.config, &device, state.train.shards)?;
        let mut rngs: Vec<ChaCha8Rng> = (0..batches.len())
            .map(|i| ChaCha8Rng::seed_from_u64(step_seed(seed, step, model_stream(i))))
            .collect();
        let mut shards: Vec<Shard<'_>> = batches
            .iter()
            .zip(rngs.iter_mut())
            .map(|(batch, rng)| Shard { batch, rng })
            .collect();
        let (values, mut grads) =
            sharded_loss_and_grads(&state.model, &state.config, &mut shards, &weights);
        if !values.total.is_finite() {
            return Err(TrainError::NonFinite {
                step,
                losses: format!("{values:?}"),
            });
        }
        let grad_norm = clip_global_norm(&state.model, &mut grads, state.train.clip_norm);
        if !grad_norm.is_finite() {
            return Err(TrainError::NonFinite {
                step,
                losses: format!("gradient norm {grad_norm}"),
            });
        }
        let lr = state.train.learning_rate_at(step);
        state.model = state.optim.step(lr, state.model, grads);
        state.step = step + 1;
        window.add(&values);

        let stats = pipeline.stats();
        if state.step % state.train.log_every == 0 || state.step == total {
            let secs = window
                .started
                .map(|t| t.elapsed().as_secs_f64())
                .unwrap_or(0.0);
            let waited = stats.waited_batches - last_wait.waited_batches;
            let record = LogRecord {
                step,
                stage,
                losses: window.means().into_iter().collect(),
                lr,
                grad_norm,
                steps_per_s: window.timed_steps as f64 / secs.max(1e-9),
                data_waited_fraction: waited as f64 / window.timed_steps.max(1) as f64,
                data_wait_s: stats.wait_s - last_wait.wait_s,
                elapsed_s: elapsed(state.elapsed_before_s),
            };
            log.write(&record)?;
            if let Some(rec) = &recording {
                rec.log_record(&record)?;
            }
            last_losses = window.means();
            progress.update(
                &ProgressLine {
                    steps_done: state.step,
                    stage,
                    losses: &shown_losses(&last_losses, stage),
                    steps_per_s: record.steps_per_s,
                    data_waited_fraction: record.data_waited_fraction,
                },
                opts.quiet,
            );
            last_wait = stats;
            window = Window {
                started: Some(Instant::now()),
                ..Window::default()
            };
        }
        if let (Some(scene), true) = (&scene, state.step % state.train.snapshot_every.max(1) == 0) {
            if let Some(s) = snapshot(&state.model, &state.config, scene, step)? {
                if let Some(l) = &mut snap_log {
                    l.write(&s)?;
                }
                if let Some(rec) = &recording {
                    rec.log_snapshot(&s)?;
                }
            }
        }
        let limit_hit = opts
            .time_limit_s
            .is_some_and(|l| session_start.elapsed().as_secs_f64() >= l);
        if last_checkpoint.elapsed().as_secs_f64() >= state.train.checkpoint_every_s || limit_hit {
            save_checkpoint(
                &checkpoints,
                &state,
                &window,
                seed,
                elapsed(state.elapsed_before_s),
                state.wait_before_s + stats.wait_s,
            )?;
            last_checkpoint = Instant::now();
        }
        if limit_hit && state.step < total {
            stopped_at_limit = true;
            progress.println(&format!(
                "time limit reached at step {}; checkpoint written",
                state.step
            ));
            break;
        }
    }
    let stats = pipeline.stats();
    drop(pipeline);
    progress.finish();
    let elapsed_s = elapsed(state.elapsed_before_s);
    if !stopped_at_limit {
        save_checkpoint(
            &checkpoints,
            &state,
            &window,
            seed,
            elapsed_s,
            state.wait_before_s + stats.wait_s,
        )?;
    }
    let weights = opts.out.join(format!("{WEIGHTS_STEM}.bpk"));
    save_weights(&state.model, &state.config, &weights)?;
    if let Some(rec) = recording {
        rec.finish()?;
    }
    let summary = RunSummary {
        command_line: opts.command_line.clone(),
        config: state.config.name.clone(),
        variant: state.config.variant.as_str().into(),
        seed,
        steps_done: state.step,
        steps_planned: total,
        stage1_steps: state.train.stage1_steps,
        session_start_step: start_step,
        stopped_at_time_limit: stopped_at_limit,
        elapsed_s,
        session_wall_s: session_start.elapsed().as_secs_f64(),
        data_wait: stats.into(),
        weights,
        last_losses: last_losses.into_iter().collect(),
        train_config: state.train.clone(),
    };
    let json = serde_json::to_vec_pretty(&summary).expect("plain struct");
    crate::train::checkpoint::write_atomic(&opts.out.join("train_summary.json"), &json)?;
    Ok(summary)
}
