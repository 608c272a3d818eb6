//! Observation-only plausibility of the K sampled placements, and the order it ranks them in.
//!
//! Everything here is computed from what the robot sees and what the model said: the observed
//! clouds (as the model saw them), the predicted flows and Procrustes weights, the push, the
//! prior and the other samples. Never the meshes, the targets or the oracle, so `viz` and the
//! robot can rank samples the same way `eval` does.
//!
//! The ranking is an addition to the paper's method (which samples once from the prior), so
//! `eval` reports it in its own column (`ranked@1`) beside the paper's `place@1`.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::episode::Observation;
use crate::geometry::pose_error::pose_error;
use crate::geometry::push_out::push_out_all;
use crate::infer::Prediction;
use crate::model::config::PushOutConfig;

/// A placed action point within this distance of an anchor point counts as touching it,
/// metres.
pub const SUPPORT_M: f64 = 0.02;
/// The probe push that [`RankBy::ProbePush`] measures: the yardstick's gentle push (6 mm
/// clearance, steps of at most 2 mm, 20 iterations) from the network's own pose, whatever
/// push the configuration applies.
pub const PROBE_PUSH: PushOutConfig = PushOutConfig {
    clearance_m: 0.006,
    max_step_m: 0.002,
    iterations: 20,
};
/// Two samples agree when their poses are within this translation, metres ...
pub const AGREE_TRANSLATION_M: f64 = 0.03;
/// ... and this rotation, degrees.
pub const AGREE_ROTATION_DEG: f64 = 20.0;

/// What the observation says about one sampled placement. All distances in metres, world
/// frame; computed on the points the model sees (`Prediction::{action,anchor}_points_m`),
/// except `probe_push_m`, which pushes the full observed clouds as the push itself does.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plausibility {
    /// Weighted RMS of the Procrustes fit before the push: `sqrt(Σ w_i ‖T x_i − (x_i + f_i)‖²)`
    /// with the sample's action weights w (sum 1) and flows f. How far the network's
    /// correspondences are from one rigid motion.
    pub fit_residual_m: f64,
    /// How far the collision-aware push moved the placement (0 without the push).
    pub pushed_m: f64,
    /// How far the [`PROBE_PUSH`] moves the network's pose (before any push), full observed
    /// clouds.
    #[serde(default)]
    pub probe_push_m: f64,
    /// Smallest distance from the placed action points to the anchor points (after the push).
    pub contact_m: f64,
    /// Share of placed action points within [`SUPPORT_M`] of an anchor point, in [0, 1].
    pub support_share: f64,
    /// p(z_A = i | X) · p(z_B = j | X) of the sample's latent (1 without a prior).
    pub latent_probability: f64,
    /// Share of the other K − 1 samples within [`AGREE_TRANSLATION_M`] and
    /// [`AGREE_ROTATION_DEG`] of this one, in [0, 1] (0 when K = 1).
    pub agreement: f64,
}

/// Which observation-only score orders the samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum RankBy {
    /// The draw order: the first sample first (the paper's one-sample evaluation).
    Draw,
    /// The farthest moved by the [`PROBE_PUSH`] first: placements the probe lifts out of the
    /// rack, ahead of those it leaves where they are (floating: nothing to push) or can
    /// barely move (wedged: contacts on opposite sides cancel).
    ProbePush,
    /// The largest clearance to the anchor first.
    Contact,
}

/// The ranking `eval`'s `ranked@1` and `viz`'s summary use. Chosen on validation scenes
/// (seed 2000, not the table's seed 1000): see the README's "Ranking the K samples".
pub const RANKING: RankBy = RankBy::ProbePush;

impl RankBy {
    /// A few words for a summary line ("draw order", "the clearance to the rack, largest
    /// first", …).
    pub fn describe(self) -> &'static str {
        match self {
            RankBy::Draw => "draw order",
            RankBy::ProbePush => {
                "how far a 6 mm probe push moves the network's pose, farthest first"
            }
            RankBy::Contact => "the clearance to the rack, largest first",
        }
    }
}

impl Plausibility {
    /// One number per sample, higher is more plausible, for `rank_by`.
    pub fn score(&self, rank_by: RankBy) -> f64 {
        match rank_by {
            RankBy::Draw => 0.0,
            RankBy::ProbePush => self.probe_push_m,
            RankBy::Contact => self.contact_m,
        }
    }
}

