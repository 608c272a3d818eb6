//! The JSON report (`--report out.json`, contracts §2): everything a script needs to judge a run
//! without opening the recording. Fields that need ground truth are `null` where the episode has
//! none. Extensions beyond §2 (kept additive): `model_points`, per-episode `timing_ms`, the
//! top-level `errors` list of skipped inputs, `model_load`/`oracle`/`sweep` in the timings,
//! `samples[].push`, and the per-episode `sweep` object of `--sweep`.

use super::analysis::EpisodeAnalysis;
use super::sweep::{SweepAnalysis, SweptSide};
use crate::episode::Episode;
use crate::infer::Prediction;
use crate::ranking::Plausibility;
use nalgebra::Isometry3;
use serde::Serialize;

/// The format tag of this report version.
pub const FORMAT: &str = "taxposed.report/1";

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Always [`FORMAT`].
    pub format: &'static str,
    /// The model that made the predictions.
    pub model: ModelInfo,
    /// `--seed`: every episode is predicted with this seed.
    pub seed: u64,
    /// One entry per episode that was read and predicted, in input order.
    pub episodes: Vec<EpisodeReport>,
    /// Inputs that were skipped, with the reason (one line each).
    pub errors: Vec<InputError>,
    /// Wall time per stage, summed over episodes, milliseconds; `total` is the run's wall time.
    pub timing_ms: Timing,
}

/// Which model.
#[derive(Clone, Debug, Serialize)]
pub struct ModelInfo {
    /// Always `taxposed`.
    pub name: String,
    /// The config's name, e.g. `cpu-small`.
    pub config: String,
    /// SHA-256 of the weights file, `None` for randomly initialised weights.
    pub weights_sha256: Option<String>,
    /// burn backend, e.g. `flex`.
    pub backend: String,
    /// SHA-256 of the refinement network's weights, where the model has a refinement stage
    /// (omitted otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refiner_sha256: Option<String>,
}

/// An input that could not be used.
#[derive(Clone, Debug, Serialize)]
pub struct InputError {
    /// The path as given.
    pub source: String,
    /// One line: what and where.
    pub error: String,
}

/// Point counts.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Points {
    /// Action points.
    pub action: usize,
    /// Anchor points.
    pub anchor: usize,
}

/// One episode.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeReport {
    /// The file it came from.
    pub source: String,
    /// The episode's name.
    pub name: String,
    /// Points in the observation X.
    pub points: Points,
    /// Points the model saw (after downsampling).
    pub model_points: Points,
    /// The prior p(z|X).
    pub prior: PriorReport,
    /// The K samples in draw order.
    pub samples: Vec<SampleReport>,
    /// Sample indices, most plausible first by the observation-only ranking
    /// (`taxposed::ranking::RANKING`): the first is the one a robot would execute.
    pub ranking: Vec<usize>,
    /// Targets that at least one sample lands on (see `EpisodeAnalysis::targets_hit`). `null` without targets.
    pub coverage: Option<Coverage>,
    /// Per-stage time for this episode, milliseconds.
    pub timing_ms: Timing,
    /// The latent sweep (`--sweep`); omitted without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepReport>,
}

/// The latent sweep of one episode (`viz --sweep`).
#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    /// `anchor` or `both`.
    pub mode: &'static str,
    /// The one-line verdict: `decoder: …`, `prior: …`, `fine: …` or `not judged: …`.
    pub verdict: String,
    /// p_A held fixed while p_B sweeps.
    pub fixed_action: FixedLatent,
    /// p_B swept over every anchor point the model sees.
    pub anchor: SweptSideReport,
    /// p_B held fixed while p_A sweeps (`both` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fixed_anchor: Option<FixedLatent>,
    /// p_A swept over every action point (`both` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub action: Option<SweptSideReport>,
    /// Decoder + oracle wall time of the sweep, milliseconds.
    pub wall_ms: f64,
}

/// A latent point held fixed in the sweep.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FixedLatent {
    /// Index into the model's points of that object.
    pub index: usize,
    /// Its prior probability p(z|X).
    pub probability: f64,
    /// The point, world frame, metres.
    pub point: [f32; 3],
}

