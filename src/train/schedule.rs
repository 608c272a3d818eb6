//! The training configuration and schedule (method.md): stage 1 trains q(z|Y) and the decoder,
//! stage 2 adds the learned prior p(z|X); Adam with global-norm gradient clipping.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::sim::MugPose;

/// Everything about a training run besides the model's sizes. Stored in every checkpoint, so a
/// resumed run goes on with the same schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Total optimiser steps.
    pub steps: u64,
    /// Steps of stage 1 (q(z|Y) + decoder, KL(q‖uniform)); the learned prior trains from this
    /// step on. Ignored (one stage) for the uniform-prior and TAX-Pose variants.
    pub stage1_steps: u64,
    /// Examples per step.
    pub batch_size: usize,
    /// Adam learning rate: the peak, reached after `warmup_steps`.
    pub learning_rate: f64,
    /// Learning rate at the last step; the rate falls from `learning_rate` to it on a cosine
    /// after the warm-up. `None` (and checkpoints written before this field): constant rate.
    #[serde(default)]
    pub final_learning_rate: Option<f64>,
    /// Steps of linear warm-up from `learning_rate / 10` (0: none).
    #[serde(default)]
    pub warmup_steps: u64,
    /// Global gradient-norm clip (all parameters together).
    pub clip_norm: f64,
    /// Weight of KL(q(z|Y) ‖ uniform) after its warm-up (the reference's 1; checkpoints
    /// written before this field read as 1).
    #[serde(default = "one")]
    pub kl_weight: f64,
    /// Steps over which the KL weight rises linearly from 0 to `kl_weight` (KL annealing, so
    /// the posterior can leave the uniform distribution before the KL pulls it back; 0: none).
    #[serde(default)]
    pub kl_warmup_steps: u64,
    /// Adam ε.
    pub adam_epsilon: f32,
    /// Racks per training scene (the paper trains on 2); with `rack_mix`, the count whose
    /// scenes get `points_anchor` anchor points.
    pub racks: usize,
    /// A mixed-rack training set: each batch's sim scenes draw their rack count from this
    /// list, at the anchor density of a `racks`-rack scene (`train::data::ExampleMaker`).
    /// Empty: always `racks` (and checkpoints written before this field read as empty).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rack_mix: Vec<usize>,
    /// How sim examples pose the mug in X (checkpoints written before this field read as
    /// the paper's arbitrary poses).
    #[serde(default)]
    pub mug_pose: MugPose,
    /// Steps of a rotation curriculum (0: none): with [`MugPose::Arbitrary`], the mug's axis in
    /// the sim examples of step `s` tilts at most π·s/N from upright, any rotation from step N
    /// on (see [`TrainConfig::max_tilt_at`]). Checkpoints written before this field read as 0.
    #[serde(default)]
    pub tilt_curriculum_steps: u64,
    /// Share of sim examples whose mug cloud is the episode cameras' view of the mug in its X
    /// pose (`sim::SampleOptions::camera_view_share`); 0 (and checkpoints written before this
    /// field): the paper's whole-surface clouds only.
    #[serde(default)]
    pub camera_view_share: f64,
    /// Share of those camera-view examples with the mug standing upright in X
    /// (`sim::SampleOptions::camera_upright_share`).
    #[serde(default)]
    pub camera_upright_share: f64,
    /// Weights (`.bpk`, with the `.json` config beside it) the network started from instead
    /// of a random initialisation (`--init`; fine-tuning). The optimiser starts fresh.
    #[serde(default)]
    pub init_weights: Option<PathBuf>,
    /// Episode files (with a demo Y) to draw examples from besides the sim (`--data DIR`).
    pub data_dir: Option<PathBuf>,
    /// Share of examples taken from `data_dir` when it is given, in [0, 1].
    pub episode_share: f64,
    /// Wall-clock seconds between checkpoints.
    pub checkpoint_every_s: f64,
    /// Steps between log records (loss averages over them).
    pub log_every: u64,
    /// Steps between prior snapshots (0: none).
    pub snapshot_every: u64,
    /// Data producer threads.
    pub producers: usize,
    /// Batches each producer may prepare ahead.
    pub queue_batches: usize,
    /// Shards each batch is split into, each shard's loss and backward on its own thread
    /// (`model::sharded`); 1 (and checkpoints written before this field): the whole batch on
    /// the calling thread. A run is deterministic for its shard count, so `--resume` keeps it.
    #[serde(default = "one_shard")]
    pub shards: usize,
}

fn one() -> f64 {
    1.0
}

fn one_shard() -> usize {
    1
}

