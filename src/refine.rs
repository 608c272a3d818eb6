//! The local refinement stage after the first stage's push: a second, different network (a
//! TAX-Pose trained on local crops, the `cpu-refine` preset) looks at the observed anchor
//! points near each placement, densely, and predicts the placement again from that view.
//!
//! Running the first stage's exactly equivariant network again on its own output would give the
//! same answer; the refiner differs in what it sees: only the anchor points within
//! [`RefineCrop::radius_m`] of the placed mug (a peg and its post, at the observation's own
//! density, where the first stage sees every rack at about 2 cm spacing), and it was trained on
//! perturbations of demo placements. The crop depends on distances only and the refiner is
//! bi-equivariant, so the whole stage commutes with rigid motions of the scene. It uses the
//! observation only: no meshes, no targets, no oracle.

use std::path::Path;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3};

use crate::episode::{Cloud, Observation};
use crate::geometry::anchor_crop::crop_near;
use crate::geometry::distinct::on_distinct_poses;
use crate::geometry::farthest_point::farthest_point_indices;
use crate::geometry::pose_error::{displacement_m, pose_error};
use crate::geometry::push_out::{push_out_all, PushOut};
use crate::infer::Predictor;
use crate::model::config::{PushOutConfig, RefineCrop, Variant};
use crate::model::ModelError;

/// What the refinement did to one placement.
#[derive(Clone, Debug, PartialEq)]
pub struct Refined {
    /// The placement it started from (`placed_from_observed`, world frame): the first stage's,
    /// after its push.
    pub before: Isometry3<f64>,
    /// The refiner's placement, after the refiner's push where its configuration has one
    /// (world frame).
    pub after: Isometry3<f64>,
    /// The refiner's push, against the whole observed anchor (not only the crop).
    pub push: Option<PushOut>,
    /// `[C, 3]` the observed anchor points in the crop around `before`, the refiner's anchor
    /// (before its own downsampling), world frame, metres.
    pub crop_m: Vec<Point3<f32>>,
}

impl Refined {
    /// How far the refinement moved the observed mug at `observed_m` (its centroid, world
    /// frame), metres.
    pub fn moved_m(&self, observed_m: &Point3<f64>) -> f64 {
        displacement_m(&self.before, &self.after, observed_m)
    }

    /// How far the refinement turned the mug, degrees.
    pub fn turned_deg(&self) -> f64 {
        pose_error(&self.before, &self.after).rotation_deg
    }
}

/// A refiner network and its crop.
#[derive(Debug)]
pub struct Refiner {
    /// The network, with its push taken out (the push runs against the whole anchor here).
    predictor: Predictor,
    crop: RefineCrop,
    push: Option<PushOutConfig>,
}

/// The refiner's pose for one placement (before its push) and its crop (world frame).
type Unpushed = (Isometry3<f64>, Vec<Point3<f32>>);

/// Fewest crop points the refiner is run on; a placement with fewer observed anchor points
/// near it (far from every rack) is left as the first stage made it.
pub const MIN_CROP_POINTS: usize = 16;

impl Refiner {
    /// Wraps a refiner network: its configuration must have a `refine_crop` and be a TAX-Pose
    /// (one answer per crop).
    pub fn new(predictor: Predictor) -> Result<Self, ModelError> {
        let config = predictor.config();
        let Some(crop) = config.refine_crop else {
            return Err(ModelError::BadInput(format!(
                "model config `{}` is not a refiner (it has no refine_crop)",
                config.name
            )));
        };
        if config.variant != Variant::TaxPose {
            return Err(ModelError::BadInput(format!(
                "refiner `{}` must be a TAX-Pose, not {}",
                config.name,
                config.variant.as_str()
            )));
        }
        if config.refiner.is_some() {
            return Err(ModelError::BadInput(format!(
                "refiner `{}` names a refiner of its own",
                config.name
            )));
        }
        let push = config.push_out;
        let mut without_push = config.clone();
        without_push.push_out = None;
        let weights_sha256 = predictor.weights_sha256();
        let predictor = Predictor::from_network(predictor.network().clone(), without_push)
            .with_weights_sha256(weights_sha256);
        Ok(Self {
            predictor,
            crop,
            push,
        })
    }

    /// Loads refiner weights (`.bpk` with its `.json` beside it).
    pub fn load(weights: &Path) -> Result<Arc<Self>, ModelError> {
        Ok(Arc::new(Self::new(Predictor::load(weights)?)?))
    }

    /// SHA-256 of the refiner's `.bpk` file (None for a random initialisation).
    pub fn weights_sha256(&self) -> Option<String> {
        self.predictor.weights_sha256()
    }

