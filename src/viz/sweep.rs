//! The latent sweep (`viz --sweep`): is a failure the prior's fault or the decoder's?
//!
//! The latent z = (p_A, p_B) is a pair of points of the clouds the model sees, so the decoder
//! can be run for *every* candidate p_B (the anchor points, `[N_B]`) with p_A held at the
//! action point of highest prior mass, and the oracle judges each placement. That gives a
//! success map over the anchor points to set beside p(z_B|X):
//!
//! - `success_under_prior = Σ_j p(z_B = j | X) · success(j)`: the success rate that sampling p_B
//!   from the prior would give, for this p_A;
//! - `best_possible = max_j success(j)`: does any latent work at all?
//! - per target, which targets some latent reaches and the prior's mass on the latents that
//!   reach it.
//!
//! With `--sweep both`, p_A is swept over the action points as well, p_B held at its mode.
//! Everything is in the observation's world frame, metres. The sweep does not depend on the
//! sampling seed: the fixed latents are arg-maxes of the prior and the decoder is
//! deterministic.

use super::analysis::Verdict;
use super::judge::judge_all;
use crate::episode::Episode;
use crate::episode::Observation;
use crate::geometry::pose_error::{closest, PoseError};
use crate::infer::{arg_max, Prediction, Predictor};
use crate::model::ModelError;
use crate::sim::oracle::Oracle;
use nalgebra::Isometry3;
use std::str::FromStr;
use std::time::Instant;

/// Rows per decoder batch in the sweep. Measured on 2racks (192 anchor points, one core free):
/// 8 and 16 rows 6.3–7.2 s, 32 rows 7.9 s, 64 rows 8.3–8.9 s; smaller batches stay in cache.
pub const SWEEP_BATCH: usize = 16;

/// `success_under_prior` at or above this share is reported as `fine`.
pub const FINE_SHARE: f64 = 0.5;

/// What is swept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SweepMode {
    /// p_B over every anchor point, p_A fixed at the mode of p(z_A|X).
    Anchor,
    /// That, and p_A over every action point with p_B fixed at the mode of p(z_B|X).
    Both,
}

impl SweepMode {
    /// The name used on the command line and in the report.
    pub fn as_str(self) -> &'static str {
        match self {
            SweepMode::Anchor => "anchor",
            SweepMode::Both => "both",
        }
    }
}

impl FromStr for SweepMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "anchor" => Ok(SweepMode::Anchor),
            "both" => Ok(SweepMode::Both),
            other => Err(format!("unknown sweep `{other}` (anchor, both)")),
        }
    }
}

/// The placements decoded for every candidate latent of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct LatentSweep {
    /// What was swept.
    pub mode: SweepMode,
    /// Index of p_A (into `Prediction::action_points_m`) held fixed while p_B sweeps: the
    /// arg-max of p(z_A|X).
    pub fixed_action: usize,
    /// `[N_B]` the cross-pose `placed_from_observed` decoded from (`fixed_action`, j), world
    /// frame, push applied as in the samples.
    pub anchor_placements: Vec<Isometry3<f64>>,
    /// Index of p_B held fixed while p_A sweeps (arg-max of p(z_B|X)); `Both` only.
    pub fixed_anchor: Option<usize>,
    /// `[N_A]` the cross-pose decoded from (i, `fixed_anchor`); empty unless `Both`.
    pub action_placements: Vec<Isometry3<f64>>,
    /// Decoder wall time, milliseconds.
    pub decode_ms: f64,
}