/// The figures of one swept side. The ones that need the oracle are `null` where it did not run.
#[derive(Clone, Debug, Serialize)]
pub struct SweptSideReport {
    /// `Σ_j p(z = j | X) · success(j)`.
    pub success_under_prior: Option<f64>,
    /// `max_j success(j)`: 1 when some latent hangs the mug.
    pub best_possible: Option<f64>,
    /// Latents whose placement hangs the mug.
    pub successes: usize,
    /// Names of the targets some latent hangs the mug on.
    pub targets_reachable: Vec<String>,
    /// The prior's mass on the latents that hang the mug on each target (`null` without targets).
    pub prior_mass_on_success: Option<Vec<TargetMass>>,
    /// One entry per swept point, in the model's point order.
    pub points: Vec<SweptPointReport>,
}

/// The outcome of decoding from one swept point.
#[derive(Clone, Debug, Serialize)]
pub struct SweptPointReport {
    /// Index into the model's points.
    pub index: usize,
    /// `hangs`, the failure's name, or `unjudged`.
    pub outcome: String,
    /// Nearest target's name.
    pub closest_target: Option<String>,
    /// Distance to the nearest target (ε_t), metres.
    pub translation_error_m: Option<f64>,
    /// ε_R to it, degrees.
    pub rotation_error_deg: Option<f64>,
}

impl SweptSideReport {
    fn new(episode: &Episode, side: &SweptSide) -> Self {
        let name = |t: usize| episode.targets[t].name.clone();
        Self {
            success_under_prior: side.success_under_prior,
            best_possible: side.best_possible,
            successes: side.successes(),
            targets_reachable: side.targets_reachable.iter().map(|&t| name(t)).collect(),
            prior_mass_on_success: (!episode.targets.is_empty()
                && side.success_under_prior.is_some())
            .then(|| {
                side.prior_mass_on_success
                    .iter()
                    .enumerate()
                    .map(|(t, &mass)| TargetMass {
                        target: name(t),
                        mass,
                    })
                    .collect()
            }),
            points: side
                .points
                .iter()
                .enumerate()
                .map(|(index, p)| SweptPointReport {
                    index,
                    outcome: p.outcome().to_owned(),
                    closest_target: p.closest.map(|(t, _)| name(t)),
                    translation_error_m: p.closest.map(|(_, e)| e.translation_m),
                    rotation_error_deg: p.closest.map(|(_, e)| e.rotation_deg),
                })
                .collect(),
        }
    }
}

impl SweepReport {
    /// The report of `sweep` (of `prediction` on `episode`).
    pub fn new(episode: &Episode, prediction: &Prediction, sweep: &SweepAnalysis) -> Self {
        let point = |pts: &[nalgebra::Point3<f32>], i: usize| {
            pts.get(i).map_or([f32::NAN; 3], |p| p.coords.into())
        };
        Self {
            mode: sweep.mode.as_str(),
            verdict: sweep.verdict_line(),
            fixed_action: FixedLatent {
                index: sweep.fixed_action.0,
                probability: sweep.fixed_action.1,
                point: point(&prediction.action_points_m, sweep.fixed_action.0),
            },
            anchor: SweptSideReport::new(episode, &sweep.anchor),
            fixed_anchor: sweep.fixed_anchor.map(|(index, probability)| FixedLatent {
                index,
                probability,
                point: point(&prediction.anchor_points_m, index),
            }),
            action: sweep
                .action
                .as_ref()
                .map(|a| SweptSideReport::new(episode, a)),
            wall_ms: sweep.wall_ms,
        }
    }
}

/// Summary of p(z|X).
#[derive(Clone, Debug, Serialize)]
pub struct PriorReport {
    /// Entropy of p(z_A|X), nats; `null` without a prior (TAX-Pose).
    pub action_entropy: Option<f64>,
    /// Entropy of p(z_B|X), nats.
    pub anchor_entropy: Option<f64>,
    /// p(z_B|X) mass per target; `null` without targets.
    pub target_mass: Option<Vec<TargetMass>>,
    /// p(z_B|X) mass per part of the model's anchor (its racks, found from the observed cloud
    /// alone), parts numbered by their lowest point index; `null` without a prior.
    pub part_mass: Option<Vec<f64>>,
    /// Samples whose p_B lies in each anchor part, in part order; `null` without a prior.
    pub samples_per_part: Option<Vec<usize>>,
}