/// `[K]` plausibility of every sample of `prediction`, made from `observation`.
pub fn plausibility(observation: &Observation, prediction: &Prediction) -> Vec<Plausibility> {
    let action = &prediction.action_points_m;
    let anchor = &prediction.anchor_points_m;
    let poses: Vec<Isometry3<f64>> = prediction.samples.iter().map(|s| s.transform).collect();
    let network_poses: Vec<Isometry3<f64>> = prediction
        .samples
        .iter()
        .map(|s| s.push.as_ref().map_or(s.transform, |p| p.before))
        .collect();
    let probes = push_out_all(
        &observation.action.points_m,
        &observation.anchor.points_m,
        &network_poses,
        &PROBE_PUSH,
    );
    let k = poses.len();
    prediction
        .samples
        .iter()
        .enumerate()
        .map(|(si, s)| {
            let before = network_poses[si];
            let mut sq = 0.0;
            for ((x, f), w) in action.iter().zip(&s.flow_action_m).zip(&s.weights_action) {
                let x = x.cast::<f64>();
                let goal = x + f.cast::<f64>();
                sq += f64::from(*w) * (before * x - goal).norm_squared();
            }
            let placed: Vec<Point3<f64>> = action
                .iter()
                .map(|x| s.transform * x.cast::<f64>())
                .collect();
            let (contact_m, support_share) = contact(&placed, anchor);
            let latent_probability = match (s.action_index, s.anchor_index) {
                (Some(i), Some(j)) if !prediction.prior_action.is_empty() => {
                    f64::from(prediction.prior_action[i]) * f64::from(prediction.prior_anchor[j])
                }
                _ => 1.0,
            };
            let agree = poses
                .iter()
                .enumerate()
                .filter(|&(oi, o)| {
                    oi != si && {
                        let e = pose_error(o, &s.transform);
                        e.translation_m <= AGREE_TRANSLATION_M
                            && e.rotation_deg <= AGREE_ROTATION_DEG
                    }
                })
                .count();
            Plausibility {
                fit_residual_m: sq.max(0.0).sqrt(),
                pushed_m: s.push.as_ref().map_or(0.0, |p| p.moved_m.norm()),
                probe_push_m: probes[si].moved_m.norm(),
                contact_m,
                support_share,
                latent_probability,
                agreement: if k > 1 {
                    agree as f64 / (k - 1) as f64
                } else {
                    0.0
                },
            }
        })
        .collect()
}

/// The smallest placed-to-anchor distance and the share of placed points within
/// [`SUPPORT_M`] of the anchor (brute force: the model's clouds are a few hundred points).
fn contact(placed: &[Point3<f64>], anchor: &[Point3<f32>]) -> (f64, f64) {
    let anchor: Vec<Point3<f64>> = anchor.iter().map(|p| p.cast::<f64>()).collect();
    let mut closest = f64::INFINITY;
    let mut touching = 0usize;
    for p in placed {
        let d = anchor
            .iter()
            .map(|q| (p - q).norm_squared())
            .fold(f64::INFINITY, f64::min)
            .sqrt();
        closest = closest.min(d);
        if d <= SUPPORT_M {
            touching += 1;
        }
    }
    (closest, touching as f64 / placed.len().max(1) as f64)
}