impl TrainConfig {
    /// The CPU default: batch 8, Adam lr 1e-4, clip 1e-3 (the reference's), 2-rack scenes,
    /// half the steps in stage 1, a checkpoint every 5 minutes.
    pub fn cpu_default(steps: u64) -> Self {
        Self {
            steps,
            stage1_steps: steps / 2,
            batch_size: 8,
            learning_rate: 1e-4,
            final_learning_rate: None,
            warmup_steps: 0,
            clip_norm: 1e-3,
            kl_weight: 1.0,
            kl_warmup_steps: 0,
            adam_epsilon: 1e-8,
            racks: 2,
            rack_mix: Vec::new(),
            mug_pose: MugPose::Arbitrary,
            tilt_curriculum_steps: 0,
            camera_view_share: 0.0,
            camera_upright_share: 0.0,
            init_weights: None,
            data_dir: None,
            episode_share: 0.5,
            checkpoint_every_s: 300.0,
            log_every: 10,
            snapshot_every: 200,
            producers: 2,
            queue_batches: 2,
            shards: 1,
        }
    }

    /// The training stage (1 or 2) of step `step` for a model with (`learned_prior` = true) or
    /// without a learned prior.
    pub fn stage_of(&self, step: u64, learned_prior: bool) -> u8 {
        if learned_prior && step >= self.stage1_steps {
            2
        } else {
            1
        }
    }