/// Prior mass on one target.
#[derive(Clone, Debug, Serialize)]
pub struct TargetMass {
    /// Target name.
    pub target: String,
    /// Summed p(z_B|X) of the anchor points nearest this target.
    pub mass: f64,
}

/// Latent points, world frame, metres.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Latent {
    /// p_A.
    pub action: [f32; 3],
    /// p_B.
    pub anchor: [f32; 3],
}

/// One sample.
#[derive(Clone, Debug, Serialize)]
pub struct SampleReport {
    /// k.
    pub index: usize,
    /// p_A, p_B.
    pub latent: Latent,
    /// Predicted `placed_from_observed`, 4×4 row-major.
    pub transform: [[f64; 4]; 4],
    /// Nearest target's name; `null` without targets.
    pub closest_target: Option<String>,
    /// ε_R to the nearest target, degrees.
    pub rotation_error_deg: Option<f64>,
    /// ε_t to the nearest target, metres.
    pub translation_error_m: Option<f64>,
    /// How far apart this placement and the nearest target put the observed mug's centroid,
    /// metres: ε_t at the mug, free of the world frame; `null` without targets.
    pub centroid_error_m: Option<f64>,
    /// The oracle's verdict; `null` where the episode has no meshes.
    pub success: Option<bool>,
    /// Why it failed (`collision`, `fell`, `missed_peg`, `wrong_orientation`), else `null`.
    pub failure: Option<String>,
    /// The oracle's human phrase, e.g. `collision: 7.2 mm into rack1`.
    pub reason: Option<String>,
    /// The collision-aware push, where the configuration has it on (omitted otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub push: Option<PushReport>,
    /// The local refinement stage, where the model has a refiner and refined this sample
    /// (omitted otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refine: Option<RefineReport>,
    /// What the observation alone says about this sample (metres; see `taxposed::ranking`).
    pub plausibility: Plausibility,
}

/// What the collision-aware push did to one sample (metres).
#[derive(Clone, Debug, Serialize)]
pub struct PushReport {
    /// The Procrustes pose before the push, 4×4 row-major (`transform` is the one after).
    pub transform_before: [[f64; 4]; 4],
    /// Length of the translation applied, metres.
    pub moved_m: f64,
    /// Smallest placed-mug-to-anchor distance before, metres (capped at the clearance).
    pub clearance_before_m: f64,
    /// The same after.
    pub clearance_after_m: f64,
    /// Push iterations run.
    pub iterations: usize,
}

/// What the refinement stage did to one sample.
#[derive(Clone, Debug, Serialize)]
pub struct RefineReport {
    /// The first stage's pose (after its push) before the refinement, 4×4 row-major
    /// (`transform` is the one after).
    pub transform_before: [[f64; 4]; 4],
    /// How far the refinement moved the observed mug's centroid, metres.
    pub moved_m: f64,
    /// How far it turned the mug, degrees.
    pub turned_deg: f64,
    /// Observed anchor points in the refiner's crop.
    pub crop_points: usize,
}

/// Mode coverage.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Coverage {
    /// Targets that at least one sample lands on (see `EpisodeAnalysis::targets_hit`).
    pub targets_hit: usize,
    /// All targets.
    pub targets_total: usize,
}

/// Milliseconds per stage.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Timing {
    /// Loading the model (run level only; 0 per episode).
    pub model_load: f64,
    /// Reading the episode file.
    pub load: f64,
    /// Downsampling, centring, upload.
    pub prepare: f64,
    /// p(z|X).
    pub prior: f64,
    /// K decodes + Procrustes.
    pub decode: f64,
    /// Physics oracle over the K placements.
    pub oracle: f64,
    /// The latent sweep, decoder + oracle (`--sweep`; 0 without it).
    pub sweep: f64,
    /// Logging into the recording.
    pub log: f64,
    /// Wall time (per episode: the sum of its stages; run: from start to the file renamed).
    pub total: f64,
}