/// Sample indices ordered by `rank_by`, most plausible first; ties keep the draw order.
pub fn rank(plausibility: &[Plausibility], rank_by: RankBy) -> Vec<usize> {
    let mut order: Vec<usize> = (0..plausibility.len()).collect();
    order.sort_by(|&a, &b| {
        plausibility[b]
            .score(rank_by)
            .total_cmp(&plausibility[a].score(rank_by))
    });
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::Cloud;
    use crate::geometry::push_out::PushOut;
    use crate::infer::{Sample, StageTiming};
    use nalgebra::Vector3;

    /// A flat 9 × 9 anchor patch at z = 0 (5 mm spacing) and a 3 × 3 action patch (5 mm
    /// spacing). Each sample is (the network's height above the patch, the push's lift), both
    /// metres: the network's pose is a pure lift by the first, the final pose by their sum.
    fn prediction(samples: &[(f64, f64)]) -> (Observation, Prediction) {
        let grid = |n: usize| -> Vec<Point3<f32>> {
            (0..n * n)
                .map(|i| Point3::new((i % n) as f32 * 0.005, (i / n) as f32 * 0.005, 0.0))
                .collect()
        };
        let anchor = grid(9);
        let action: Vec<Point3<f32>> = grid(3)
            .into_iter()
            .map(|p| p + Vector3::new(0.01, 0.01, 0.0))
            .collect();
        let lift = |z: f64| Isometry3::translation(0.0, 0.0, z);
        let samples = samples
            .iter()
            .enumerate()
            .map(|(k, &(z_m, moved_m))| Sample {
                action_index: Some(k % 2),
                anchor_index: Some(0),
                latent_action_m: action[0],
                latent_anchor_m: anchor[0],
                distance_action_m: vec![0.0; action.len()],
                distance_anchor_m: vec![0.0; anchor.len()],
                // The network's own placement of each point: exactly its pose.
                flow_action_m: action
                    .iter()
                    .map(|x| (lift(z_m) * x.cast::<f64>() - x.cast::<f64>()).cast::<f32>())
                    .collect(),
                flow_anchor_m: vec![Vector3::zeros(); anchor.len()],
                weights_action: vec![1.0 / action.len() as f32; action.len()],
                weights_anchor: vec![1.0 / anchor.len() as f32; anchor.len()],
                transform: lift(z_m + moved_m),
                push: Some(PushOut {
                    before: lift(z_m),
                    after: lift(z_m + moved_m),
                    moved_m: Vector3::new(0.0, 0.0, moved_m),
                    min_distance_before_m: 0.0,
                    min_distance_after_m: 0.006,
                    iterations: 1,
                }),
                refine: None,
            })
            .collect();
        let mut prior_anchor = vec![0.0; anchor.len()];
        prior_anchor[0] = 1.0;
        let observation = Observation {
            action: Cloud::from_points(action.clone()),
            anchor: Cloud::from_points(anchor.clone()),
        };
        let prediction = Prediction {
            action_points_m: action,
            anchor_points_m: anchor,
            prior_action: [0.25, 0.75].into_iter().cycle().take(9).collect(),
            prior_anchor,
            posterior: None,
            samples,
            timing: StageTiming::default(),
        };
        (observation, prediction)
    }

    #[test]
    fn features_measure_contact_support_fit_probe_and_agreement() {
        let (obs, p) = prediction(&[(0.006, 0.004), (0.011, 0.0), (0.5, 0.0)]);
        let f = plausibility(&obs, &p);
        assert_eq!(f.len(), 3);
        // 1 cm above the patch (after the push): every point touches it (within 2 cm).
        assert!((f[0].contact_m - 0.01).abs() < 1e-6, "{:?}", f[0]);
        assert_eq!(f[0].support_share, 1.0);
        assert!((f[2].contact_m - 0.5).abs() < 1e-6);
        assert_eq!(f[2].support_share, 0.0);
        // The flows are exactly the network's pose: no residual.
        assert!(f[0].fit_residual_m < 1e-6, "{:?}", f[0]);
        assert!((f[0].pushed_m - 0.004).abs() < 1e-12);
        // All three start at or beyond the probe's 6 mm clearance: the probe does not move them.
        assert!(f.iter().all(|x| x.probe_push_m < 1e-9), "{f:?}");
        // p_A = point 0 or 1 (0.25 / 0.75), p_B = point 0 (1.0).
        assert!((f[0].latent_probability - 0.25).abs() < 1e-6);
        assert!((f[1].latent_probability - 0.75).abs() < 1e-6);
        // Samples 0 and 1 end 1 mm apart: each agrees with the other, sample 2 with none.
        assert_eq!(f[0].agreement, 0.5);
        assert_eq!(f[1].agreement, 0.5);
        assert_eq!(f[2].agreement, 0.0);
    }

    #[test]
    fn the_probe_is_the_yardsticks_push() {
        assert_eq!(PROBE_PUSH, PushOutConfig::default());
    }

    #[test]
    fn a_wrong_flow_shows_as_a_fit_residual() {
        let (obs, mut p) = prediction(&[(0.02, 0.0)]);
        p.samples[0].flow_action_m[1] += Vector3::new(0.0, 0.03, 0.0);
        let f = plausibility(&obs, &p);
        // Weight 1/9 on a 3 cm miss: sqrt(0.03² / 9) = 1 cm.
        assert!((f[0].fit_residual_m - 0.01).abs() < 1e-6, "{:?}", f[0]);
    }

    #[test]
    fn the_probe_push_ranks_by_how_far_it_moves_and_keeps_draw_order_on_ties() {
        // Network poses 1 mm, 5 cm, 4 mm and 5 cm from the (thin) patch: the probe moves the
        // first and third out to its 6 mm clearance, by 5 and 2 mm, and leaves the others.
        let (obs, p) = prediction(&[(-0.001, 0.0), (0.05, 0.0), (-0.004, 0.0), (0.05, 0.0)]);
        let f = plausibility(&obs, &p);
        assert!((f[0].probe_push_m - 0.005).abs() < 1e-6, "{f:?}");
        assert!((f[2].probe_push_m - 0.002).abs() < 1e-6, "{f:?}");
        assert_eq!((f[1].probe_push_m, f[3].probe_push_m), (0.0, 0.0));
        assert_eq!(rank(&f, RankBy::ProbePush), vec![0, 2, 1, 3]);
        assert_eq!(rank(&f, RankBy::Contact), vec![1, 3, 2, 0]);
        assert_eq!(rank(&f, RankBy::Draw), vec![0, 1, 2, 3]);
    }
}
