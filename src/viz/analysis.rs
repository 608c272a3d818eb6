//! What the recording and the report say about one episode, computed once: the nearest target
//! and pose error of each sample, the prior's mass per target, coverage, entropies.
//!
//! Prior mass per target: each of the model's anchor points is assigned to the target whose
//! placed action centroid (target transform applied to the centroid of X_A) is nearest, and
//! p(z_B|X) is summed per target. Points are in the world frame, metres.

use super::sweep::SweepAnalysis;
use crate::episode::Episode;
use crate::geometry::cloud_parts::parts;
use crate::geometry::pose_error::{closest, displacement_m, PoseError};
use crate::infer::Prediction;
use crate::ranking::{plausibility, rank, Plausibility, RANKING};
use nalgebra::Point3;

/// Without an oracle verdict, a sample lands on its nearest target when it is at most this far
/// from it (metres)…
pub const LANDED_MAX_TRANSLATION_M: f64 = 0.02;
/// …and turned at most this much from it (degrees).
pub const LANDED_MAX_ROTATION_DEG: f64 = 10.0;

/// The physics oracle's judgement of one placement, as the recording and report show it.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// The placement holds.
    pub success: bool,
    /// Why it failed: `collision`, `fell`, `missed_peg` or `wrong_orientation`; `None` on success.
    pub failure: Option<String>,
    /// A human phrase starting with the outcome, e.g. `collision: 7.2 mm into rack1` or
    /// `success: hangs on rack0`.
    pub reason: String,
}

/// One sample as judged against the ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleAnalysis {
    /// Index of the nearest target in `Episode::targets` and the pose error to it; `None`
    /// without targets.
    pub closest: Option<(usize, PoseError)>,
    /// How far apart this sample and its nearest target put the observed mug's centroid,
    /// metres (see [`displacement_m`]); `None` without targets or action points.
    pub centroid_error_m: Option<f64>,
    /// The oracle's verdict, where the episode has meshes for it.
    pub verdict: Option<Verdict>,
}

/// Everything derived about one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeAnalysis {
    /// Per sample, in draw order.
    pub samples: Vec<SampleAnalysis>,
    /// p(z_B|X) mass per target, in `Episode::targets` order; empty without targets or prior.
    pub target_mass: Vec<f64>,
    /// Samples whose nearest target is each target, in target order.
    pub samples_per_target: Vec<usize>,
    /// p(z_B|X) mass per part of the model's anchor (its racks, found from the observed cloud
    /// alone by [`parts`]; parts numbered by their lowest point index). Needs no ground truth,
    /// so demos and live clouds have it too; empty without a prior (TAX-Pose).
    pub part_mass: Vec<f64>,
    /// Samples whose p_B lies in each anchor part, in part order; empty without a prior.
    pub samples_per_part: Vec<usize>,
    /// Shannon entropy of p(z_A|X), nats (`None` without a prior).
    pub action_entropy: Option<f64>,
    /// Shannon entropy of p(z_B|X), nats.
    pub anchor_entropy: Option<f64>,
    /// The latent sweep (`viz --sweep`), where one ran; set by the caller after [`Self::new`].
    pub sweep: Option<SweepAnalysis>,
    /// `[K]` what the observation alone says about each sample, in draw order.
    pub plausibility: Vec<Plausibility>,
    /// `[K]` sample indices by [`RANKING`], most plausible first: the one a robot would execute.
    pub ranking: Vec<usize>,
}