impl Timing {
    /// Stage-wise sum (`total` summed too).
    pub fn add(&mut self, o: &Timing) {
        self.model_load += o.model_load;
        self.load += o.load;
        self.prepare += o.prepare;
        self.prior += o.prior;
        self.decode += o.decode;
        self.oracle += o.oracle;
        self.sweep += o.sweep;
        self.log += o.log;
        self.total += o.total;
    }
}

/// 4×4 row-major matrix of an isometry (contracts convention, `p' = R p + t`).
pub fn matrix(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

impl EpisodeReport {
    /// The report entry of one episode; `timing` is filled by the caller.
    pub fn new(
        episode: &Episode,
        prediction: &Prediction,
        analysis: &EpisodeAnalysis,
        timing: Timing,
    ) -> Self {
        let has_targets = !episode.targets.is_empty();
        let centroid = episode
            .observation
            .action
            .centroid_m()
            .unwrap_or(nalgebra::Point3::origin());
        let samples = prediction
            .samples
            .iter()
            .zip(&analysis.samples)
            .zip(&analysis.plausibility)
            .enumerate()
            .map(|(k, ((s, a), plaus))| SampleReport {
                index: k,
                latent: Latent {
                    action: s.latent_action_m.coords.into(),
                    anchor: s.latent_anchor_m.coords.into(),
                },
                transform: matrix(&s.transform),
                closest_target: a.closest.map(|(i, _)| episode.targets[i].name.clone()),
                rotation_error_deg: a.closest.map(|(_, e)| e.rotation_deg),
                translation_error_m: a.closest.map(|(_, e)| e.translation_m),
                centroid_error_m: a.centroid_error_m,
                success: a.verdict.as_ref().map(|v| v.success),
                failure: a.verdict.as_ref().and_then(|v| v.failure.clone()),
                reason: a.verdict.as_ref().map(|v| v.reason.clone()),
                push: s.push.as_ref().map(|p| PushReport {
                    transform_before: matrix(&p.before),
                    moved_m: p.moved_m.norm(),
                    clearance_before_m: p.min_distance_before_m,
                    clearance_after_m: p.min_distance_after_m,
                    iterations: p.iterations,
                }),
                refine: s.refine.as_ref().map(|r| RefineReport {
                    transform_before: matrix(&r.before),
                    moved_m: r.moved_m(&centroid),
                    turned_deg: r.turned_deg(),
                    crop_points: r.crop_m.len(),
                }),
                plausibility: *plaus,
            })
            .collect();
        Self {
            source: episode.source.display().to_string(),
            name: episode.name.clone(),
            points: Points {
                action: episode.observation.action.len(),
                anchor: episode.observation.anchor.len(),
            },
            model_points: Points {
                action: prediction.action_points_m.len(),
                anchor: prediction.anchor_points_m.len(),
            },
            prior: PriorReport {
                action_entropy: analysis.action_entropy,
                anchor_entropy: analysis.anchor_entropy,
                target_mass: (has_targets && !analysis.target_mass.is_empty()).then(|| {
                    episode
                        .targets
                        .iter()
                        .zip(&analysis.target_mass)
                        .map(|(t, &mass)| TargetMass {
                            target: t.name.clone(),
                            mass,
                        })
                        .collect()
                }),
                part_mass: (!analysis.part_mass.is_empty()).then(|| analysis.part_mass.clone()),
                samples_per_part: (!analysis.samples_per_part.is_empty())
                    .then(|| analysis.samples_per_part.clone()),
            },
            samples,
            ranking: analysis.ranking.clone(),
            coverage: has_targets.then(|| Coverage {
                targets_hit: analysis.targets_hit(),
                targets_total: episode.targets.len(),
            }),
            timing_ms: timing,
            sweep: analysis
                .sweep
                .as_ref()
                .map(|sw| SweepReport::new(episode, prediction, sw)),
        }
    }
}

impl Report {
    /// Serialise, pretty.
    pub fn to_json(&self) -> String {
        // Serialising plain structs of numbers and strings cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}
