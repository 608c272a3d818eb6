//! The paper's evaluation metrics, from per-sample outcomes: place success (first sample, and
//! best of K), ε_R / ε_t to the closest valid target, mode coverage, and the prior's mass per
//! rack.

use std::collections::BTreeSet;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::episode::{Mesh, Target};
use crate::geometry::pose_error::{closest, displacement_m};
use crate::ranking::{rank, Plausibility, RANKING};

/// The rack a target belongs to: the part of its name before the first `/`
/// (`"rack1/peg0"` → `"rack1"`).
pub fn rack_of(target_name: &str) -> &str {
    target_name.split('/').next().unwrap_or(target_name)
}

/// The distinct racks of a scene, from its targets' names, sorted.
pub fn racks_of(targets: &[Target]) -> Vec<String> {
    let set: BTreeSet<&str> = targets.iter().map(|t| rack_of(&t.name)).collect();
    set.into_iter().map(str::to_owned).collect()
}

/// How one predicted placement fared.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleScore {
    /// The oracle's verdict (None where no oracle could judge it).
    pub success: Option<bool>,
    /// Why it failed (`"collision"`, `"fell"`, …), where it failed.
    pub failure: Option<String>,
    /// The closest valid target (by [`closest`]); None without targets.
    pub closest_target: Option<String>,
    /// Rotation error to the closest target, degrees.
    pub rotation_error_deg: Option<f64>,
    /// Translation error to the closest target, metres (the paper's: the translation of
    /// `T̂⁻¹ T*`, which also carries the world origin's displacement; see
    /// [`displacement_m`]).
    pub translation_error_m: Option<f64>,
    /// How far apart this placement and the closest target put the observed mug's centroid,
    /// metres: the translation error at the mug, free of the world frame. `None` without
    /// targets or a centroid (and in reports written before it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centroid_error_m: Option<f64>,
    /// What the observation alone says about this placement (see [`crate::ranking`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plausibility: Option<Plausibility>,
}

impl SampleScore {
    /// Scores a predicted cross-pose `placed_from_observed` against the valid `targets`, with
    /// the oracle's verdict (`success`, `failure`) where there is one; `action_centroid_m` is
    /// the observed mug's centroid (world frame, metres), for [`Self::centroid_error_m`].
    pub fn new(
        transform: &Isometry3<f64>,
        targets: &[Target],
        action_centroid_m: Option<&Point3<f64>>,
        success: Option<bool>,
        failure: Option<String>,
    ) -> Self {
        let nearest = closest(transform, targets.iter().map(|t| (&t.transform, t)));
        Self {
            success,
            failure,
            closest_target: nearest.map(|(t, _)| t.name.clone()),
            rotation_error_deg: nearest.map(|(_, e)| e.rotation_deg),
            translation_error_m: nearest.map(|(_, e)| e.translation_m),
            centroid_error_m: nearest
                .zip(action_centroid_m)
                .map(|((t, _), c)| displacement_m(transform, &t.transform, c)),
            plausibility: None,
        }
    }

    /// The rack this placement landed on: the closest target's rack, if the placement succeeded.
    pub fn landed_rack(&self) -> Option<&str> {
        match (self.success, &self.closest_target) {
            (Some(true), Some(name)) => Some(rack_of(name)),
            _ => None,
        }
    }
}

/// How one episode fared: its K samples, in draw order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeScore {
    /// Episode name.
    pub name: String,
    /// The scene's racks (sorted names).
    pub racks: Vec<String>,
    /// The K samples' scores, in draw order (sample 0 is "the" prediction).
    pub samples: Vec<SampleScore>,
    /// p(z_B|X) mass per rack, in the order of `racks`; None for a model without a prior
    /// (TAX-Pose).
    pub prior_mass: Option<Vec<f64>>,
    /// The latent sweep's figures (`eval --sweep`, learned-prior models only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepScore>,
}

/// The latent sweep of one episode (p_B over every anchor point the model sees, p_A at the
/// mode of p(z_A|X); see `viz::sweep`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepScore {
    /// `Σ_j p(z_B = j | X) · success(j)`: what sampling p_B from the learned prior gives.
    pub success_under_prior: f64,
    /// The share of anchor points whose decode succeeds: what a uniform prior over p_B gives
    /// with the same decoder and p_A.
    pub uniform_share: f64,
    /// 1 when some latent hangs the mug, else 0.
    pub best_possible: f64,
}

