//! The JSON report (`--report out.json`, contracts §2): everything a script needs to judge a run
//! without opening the recording. Fields that need ground truth are `null` where the episode has
//! none. Extensions beyond §2 (kept additive): `model_points`, per-episode `timing_ms`, the
//! top-level `errors` list of skipped inputs, and `model_load`/`oracle` in the timings.

use super::analysis::EpisodeAnalysis;
use crate::episode::Episode;
use crate::infer::Prediction;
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
    /// Targets that at least one sample lands on (see `EpisodeAnalysis::targets_hit`). `null` without targets.
    pub coverage: Option<Coverage>,
    /// Per-stage time for this episode, milliseconds.
    pub timing_ms: Timing,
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
    /// The oracle's verdict; `null` where the episode has no meshes.
    pub success: Option<bool>,
    /// Why it failed (`collision`, `fell`, `missed_peg`, `wrong_orientation`), else `null`.
    pub failure: Option<String>,
    /// The oracle's human phrase, e.g. `collision: 7.2 mm into rack1`.
    pub reason: Option<String>,
    /// The collision-aware push, where the configuration has it on (omitted otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub push: Option<PushReport>,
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
        let samples = prediction
            .samples
            .iter()
            .zip(&analysis.samples)
            .enumerate()
            .map(|(k, (s, a))| SampleReport {
                index: k,
                latent: Latent {
                    action: s.latent_action_m.coords.into(),
                    anchor: s.latent_anchor_m.coords.into(),
                },
                transform: matrix(&s.transform),
                closest_target: a.closest.map(|(i, _)| episode.targets[i].name.clone()),
                rotation_error_deg: a.closest.map(|(_, e)| e.rotation_deg),
                translation_error_m: a.closest.map(|(_, e)| e.translation_m),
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
            },
            samples,
            coverage: has_targets.then(|| Coverage {
                targets_hit: analysis.targets_hit(),
                targets_total: episode.targets.len(),
            }),
            timing_ms: timing,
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