/// Decode the sweep of `mode` for `observation`, whose [`Prediction`] (`prediction`, from the
/// same predictor) gives the prior and the points. The TAX-Pose baseline has no latent and
/// answers with an error.
pub fn decode_sweep(
    predictor: &Predictor,
    observation: &Observation,
    prediction: &Prediction,
    mode: SweepMode,
) -> Result<LatentSweep, ModelError> {
    let t = Instant::now();
    let (Some(fixed_action), Some(anchor_mode)) = (
        arg_max(&prediction.prior_action),
        arg_max(&prediction.prior_anchor),
    ) else {
        return Err(ModelError::BadInput(format!(
            "the {} variant has no latent to sweep",
            predictor.config().variant.as_str()
        )));
    };
    let nb = prediction.anchor_points_m.len();
    let na = prediction.action_points_m.len();
    let anchor_latents: Vec<(usize, usize)> = (0..nb).map(|j| (fixed_action, j)).collect();
    let anchor_placements = predictor.decode_latents(observation, &anchor_latents, SWEEP_BATCH)?;
    let (fixed_anchor, action_placements) = match mode {
        SweepMode::Anchor => (None, Vec::new()),
        SweepMode::Both => {
            let latents: Vec<(usize, usize)> = (0..na).map(|i| (i, anchor_mode)).collect();
            (
                Some(anchor_mode),
                predictor.decode_latents(observation, &latents, SWEEP_BATCH)?,
            )
        }
    };
    Ok(LatentSweep {
        mode,
        fixed_action,
        anchor_placements,
        fixed_anchor,
        action_placements,
        decode_ms: t.elapsed().as_secs_f64() * 1e3,
    })
}

/// The oracle's verdicts on a sweep's placements.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SweepVerdicts {
    /// `[N_B]`, one per anchor placement.
    pub anchor: Vec<Option<Verdict>>,
    /// `[N_A]`, one per action placement (empty unless `Both`).
    pub action: Vec<Option<Verdict>>,
    /// Oracle wall time, milliseconds.
    pub oracle_ms: f64,
}

/// Judge every placement of `sweep` with `oracle` (split over the cores).
pub fn judge_sweep(oracle: &Oracle, sweep: &LatentSweep) -> SweepVerdicts {
    let t = Instant::now();
    let anchor = judge_all(oracle, &sweep.anchor_placements);
    let action = judge_all(oracle, &sweep.action_placements);
    SweepVerdicts {
        anchor,
        action,
        oracle_ms: t.elapsed().as_secs_f64() * 1e3,
    }
}

/// One swept point: the outcome of decoding from it.
#[derive(Clone, Debug, PartialEq)]
pub struct SweptPoint {
    /// The cross-pose decoded from this point, world frame.
    pub placement: Isometry3<f64>,
    /// The oracle's verdict; `None` where no oracle ran.
    pub verdict: Option<Verdict>,
    /// Nearest target (index into `Episode::targets`) and the pose error to it; `None`
    /// without targets.
    pub closest: Option<(usize, PoseError)>,
}

impl SweptPoint {
    /// Whether the oracle judged it a success (`false` where unjudged).
    pub fn success(&self) -> bool {
        self.verdict.as_ref().is_some_and(|v| v.success)
    }

    /// The outcome's class: `hangs`, the failure's name, or `unjudged`.
    pub fn outcome(&self) -> &str {
        match &self.verdict {
            Some(v) if v.success => "hangs",
            Some(v) => v.failure.as_deref().unwrap_or("failed"),
            None => "unjudged",
        }
    }
}

/// The swept points of one object with the figures that answer "prior or decoder?".
#[derive(Clone, Debug, PartialEq)]
pub struct SweptSide {
    /// `[N]` in the order of the model's points of that object.
    pub points: Vec<SweptPoint>,
    /// `Σ_j p(z = j | X) · success(j)`; `None` where nothing was judged.
    pub success_under_prior: Option<f64>,
    /// `max_j success(j)` (1 or 0); `None` where nothing was judged.
    pub best_possible: Option<f64>,
    /// Targets (indices into `Episode::targets`) that some swept latent hangs the mug on (the
    /// successful placement's nearest target).
    pub targets_reachable: Vec<usize>,
    /// Per target (in `Episode::targets` order): the prior's mass on the latents whose
    /// placement hangs the mug there. Sums to `success_under_prior`. Empty without targets.
    pub prior_mass_on_success: Vec<f64>,
}