impl EpisodeScore {
    /// The share of the K samples that succeeded (0 without samples).
    pub fn success_share(&self) -> f64 {
        let ok = self
            .samples
            .iter()
            .filter(|s| s.success == Some(true))
            .count();
        ok as f64 / self.samples.len().max(1) as f64
    }

    /// Whether the first sample succeeded (the paper's one-sample evaluation).
    pub fn first_success(&self) -> bool {
        self.samples.first().and_then(|s| s.success) == Some(true)
    }

    /// Whether any of the K samples succeeded.
    pub fn any_success(&self) -> bool {
        self.samples.iter().any(|s| s.success == Some(true))
    }

    /// Share of the scene's racks on which at least one sample landed, in [0, 1].
    pub fn coverage(&self) -> f64 {
        if self.racks.is_empty() {
            return 0.0;
        }
        let hit: BTreeSet<&str> = self
            .samples
            .iter()
            .filter_map(|s| s.landed_rack())
            .collect();
        let hit = self
            .racks
            .iter()
            .filter(|r| hit.contains(r.as_str()))
            .count();
        hit as f64 / self.racks.len() as f64
    }
}

/// An axis-aligned box around one rack (world frame, metres), to give anchor points to racks.
#[derive(Clone, Debug, PartialEq)]
pub struct RackRegion {
    /// The rack's name (`rack0`, …).
    pub name: String,
    /// Lower corner, metres.
    pub min_m: Point3<f32>,
    /// Upper corner, metres.
    pub max_m: Point3<f32>,
}

impl RackRegion {
    /// Euclidean distance from `p` to the box (0 inside), metres.
    pub fn distance_m(&self, p: &Point3<f32>) -> f32 {
        let mut d2 = 0.0;
        for k in 0..3 {
            let excess = (self.min_m[k] - p[k]).max(0.0).max(p[k] - self.max_m[k]);
            d2 += excess * excess;
        }
        d2.sqrt()
    }
}

/// One region per anchor mesh part (one per rack), the bounding box of its vertices.
pub fn rack_regions_from_meshes(anchor_meshes: &[Mesh]) -> Vec<RackRegion> {
    anchor_meshes
        .iter()
        .filter(|m| !m.vertices_m.is_empty())
        .map(|m| {
            let mut min = m.vertices_m[0];
            let mut max = m.vertices_m[0];
            for v in &m.vertices_m {
                min = min.inf(v);
                max = max.sup(v);
            }
            RackRegion {
                name: m.part.clone(),
                min_m: min,
                max_m: max,
            }
        })
        .collect()
}

/// Without meshes: one point region per target at the placed action centroid
/// (`transform · centroid(X_A)`), named by the target's rack.
pub fn rack_regions_from_targets(
    targets: &[Target],
    action_centroid_m: &Point3<f64>,
) -> Vec<RackRegion> {
    targets
        .iter()
        .map(|t| {
            let c = (t.transform * action_centroid_m).cast::<f32>();
            RackRegion {
                name: rack_of(&t.name).to_owned(),
                min_m: c,
                max_m: c,
            }
        })
        .collect()
}

/// The prior's anchor mass per rack: the sum of p(z_B = j | X) over the anchor points whose
/// nearest region is that rack's, for each name of `racks` (in that order). Points of racks not
/// in `racks` count for none.
pub fn mass_per_rack(
    anchor_points_m: &[Point3<f32>],
    prior_anchor: &[f32],
    regions: &[RackRegion],
    racks: &[String],
) -> Vec<f64> {
    let mut mass = vec![0.0f64; racks.len()];
    if regions.is_empty() {
        return mass;
    }
    for (p, &prob) in anchor_points_m.iter().zip(prior_anchor) {
        let nearest = regions
            .iter()
            .min_by(|a, b| a.distance_m(p).total_cmp(&b.distance_m(p)))
            .expect("regions is not empty");
        if let Some(i) = racks.iter().position(|r| *r == nearest.name) {
            mass[i] += f64::from(prob);
        }
    }
    mass
}

