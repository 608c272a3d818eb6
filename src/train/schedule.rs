//! The training configuration and schedule (method.md): stage 1 trains q(z|Y) and the decoder,
//! stage 2 adds the learned prior p(z|X); Adam with global-norm gradient clipping.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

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
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Global gradient-norm clip (all parameters together).
    pub clip_norm: f64,
    /// Adam ε.
    pub adam_epsilon: f32,
    /// Racks per training scene (the paper trains on 2).
    pub racks: usize,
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
            clip_norm: 1e-3,
            adam_epsilon: 1e-8,
            racks: 2,
            data_dir: None,
            episode_share: 0.5,
            checkpoint_every_s: 300.0,
            log_every: 10,
            snapshot_every: 200,
            producers: 2,
            queue_batches: 2,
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

    /// Checks the numbers; the first problem as a sentence.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            (self.steps > 0, "steps must be at least 1"),
            (self.batch_size > 0, "batch size must be at least 1"),
            (
                self.learning_rate > 0.0 && self.learning_rate.is_finite(),
                "learning rate must be positive",
            ),
            (self.clip_norm > 0.0, "clip norm must be positive"),
            (self.racks >= 1, "racks must be at least 1"),
            (
                (0.0..=1.0).contains(&self.episode_share),
                "episode share must be in [0, 1]",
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
}