    /// The anchor points of `observation` that the refiner sees for the placement
    /// `placed_from_observed` (world frame, metres): those within the crop radius of the
    /// placed action points (the observed action cloud farthest-point sampled to the refiner's
    /// `points_action`).
    pub fn crop(
        &self,
        observation: &Observation,
        placed_from_observed: &Isometry3<f64>,
    ) -> Vec<Point3<f32>> {
        let placed = placed(&self.action_points(observation), placed_from_observed);
        self.crop_with(observation, &anchor_f64(observation), &placed)
    }

    fn action_points(&self, observation: &Observation) -> Vec<Point3<f64>> {
        let n = self.predictor.config().points_action;
        farthest_point_indices(&observation.action.points_m, n)
            .into_iter()
            .map(|i| observation.action.points_m[i].cast::<f64>())
            .collect()
    }

    /// The observed anchor points (`anchor_m`: the same in f64) within the crop radius of
    /// `placed_m`.
    fn crop_with(
        &self,
        observation: &Observation,
        anchor_m: &[Point3<f64>],
        placed_m: &[Point3<f64>],
    ) -> Vec<Point3<f32>> {
        crop_near(anchor_m, placed_m, self.crop.radius_m)
            .into_iter()
            .map(|i| observation.anchor.points_m[i])
            .collect()
    }

    /// The refinement of each placement, in order (equal placements refined once); `None`
    /// where the crop has fewer than [`MIN_CROP_POINTS`] points.
    pub fn refine_all(
        &self,
        observation: &Observation,
        placements: &[Isometry3<f64>],
    ) -> Result<Vec<Option<Refined>>, ModelError> {
        let action = self.action_points(observation);
        let anchor = anchor_f64(observation);
        let mut error = None;
        let out = on_distinct_poses(placements, |distinct| {
            let mut refined: Vec<Option<Unpushed>> = Vec::new();
            for before in distinct {
                match self.refine_one(observation, &action, &anchor, before) {
                    Ok(r) => refined.push(r),
                    Err(e) => {
                        error = Some(e);
                        return vec![None; distinct.len()];
                    }
                }
            }
            let poses: Vec<Isometry3<f64>> = refined.iter().flatten().map(|r| r.0).collect();
            let mut pushes = self
                .push
                .map(|cfg| {
                    push_out_all(
                        &observation.action.points_m,
                        &observation.anchor.points_m,
                        &poses,
                        &cfg,
                    )
                })
                .unwrap_or_default()
                .into_iter();
            distinct
                .iter()
                .zip(refined)
                .map(|(before, r)| {
                    r.map(|(pose, crop_m)| {
                        // One push per refined pose, in order (none without a push).
                        let push = pushes.next();
                        Refined {
                            before: *before,
                            after: push.as_ref().map_or(pose, |p| p.after),
                            push,
                            crop_m,
                        }
                    })
                })
                .collect()
        });
        match error {
            Some(e) => Err(e),
            None => Ok(out),
        }
    }

    /// The refiner's pose for one placement (before its push) and the crop.
    fn refine_one(
        &self,
        observation: &Observation,
        action_m: &[Point3<f64>],
        anchor_m: &[Point3<f64>],
        before: &Isometry3<f64>,
    ) -> Result<Option<Unpushed>, ModelError> {
        let placed_m = placed(action_m, before);
        let crop = self.crop_with(observation, anchor_m, &placed_m);
        if crop.len() < MIN_CROP_POINTS {
            return Ok(None);
        }
        let mut anchor = crop.clone();
        if self.crop.with_placed_action {
            anchor.extend(placed_m.iter().map(|p| p.cast::<f32>()));
        }
        let local = Observation {
            action: observation.action.clone(),
            anchor: Cloud::from_points(anchor),
        };
        let prediction = self.predictor.predict(&local, 1, 0)?;
        Ok(prediction.samples.first().map(|s| (s.transform, crop)))
    }
}

/// `action_m` moved by `placed_from_observed` (world frame, metres).
fn placed(action_m: &[Point3<f64>], placed_from_observed: &Isometry3<f64>) -> Vec<Point3<f64>> {
    action_m.iter().map(|p| placed_from_observed * p).collect()
}