/// The comparison table's row: one model on scenes with one number of racks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Model label (e.g. `TAX-PoseD (learned prior)`).
    pub model: String,
    /// Racks per scene.
    pub racks: usize,
    /// Episodes evaluated.
    pub episodes: usize,
    /// Samples per episode, K.
    pub samples: usize,
    /// Share of episodes whose first sample succeeded (the paper's place success).
    pub place_success: f64,
    /// Share of episodes where at least one of the K samples succeeded.
    pub best_of_k_success: f64,
    /// Mean over episodes of the share of the K samples that succeed: the expected place
    /// success of one draw, with less variance than `place_success` (which uses one draw per
    /// episode). `None` without episodes, and in reports written before it.
    #[serde(default)]
    pub sample_success: Option<f64>,
    /// Its standard error over the episodes (`None` with fewer than 2).
    #[serde(default)]
    pub sample_success_se: Option<f64>,
    /// Share of episodes whose most plausible sample, by the observation-only ranking
    /// ([`crate::ranking::RANKING`]), succeeded: what a robot that ranks its K samples and
    /// executes the top one gets. `None` where the samples carry no plausibility (reports
    /// written before it).
    #[serde(default)]
    pub ranked_success: Option<f64>,
    /// Mean rotation error of the first sample to its closest target, degrees.
    pub rotation_error_deg_mean: f64,
    /// Median of the same, degrees.
    pub rotation_error_deg_median: f64,
    /// Mean translation error of the first sample to its closest target, metres.
    pub translation_error_m_mean: f64,
    /// Median of the same, metres.
    pub translation_error_m_median: f64,
    /// Mean of the first sample's [`SampleScore::centroid_error_m`], metres (`None` where no
    /// first sample has it: reports written before it).
    #[serde(default)]
    pub centroid_error_m_mean: Option<f64>,
    /// Median of the same, metres.
    #[serde(default)]
    pub centroid_error_m_median: Option<f64>,
    /// Mean over episodes of the share of racks that at least one of the K samples landed on.
    pub coverage: f64,
    /// Mean over episodes of the prior's anchor mass on each rack, racks sorted by name (None
    /// for TAX-Pose).
    pub prior_mass_per_rack: Option<Vec<f64>>,
    /// Means of the latent sweep's figures over the episodes (`eval --sweep`); None without.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepScore>,
}

impl Summary {
    /// Aggregates the episodes of one model and one rack count.
    pub fn new(model: &str, racks: usize, episodes: &[EpisodeScore]) -> Self {
        let n = episodes.len().max(1) as f64;
        let firsts: Vec<&SampleScore> = episodes.iter().filter_map(|e| e.samples.first()).collect();
        let rot: Vec<f64> = firsts.iter().filter_map(|s| s.rotation_error_deg).collect();
        let trans: Vec<f64> = firsts
            .iter()
            .filter_map(|s| s.translation_error_m)
            .collect();
        let at_centroid: Vec<f64> = firsts.iter().filter_map(|s| s.centroid_error_m).collect();
        let shares: Vec<f64> = episodes.iter().map(EpisodeScore::success_share).collect();
        let prior_mass_per_rack =
            if !episodes.is_empty() && episodes.iter().all(|e| e.prior_mass.is_some()) {
                let width = episodes.iter().map(|e| e.racks.len()).max().unwrap_or(0);
                let mut sum = vec![0.0; width];
                for e in episodes {
                    for (s, m) in sum.iter_mut().zip(e.prior_mass.as_deref().unwrap_or(&[])) {
                        *s += m;
                    }
                }
                Some(sum.into_iter().map(|s| s / n).collect())
            } else {
                None
            };
        Self {
            model: model.to_owned(),
            racks,
            episodes: episodes.len(),
            samples: episodes.iter().map(|e| e.samples.len()).max().unwrap_or(0),
            place_success: episodes.iter().filter(|e| e.first_success()).count() as f64 / n,
            best_of_k_success: episodes.iter().filter(|e| e.any_success()).count() as f64 / n,
            sample_success: (!shares.is_empty()).then(|| mean(&shares)),
            sample_success_se: (shares.len() >= 2).then(|| standard_error(&shares)),
            ranked_success: ranked_success(episodes),
            rotation_error_deg_mean: mean(&rot),
            rotation_error_deg_median: median(&rot),
            translation_error_m_mean: mean(&trans),
            translation_error_m_median: median(&trans),
            centroid_error_m_mean: (!at_centroid.is_empty()).then(|| mean(&at_centroid)),
            centroid_error_m_median: (!at_centroid.is_empty()).then(|| median(&at_centroid)),
            coverage: episodes.iter().map(EpisodeScore::coverage).sum::<f64>() / n,
            prior_mass_per_rack,
            sweep: mean_sweep(episodes),
        }
    }
}