impl SweptSide {
    /// The figures of one side: `prior` `[N]` (p(z|X) of that object), `placements` and
    /// `verdicts` `[N]` (verdicts may be empty where no oracle ran).
    pub fn new(
        episode: &Episode,
        prior: &[f32],
        placements: &[Isometry3<f64>],
        verdicts: &[Option<Verdict>],
    ) -> Self {
        let points: Vec<SweptPoint> = placements
            .iter()
            .enumerate()
            .map(|(j, t)| SweptPoint {
                placement: *t,
                verdict: verdicts.get(j).cloned().flatten(),
                closest: closest(t, episode.targets.iter().map(|t| &t.transform).zip(0..)),
            })
            .collect();
        let judged = points.iter().any(|p| p.verdict.is_some());
        let mut prior_mass_on_success = vec![0.0f64; episode.targets.len()];
        let mut under_prior = 0.0f64;
        let mut any = false;
        for (p, &mass) in points.iter().zip(prior) {
            if p.success() {
                any = true;
                under_prior += f64::from(mass);
                if let Some((t, _)) = p.closest {
                    prior_mass_on_success[t] += f64::from(mass);
                }
            }
        }
        let targets_reachable = (0..episode.targets.len())
            .filter(|&t| {
                points
                    .iter()
                    .any(|p| p.success() && p.closest.map(|c| c.0) == Some(t))
            })
            .collect();
        Self {
            points,
            success_under_prior: judged.then_some(under_prior),
            best_possible: judged.then_some(if any { 1.0 } else { 0.0 }),
            targets_reachable,
            prior_mass_on_success,
        }
    }

    /// Swept points whose placement hangs the mug.
    pub fn successes(&self) -> usize {
        self.points.iter().filter(|p| p.success()).count()
    }

    /// The share of swept points that work: what a uniform prior would give.
    pub fn uniform_share(&self) -> f64 {
        self.successes() as f64 / self.points.len().max(1) as f64
    }
}

/// Everything the sweep says about one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepAnalysis {
    /// What was swept.
    pub mode: SweepMode,
    /// p_A's index while p_B sweeps, and its p(z_A|X).
    pub fixed_action: (usize, f64),
    /// p_B swept over the anchor points.
    pub anchor: SweptSide,
    /// p_B's index while p_A sweeps, and its p(z_B|X) (`Both` only).
    pub fixed_anchor: Option<(usize, f64)>,
    /// p_A swept over the action points (`Both` only).
    pub action: Option<SweptSide>,
    /// Decoder + oracle wall time, milliseconds.
    pub wall_ms: f64,
}

impl SweepAnalysis {
    /// The analysis of `sweep` (decoded for `prediction` of `episode`) with its verdicts.
    pub fn new(
        episode: &Episode,
        prediction: &Prediction,
        sweep: &LatentSweep,
        verdicts: &SweepVerdicts,
    ) -> Self {
        let prob = |p: &[f32], i: usize| p.get(i).map_or(0.0, |&v| f64::from(v));
        let anchor = SweptSide::new(
            episode,
            &prediction.prior_anchor,
            &sweep.anchor_placements,
            &verdicts.anchor,
        );
        let action = sweep.fixed_anchor.map(|_| {
            SweptSide::new(
                episode,
                &prediction.prior_action,
                &sweep.action_placements,
                &verdicts.action,
            )
        });
        Self {
            mode: sweep.mode,
            fixed_action: (
                sweep.fixed_action,
                prob(&prediction.prior_action, sweep.fixed_action),
            ),
            anchor,
            fixed_anchor: sweep
                .fixed_anchor
                .map(|j| (j, prob(&prediction.prior_anchor, j))),
            action,
            wall_ms: sweep.decode_ms + verdicts.oracle_ms,
        }
    }

    /// The one-line answer for the episode, from the anchor sweep: `decoder: no latent hangs
    /// the mug`, `prior: 0.12 of its mass on latents that work, 0.88 on ones that don't (a
    /// uniform prior: 0.05)`, or `fine: …` (at least [`FINE_SHARE`] of the mass on latents that
    /// work).
    pub fn verdict_line(&self) -> String {
        match (self.anchor.success_under_prior, self.anchor.best_possible) {
            (Some(_), Some(0.0)) => "decoder: no latent hangs the mug".into(),
            (Some(s), Some(_)) if s >= FINE_SHARE => {
                format!("fine: {s:.2} of the prior's mass on latents that work")
            }
            (Some(s), Some(_)) => format!(
                "prior: {s:.2} of its mass on latents that work, {:.2} on ones that don't (a uniform prior: {:.2})",
                (1.0 - s).max(0.0),
                self.anchor.uniform_share()
            ),
            _ => "not judged: the episode has no meshes for the oracle".into(),
        }
    }
}