    /// The Adam learning rate of step `step` (0-based): linear warm-up from a tenth of the peak
    /// over `warmup_steps`, then a cosine from the peak to `final_learning_rate` at the last
    /// step, or the peak throughout when no final rate is set.
    pub fn learning_rate_at(&self, step: u64) -> f64 {
        let peak = self.learning_rate;
        if step < self.warmup_steps {
            let f = (step + 1) as f64 / self.warmup_steps as f64;
            return peak * (0.1 + 0.9 * f);
        }
        match self.final_learning_rate {
            None => peak,
            Some(end) => {
                let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
                let t = ((step - self.warmup_steps) as f64 / span).min(1.0);
                end + (peak - end) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }

    /// The factor on KL(q ‖ uniform) at step `step`: `kl_weight`, reached linearly from 0 over
    /// `kl_warmup_steps`.
    pub fn kl_weight_at(&self, step: u64) -> f64 {
        if step < self.kl_warmup_steps {
            self.kl_weight * step as f64 / self.kl_warmup_steps as f64
        } else {
            self.kl_weight
        }
    }

    /// The bound on the sim mug's tilt from upright in the batch of step `step`, radians:
    /// π·step/`tilt_curriculum_steps` while `step` < `tilt_curriculum_steps`, else `None` (any
    /// rotation; also when there is no curriculum).
    pub fn max_tilt_at(&self, step: u64) -> Option<f64> {
        (step < self.tilt_curriculum_steps)
            .then(|| std::f64::consts::PI * step as f64 / self.tilt_curriculum_steps as f64)
    }

    /// Checks the numbers; the first problem as a sentence.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (self.steps > 0, "steps must be at least 1"),
            (self.batch_size > 0, "batch size must be at least 1"),
            (
                self.learning_rate > 0.0 && self.learning_rate.is_finite(),
                "learning rate must be positive",
            ),
            (
                self.final_learning_rate
                    .is_none_or(|r| r > 0.0 && r.is_finite() && r <= self.learning_rate),
                "final learning rate must be positive and at most the learning rate",
            ),
            (self.clip_norm > 0.0, "clip norm must be positive"),
            (
                self.kl_weight >= 0.0 && self.kl_weight.is_finite(),
                "KL weight must be finite and not negative",
            ),
            (self.racks >= 1, "racks must be at least 1"),
            (
                self.rack_mix
                    .iter()
                    .all(|r| (1..=crate::sim::scene::MAX_RACKS).contains(r)),
                "every rack count of the mix must be between 1 and 8",
            ),
            (
                self.tilt_curriculum_steps == 0 || self.mug_pose == MugPose::Arbitrary,
                "a tilt curriculum needs the arbitrary mug pose",
            ),
            (
                (0.0..=1.0).contains(&self.episode_share),
                "episode share must be in [0, 1]",
            ),
            (
                (0.0..=1.0).contains(&self.camera_view_share)
                    && (0.0..=1.0).contains(&self.camera_upright_share),
                "camera-view shares must be in [0, 1]",
            ),
            (
                self.checkpoint_every_s > 0.0,
                "checkpoint interval must be positive",
            ),
            (self.log_every > 0, "log interval must be at least 1"),
            (
                self.producers > 0 && self.queue_batches > 0,
                "producers and queue must be at least 1",
            ),
            (
                self.shards >= 1 && self.shards <= self.batch_size,
                "shards must be between 1 and the batch size",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, why)) => Err(why.to_string()),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_switch_at_stage1_steps_only_with_a_learned_prior() {
        let c = TrainConfig::cpu_default(100);
        assert_eq!(c.stage1_steps, 50);
        assert_eq!(c.stage_of(49, true), 1);
        assert_eq!(c.stage_of(50, true), 2);
        assert_eq!(c.stage_of(99, false), 1);
        assert!(c.validate().is_ok());
        let bad = TrainConfig { batch_size: 0, ..c };
        assert_eq!(bad.validate().unwrap_err(), "batch size must be at least 1");
    }

    #[test]
    fn a_rack_mix_holds_only_counts_the_sim_builds() {
        let c = TrainConfig::cpu_default(100);
        let mixed = TrainConfig {
            rack_mix: vec![1, 2, 3],
            ..c.clone()
        };
        assert!(mixed.validate().is_ok());
        for bad in [0, 9] {
            let bad = TrainConfig {
                rack_mix: vec![1, bad],
                ..c.clone()
            };
            assert_eq!(
                bad.validate().unwrap_err(),
                "every rack count of the mix must be between 1 and 8"
            );
        }
        // A run without a mix writes the same checkpoint JSON as before the field existed.
        assert!(!serde_json::to_string(&c).unwrap().contains("rack_mix"));
    }

    #[test]
    fn tilt_curriculum_rises_to_any_rotation_and_needs_the_arbitrary_pose() {
        let none = TrainConfig::cpu_default(100);
        assert_eq!(none.max_tilt_at(0), None);
        let c = TrainConfig {
            tilt_curriculum_steps: 40,
            ..TrainConfig::cpu_default(100)
        };
        assert_eq!(c.max_tilt_at(0), Some(0.0));
        let half = c.max_tilt_at(20).expect("inside the curriculum");
        assert!((half - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(c.max_tilt_at(39).expect("inside") < std::f64::consts::PI);
        assert_eq!(c.max_tilt_at(40), None);
        assert!(c.validate().is_ok());
        let upright = TrainConfig {
            mug_pose: MugPose::Upright,
            ..c
        };
        assert_eq!(
            upright.validate().unwrap_err(),
            "a tilt curriculum needs the arbitrary mug pose"
        );
    }

    #[test]
    fn learning_rate_warms_up_then_follows_a_cosine_to_the_final_rate() {
        let constant = TrainConfig::cpu_default(100);
        assert_eq!(constant.learning_rate_at(0), 1e-4);
        assert_eq!(constant.learning_rate_at(99), 1e-4);
        let c = TrainConfig {
            learning_rate: 1e-3,
            final_learning_rate: Some(1e-5),
            warmup_steps: 10,
            ..TrainConfig::cpu_default(110)
        };
        assert!((c.learning_rate_at(0) - 1e-3 * 0.19).abs() < 1e-12);
        assert!((c.learning_rate_at(9) - 1e-3).abs() < 1e-12);
        assert!((c.learning_rate_at(10) - 1e-3).abs() < 1e-12);
        // Half-way through the cosine: the mean of the two rates.
        assert!((c.learning_rate_at(60) - (1e-3 + 1e-5) / 2.0).abs() < 1e-12);
        assert!((c.learning_rate_at(110) - 1e-5).abs() < 1e-12);
        let rates: Vec<f64> = (10..110).map(|s| c.learning_rate_at(s)).collect();
        assert!(rates.windows(2).all(|w| w[1] <= w[0]), "{rates:?}");
        let bad = TrainConfig {
            final_learning_rate: Some(2e-3),
            ..c
        };
        assert!(bad.validate().unwrap_err().contains("final learning rate"));
    }

    #[test]
    fn kl_weight_rises_from_zero_over_its_warm_up() {
        let c = TrainConfig {
            kl_weight: 0.5,
            kl_warmup_steps: 100,
            ..TrainConfig::cpu_default(1000)
        };
        assert_eq!(c.kl_weight_at(0), 0.0);
        assert!((c.kl_weight_at(50) - 0.25).abs() < 1e-12);
        assert_eq!(c.kl_weight_at(100), 0.5);
        assert_eq!(c.kl_weight_at(999), 0.5);
        assert_eq!(TrainConfig::cpu_default(10).kl_weight_at(0), 1.0);
        // A checkpoint written before the KL fields existed reads as the reference schedule.
        let mut json = serde_json::to_value(TrainConfig::cpu_default(10)).unwrap();
        let obj = json.as_object_mut().unwrap();
        obj.remove("kl_weight");
        obj.remove("kl_warmup_steps");
        let old: TrainConfig = serde_json::from_value(json).unwrap();
        assert_eq!((old.kl_weight, old.kl_warmup_steps), (1.0, 0));
    }
}