/// The share of episodes whose top sample by [`crate::ranking::RANKING`] succeeded, where
/// every sample of every episode has its plausibility.
fn ranked_success(episodes: &[EpisodeScore]) -> Option<f64> {
    let mut hits = 0usize;
    for e in episodes {
        let plaus: Option<Vec<Plausibility>> = e.samples.iter().map(|s| s.plausibility).collect();
        let plaus = plaus.filter(|p| !p.is_empty())?;
        let top = rank(&plaus, RANKING)[0];
        hits += usize::from(e.samples[top].success == Some(true));
    }
    (!episodes.is_empty()).then(|| hits as f64 / episodes.len() as f64)
}

/// The mean sweep figures, where every episode has them.
fn mean_sweep(episodes: &[EpisodeScore]) -> Option<SweepScore> {
    let all: Option<Vec<SweepScore>> = episodes.iter().map(|e| e.sweep).collect();
    let all = all.filter(|v| !v.is_empty())?;
    let m = |f: fn(&SweepScore) -> f64| mean(&all.iter().map(f).collect::<Vec<_>>());
    Some(SweepScore {
        success_under_prior: m(|s| s.success_under_prior),
        uniform_share: m(|s| s.uniform_share),
        best_possible: m(|s| s.best_possible),
    })
}

/// Standard error of the mean, `sd / √n` with the n − 1 estimator; NaN for fewer than 2 values.
pub fn standard_error(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return f64::NAN;
    }
    let m = mean(v);
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64;
    (var / v.len() as f64).sqrt()
}