/// The observed anchor points in f64 (world frame, metres).
fn anchor_f64(observation: &Observation) -> Vec<Point3<f64>> {
    observation
        .anchor
        .points_m
        .iter()
        .map(|p| p.cast::<f64>())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cloud(rng: &mut ChaCha8Rng, n: usize, centre: [f32; 3], size_m: f32) -> Cloud {
        Cloud::from_points(
            (0..n)
                .map(|_| {
                    Point3::new(
                        centre[0] + rng.random_range(-size_m..size_m),
                        centre[1] + rng.random_range(-size_m..size_m),
                        centre[2] + rng.random_range(-size_m..size_m),
                    )
                })
                .collect(),
        )
    }

    fn tiny_refiner(radius_m: f64) -> Arc<Refiner> {
        let mut config = ModelConfig::tiny_equi().with_variant_set(Variant::TaxPose);
        config.name = "tiny-refine".into();
        config.refine_crop = Some(RefineCrop {
            radius_m,
            ..RefineCrop::default()
        });
        Arc::new(Refiner::new(Predictor::from_config(&config, 3)).expect("a refiner"))
    }

    #[test]
    fn only_a_taxpose_with_a_crop_is_a_refiner() {
        let first_stage = Predictor::from_config(&ModelConfig::tiny_equi(), 1);
        let err = Refiner::new(first_stage).unwrap_err().to_string();
        assert!(err.contains("not a refiner"), "{err}");
        let mut config = ModelConfig::tiny_equi();
        config.refine_crop = Some(RefineCrop::default());
        let err = Refiner::new(Predictor::from_config(&config, 1))
            .unwrap_err()
            .to_string();
        assert!(err.contains("must be a TAX-Pose"), "{err}");
    }

    #[test]
    fn every_sample_is_refined_from_its_first_stage_placement() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let obs = Observation {
            action: cloud(&mut rng, 60, [0.4, 0.1, 0.2], 0.05),
            anchor: cloud(&mut rng, 200, [0.0, 0.0, 0.1], 0.15),
        };
        let first = Predictor::from_config(&ModelConfig::tiny_equi(), 2);
        let plain = first.predict(&obs, 6, 9).expect("predict");
        let refined = Predictor::from_config(&ModelConfig::tiny_equi(), 2)
            .with_refiner(Some(tiny_refiner(0.5)));
        let out = refined.predict(&obs, 6, 9).expect("predict");
        for (a, b) in plain.samples.iter().zip(&out.samples) {
            let r = b
                .refine
                .as_ref()
                .expect("refined: the crop holds the whole anchor");
            // It starts where the first stage ended, and the sample is its result.
            assert_eq!(r.before, a.transform);
            assert_eq!(b.transform, r.after);
            assert_eq!(b.push, a.push);
            assert!(r.crop_m.len() >= MIN_CROP_POINTS);
            assert!(r.push.is_some(), "the refiner's push (tiny-equi has one)");
        }
        // Deterministic.
        let again = refined.predict(&obs, 6, 9).expect("predict");
        for (a, b) in out.samples.iter().zip(&again.samples) {
            assert_eq!(a.transform, b.transform);
        }
    }

    #[test]
    fn a_placement_far_from_the_anchor_is_left_as_it_was() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let obs = Observation {
            action: cloud(&mut rng, 60, [0.0, 0.0, 0.0], 0.05),
            anchor: cloud(&mut rng, 200, [0.0, 0.0, 0.0], 0.15),
        };
        let refiner = tiny_refiner(0.03);
        let far = Isometry3::from_parts(
            Translation3::new(3.0, 0.0, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, 0.3)),
        );
        let near = Isometry3::identity();
        let out = refiner.refine_all(&obs, &[far, near, far]).expect("refine");
        assert!(
            out[0].is_none() && out[2].is_none(),
            "no anchor point near it"
        );
        let r = out[1].as_ref().expect("the anchor surrounds the mug");
        assert_eq!(r.before, near);
        // The crop is what lies within the radius of the placed mug.
        assert_eq!(refiner.crop(&obs, &near), r.crop_m);
    }

    #[test]
    fn with_the_placed_action_in_its_anchor_the_refiner_answers_differently() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let obs = Observation {
            action: cloud(&mut rng, 60, [0.0, 0.0, 0.0], 0.05),
            anchor: cloud(&mut rng, 200, [0.0, 0.0, 0.0], 0.15),
        };
        let refiner = |with_placed_action: bool| {
            let mut config = ModelConfig::tiny_equi().with_variant_set(Variant::TaxPose);
            config.refine_crop = Some(RefineCrop {
                radius_m: 0.1,
                with_placed_action,
                ..RefineCrop::default()
            });
            Refiner::new(Predictor::from_config(&config, 3)).expect("a refiner")
        };
        let start = [Isometry3::translation(0.01, 0.0, 0.0)];
        let a = refiner(false).refine_all(&obs, &start).unwrap()[0]
            .clone()
            .unwrap();
        let b = refiner(true).refine_all(&obs, &start).unwrap()[0]
            .clone()
            .unwrap();
        // The same crop is reported; the network saw the placed mug besides it.
        assert_eq!(a.crop_m, b.crop_m);
        assert_ne!(a.after, b.after);
    }
}