impl EpisodeAnalysis {
    /// Analyse `prediction` for `episode`; `verdicts[k]` is sample k's oracle verdict (the slice
    /// may be shorter than K, or empty, where no oracle ran).
    pub fn new(episode: &Episode, prediction: &Prediction, verdicts: &[Option<Verdict>]) -> Self {
        let centroid = episode.observation.action.centroid_m();
        let samples: Vec<SampleAnalysis> = prediction
            .samples
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let closest = closest(
                    &s.transform,
                    episode.targets.iter().map(|t| &t.transform).zip(0..),
                );
                SampleAnalysis {
                    centroid_error_m: closest.zip(centroid).map(|((i, _), c)| {
                        displacement_m(&s.transform, &episode.targets[i].transform, &c)
                    }),
                    closest,
                    verdict: verdicts.get(k).cloned().flatten(),
                }
            })
            .collect();
        let mut samples_per_target = vec![0usize; episode.targets.len()];
        for s in &samples {
            if let Some((i, _)) = s.closest {
                samples_per_target[i] += 1;
            }
        }
        let plausibility = plausibility(&episode.observation, prediction);
        let (part_mass, samples_per_part) = part_mass(prediction);
        Self {
            target_mass: target_mass(episode, prediction),
            part_mass,
            samples_per_part,
            samples,
            samples_per_target,
            action_entropy: entropy(&prediction.prior_action),
            anchor_entropy: entropy(&prediction.prior_anchor),
            sweep: None,
            ranking: rank(&plausibility, RANKING),
            plausibility,
        }
    }

    /// Number of targets that at least one sample *lands on*: the sample's nearest target, with
    /// a successful oracle verdict; where no oracle ran for a sample, within
    /// [`LANDED_MAX_TRANSLATION_M`] and [`LANDED_MAX_ROTATION_DEG`] of it. A sample that is
    /// merely nearest a target, but fails, does not cover it.
    pub fn targets_hit(&self) -> usize {
        let mut hit = vec![false; self.samples_per_target.len()];
        for s in &self.samples {
            if let Some((i, err)) = s.closest {
                let landed = match &s.verdict {
                    Some(v) => v.success,
                    None => {
                        err.translation_m <= LANDED_MAX_TRANSLATION_M
                            && err.rotation_deg <= LANDED_MAX_ROTATION_DEG
                    }
                };
                hit[i] |= landed;
            }
        }
        hit.iter().filter(|&&h| h).count()
    }

    /// Index of the nearest target of each anchor point, or `None` without targets.
    pub fn anchor_assignment(
        episode: &Episode,
        anchor_points_m: &[Point3<f32>],
    ) -> Option<Vec<usize>> {
        let centre = episode.observation.action.centroid_m()?;
        if episode.targets.is_empty() {
            return None;
        }
        let placed: Vec<Point3<f64>> = episode
            .targets
            .iter()
            .map(|t| t.transform * centre)
            .collect();
        Some(
            anchor_points_m
                .iter()
                .map(|p| {
                    let p = p.cast::<f64>();
                    placed
                        .iter()
                        .enumerate()
                        .min_by(|a, b| {
                            nalgebra::distance_squared(a.1, &p)
                                .total_cmp(&nalgebra::distance_squared(b.1, &p))
                        })
                        .map(|(i, _)| i)
                        .unwrap_or(0)
                })
                .collect(),
        )
    }
}

fn target_mass(episode: &Episode, prediction: &Prediction) -> Vec<f64> {
    if prediction.prior_anchor.len() != prediction.anchor_points_m.len()
        || prediction.prior_anchor.is_empty()
    {
        return Vec::new();
    }
    let Some(assign) = EpisodeAnalysis::anchor_assignment(episode, &prediction.anchor_points_m)
    else {
        return Vec::new();
    };
    mass_per_group(&assign, &prediction.prior_anchor, episode.targets.len())
}

/// `[groups]` the summed probability of the points in each group; `group[i]` is point i's
/// group (below `groups`), `prob[i]` its probability.
fn mass_per_group(group: &[usize], prob: &[f32], groups: usize) -> Vec<f64> {
    let mut mass = vec![0.0f64; groups];
    for (&g, &p) in group.iter().zip(prob) {
        mass[g] += p as f64;
    }
    mass
}

/// p(z_B|X) mass per anchor part and the samples whose p_B lies in each (see
/// [`EpisodeAnalysis::part_mass`]); both empty without a prior.
fn part_mass(prediction: &Prediction) -> (Vec<f64>, Vec<usize>) {
    if prediction.prior_anchor.len() != prediction.anchor_points_m.len()
        || prediction.prior_anchor.is_empty()
    {
        return (Vec::new(), Vec::new());
    }
    let part = parts(&prediction.anchor_points_m);
    let count = part.iter().max().map_or(0, |&p| p + 1);
    let mass = mass_per_group(&part, &prediction.prior_anchor, count);
    let mut samples = vec![0usize; count];
    for j in prediction.samples.iter().filter_map(|s| s.anchor_index) {
        if let Some(&i) = part.get(j) {
            samples[i] += 1;
        }
    }
    (mass, samples)
}

/// −Σ p ln p in nats; `None` for an empty distribution.
pub fn entropy(p: &[f32]) -> Option<f64> {
    if p.is_empty() {
        return None;
    }
    Some(
        -p.iter()
            .filter(|&&v| v > 0.0)
            .map(|&v| v as f64 * (v as f64).ln())
            .sum::<f64>(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropy_of_uniform_is_ln_n() {
        let p = vec![0.25f32; 4];
        assert!((entropy(&p).unwrap() - 4f64.ln()).abs() < 1e-6);
        assert_eq!(entropy(&[1.0, 0.0]).unwrap(), 0.0);
        assert!(entropy(&[]).is_none());
    }
}