/// Mean; NaN for an empty slice.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Median (mean of the middle two for an even count); NaN for an empty slice.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        0.5 * (s[m - 1] + s[m])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::MeshObject;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn target(name: &str, x: f64) -> Target {
        Target {
            name: name.into(),
            transform: Isometry3::translation(x, 0.0, 0.0),
        }
    }

    fn sample(success: bool, closest: &str, rot: f64) -> SampleScore {
        SampleScore {
            success: Some(success),
            failure: (!success).then(|| "fell".to_string()),
            closest_target: Some(closest.into()),
            rotation_error_deg: Some(rot),
            translation_error_m: Some(rot / 100.0),
            centroid_error_m: Some(rot / 1000.0),
            plausibility: None,
        }
    }

    #[test]
    fn rack_names_come_from_target_names() {
        assert_eq!(rack_of("rack1/peg0"), "rack1");
        assert_eq!(rack_of("rack2"), "rack2");
        let targets = [
            target("rack1/peg0", 0.0),
            target("rack0/peg0", 1.0),
            target("rack1/peg1", 2.0),
        ];
        assert_eq!(racks_of(&targets), vec!["rack0", "rack1"]);
    }

    #[test]
    fn sample_score_measures_error_to_the_closest_target() {
        let targets = [target("rack0/peg0", 0.0), target("rack1/peg0", 1.0)];
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 10f64.to_radians());
        let predicted = Isometry3::from_parts(Translation3::new(1.02, 0.0, 0.0), turn);
        // The mug observed 0.5 m from the world origin along y.
        let centroid = Point3::new(0.0, 0.5, 0.0);
        let s = SampleScore::new(&predicted, &targets, Some(&centroid), Some(true), None);
        assert_eq!(s.closest_target.as_deref(), Some("rack1/peg0"));
        assert!((s.rotation_error_deg.unwrap() - 10.0).abs() < 1e-9);
        assert!((s.translation_error_m.unwrap() - 0.02).abs() < 1e-9);
        // At the centroid: the 2 cm shift plus the 10° turn about the origin, 0.5 m away.
        let expected = (predicted * centroid - Point3::new(1.0, 0.5, 0.0)).norm();
        assert!(expected > 0.06, "{expected}");
        assert!((s.centroid_error_m.unwrap() - expected).abs() < 1e-12);
        assert_eq!(s.landed_rack(), Some("rack1"));
        let failed = SampleScore::new(
            &predicted,
            &targets,
            Some(&centroid),
            Some(false),
            Some("collision".into()),
        );
        assert_eq!(failed.landed_rack(), None);
        let without_centroid = SampleScore::new(&predicted, &targets, None, Some(true), None);
        assert_eq!(without_centroid.centroid_error_m, None);
        let none = SampleScore::new(&predicted, &[], Some(&centroid), None, None);
        assert_eq!((none.closest_target, none.rotation_error_deg), (None, None));
        assert_eq!(none.centroid_error_m, None);
    }

    #[test]
    fn episode_success_and_coverage() {
        let racks = vec![
            "rack0".to_string(),
            "rack1".to_string(),
            "rack2".to_string(),
        ];
        let e = EpisodeScore {
            name: "e".into(),
            racks: racks.clone(),
            samples: vec![
                sample(false, "rack0/peg0", 40.0),
                sample(true, "rack1/peg0", 2.0),
                sample(true, "rack1/peg1", 3.0),
                sample(true, "rack2/peg0", 1.0),
                sample(false, "rack0/peg0", 1.0), // near rack0 but failed: does not cover it
            ],
            prior_mass: Some(vec![0.2, 0.3, 0.5]),
            sweep: None,
        };
        assert!(!e.first_success());
        assert!(e.any_success());
        assert!((e.coverage() - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn ranked_success_takes_the_most_plausible_sample() {
        // Larger on every score: first under any ranking but the draw order.
        let plaus = |pushed_m: f64| Plausibility {
            fit_residual_m: 0.0,
            pushed_m,
            probe_push_m: pushed_m,
            contact_m: pushed_m,
            support_share: 0.1,
            latent_probability: 1.0,
            agreement: 0.0,
        };
        let with = |s: SampleScore, p: f64| SampleScore {
            plausibility: Some(plaus(p)),
            ..s
        };
        let episode = |samples: Vec<SampleScore>| EpisodeScore {
            name: "e".into(),
            racks: vec!["rack0".into()],
            samples,
            prior_mass: None,
            sweep: None,
        };
        // The first sample fails; the one the ranking puts first hangs.
        let a = episode(vec![
            with(sample(false, "rack0/peg0", 1.0), 0.001),
            with(sample(true, "rack0/peg0", 1.0), 0.008),
        ]);
        let b = episode(vec![
            with(sample(false, "rack0/peg0", 1.0), 0.008),
            with(sample(true, "rack0/peg0", 1.0), 0.001),
        ]);
        let row = Summary::new("m", 1, &[a.clone(), b]);
        assert_eq!(row.place_success, 0.0);
        assert_eq!(row.ranked_success, Some(0.5));
        // Without plausibility (an old report) there is no ranked figure.
        let mut old = a;
        old.samples[1].plausibility = None;
        assert_eq!(Summary::new("m", 1, &[old]).ranked_success, None);
    }

    #[test]
    fn summary_aggregates_first_samples_and_means() {
        let racks = vec!["rack0".to_string(), "rack1".to_string()];
        let a = EpisodeScore {
            name: "a".into(),
            racks: racks.clone(),
            samples: vec![
                sample(true, "rack0/peg0", 2.0),
                sample(true, "rack1/peg0", 4.0),
            ],
            prior_mass: Some(vec![0.4, 0.6]),
            sweep: None,
        };
        let b = EpisodeScore {
            name: "b".into(),
            racks: racks.clone(),
            samples: vec![
                sample(false, "rack0/peg0", 30.0),
                sample(true, "rack0/peg0", 1.0),
            ],
            prior_mass: Some(vec![0.8, 0.2]),
            sweep: None,
        };
        let c = EpisodeScore {
            name: "c".into(),
            racks,
            samples: vec![
                sample(false, "rack1/peg0", 10.0),
                sample(false, "rack1/peg0", 9.0),
            ],
            prior_mass: Some(vec![0.5, 0.5]),
            sweep: None,
        };
        let s = Summary::new("m", 2, &[a, b, c]);
        assert_eq!((s.episodes, s.samples, s.racks), (3, 2, 2));
        assert!((s.place_success - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.best_of_k_success - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.rotation_error_deg_mean - 14.0).abs() < 1e-12);
        assert!((s.rotation_error_deg_median - 10.0).abs() < 1e-12);
        assert!((s.translation_error_m_mean - 0.14).abs() < 1e-12);
        assert!((s.coverage - (1.0 + 0.5 + 0.0) / 3.0).abs() < 1e-12);
        // Shares 1, 0.5, 0: mean 0.5, sd 0.5, se 0.5 / √3.
        assert!((s.sample_success.unwrap() - 0.5).abs() < 1e-12);
        assert!((s.sample_success_se.unwrap() - 0.5 / 3f64.sqrt()).abs() < 1e-12);
        let mass = s.prior_mass_per_rack.unwrap();
        assert!((mass[0] - 1.7 / 3.0).abs() < 1e-12 && (mass[1] - 1.3 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn summary_without_prior_or_episodes() {
        let e = EpisodeScore {
            name: "a".into(),
            racks: vec!["rack0".into()],
            samples: vec![sample(true, "rack0/peg0", 1.0)],
            prior_mass: None,
            sweep: None,
        };
        assert_eq!(Summary::new("tax-pose", 1, &[e]).prior_mass_per_rack, None);
        let empty = Summary::new("m", 1, &[]);
        assert_eq!(empty.place_success, 0.0);
        assert!(empty.rotation_error_deg_mean.is_nan());
    }

    #[test]
    fn prior_mass_goes_to_the_nearest_rack_box() {
        let mesh = |part: &str, x: f32| Mesh {
            object: MeshObject::Anchor,
            part: part.into(),
            vertices_m: vec![Point3::new(x, 0.0, 0.0), Point3::new(x + 0.1, 0.1, 0.5)],
            triangles: vec![],
        };
        let regions = rack_regions_from_meshes(&[mesh("rack0", 0.0), mesh("rack1", 1.0)]);
        assert_eq!(regions[1].min_m, Point3::new(1.0, 0.0, 0.0));
        assert_eq!(regions[0].distance_m(&Point3::new(0.05, 0.05, 0.2)), 0.0);
        let points = [
            Point3::new(0.05, 0.05, 0.45), // inside rack0
            Point3::new(0.3, 0.0, 0.0),    // nearer rack0
            Point3::new(0.8, 0.0, 0.0),    // nearer rack1
            Point3::new(1.05, 0.05, 0.1),  // inside rack1
        ];
        let probs = [0.1, 0.2, 0.3, 0.4];
        let racks = vec!["rack0".to_string(), "rack1".to_string()];
        let mass = mass_per_rack(&points, &probs, &regions, &racks);
        assert!(
            (mass[0] - 0.3).abs() < 1e-6 && (mass[1] - 0.7).abs() < 1e-6,
            "{mass:?}"
        );

        // Fallback from targets: regions at the placed action centroid.
        let targets = [target("rack0/peg0", 0.0), target("rack1/peg0", 1.0)];
        let regions = rack_regions_from_targets(&targets, &Point3::new(0.0, 0.0, 0.3));
        assert_eq!(regions[1].min_m, Point3::new(1.0, 0.0, 0.3));
        let mass = mass_per_rack(&points, &probs, &regions, &racks);
        assert!(
            (mass[0] - 0.3).abs() < 1e-6 && (mass[1] - 0.7).abs() < 1e-6,
            "{mass:?}"
        );
        assert_eq!(mass_per_rack(&points, &probs, &[], &racks), vec![0.0, 0.0]);
    }

    #[test]
    fn median_and_mean() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(mean(&[1.0, 2.0]), 1.5);
        assert!(median(&[]).is_nan());
    }
}
