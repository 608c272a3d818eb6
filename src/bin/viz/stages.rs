//! The real stages of a run: the episode readers, the model's `Predictor` and the physics oracle.

use crate::args::{Config, Input, Weights};
use crate::pipeline::{Predicted, Stages};
use anyhow::{bail, Context, Result};
use std::time::Instant;
use taxposed::episode::{read_episode, read_ply_pair, Episode, ReadOptions};
use taxposed::infer::Predictor;
use taxposed::sim::oracle::{Oracle, Outcome};
use taxposed::viz::report::ModelInfo;
use taxposed::viz::Verdict;

/// Readers, model and oracle for one run.
pub struct RealStages {
    predictor: Predictor,
    read: ReadOptions,
    samples: usize,
    seed: u64,
}

impl RealStages {
    /// Load the model (`--weights`, else the shipped default).
    pub fn new(config: &Config) -> Result<Self> {
        let path = match &config.weights {
            Weights::Given(p) => p.clone(),
            Weights::Default => {
                let p = Predictor::default_weights();
                if !weights_exist(&p) {
                    bail!(
                        "no trained weights at {} (the default); pass --weights PATH, or train them with `taxposed train`",
                        p.display()
                    );
                }
                p
            }
        };
        let predictor = Predictor::load(&path)
            .with_context(|| format!("loading weights {}", path.display()))?;
        Ok(Self {
            predictor,
            read: ReadOptions {
                at_s: config.read.at_s,
                action_topic: config.read.action_topic.clone(),
                anchor_topic: config.read.anchor_topic.clone(),
            },
            samples: config.samples,
            seed: config.seed,
        })
    }

    /// The report's `model` block.
    pub fn model_info(&self) -> ModelInfo {
        ModelInfo {
            name: "taxposed".into(),
            config: self.predictor.config().name.clone(),
            weights_sha256: self.predictor.weights_sha256(),
            backend: self.predictor.backend_name().into(),
        }
    }
}

fn weights_exist(p: &std::path::Path) -> bool {
    p.exists() || p.with_extension("bpk").exists()
}

/// The oracle's outcome as the recording shows it.
pub fn verdict(o: &Outcome) -> Verdict {
    Verdict {
        success: o.success,
        failure: o.failure.as_ref().map(|f| f.as_str().to_owned()),
        reason: o.to_string(),
    }
}

/// The oracle on every sample, the samples split over the available cores (each check is
/// independent and deterministic, so the result does not depend on the split).
fn judge_all(oracle: &Oracle, samples: &[taxposed::infer::Sample]) -> Vec<Option<Verdict>> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, samples.len().max(1));
    let per = samples.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = samples
            .chunks(per)
            .map(|chunk| {
                let handle = scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|s| Some(verdict(&oracle.check(&s.transform))))
                        .collect::<Vec<_>>()
                });
                (chunk.len(), handle)
            })
            .collect();
        // A check that panicked leaves its samples unjudged rather than shifting the others.
        handles
            .into_iter()
            .flat_map(|(n, h)| h.join().unwrap_or_else(|_| vec![None; n]))
            .collect()
    })
}

impl Stages for RealStages {
    fn load(&self, input: &Input) -> Result<Episode> {
        Ok(match input {
            Input::Episode(p) => read_episode(p, &self.read)?,
            Input::PlyPair { action, anchor } => read_ply_pair(action, anchor)?,
        })
    }

    fn predict(&self, episode: &Episode) -> Result<Predicted> {
        let mut prediction = self
            .predictor
            .predict(&episode.observation, self.samples, self.seed)
            .context("model")?;
        if let Some(demo) = &episode.demo {
            prediction.posterior =
                Some(self.predictor.posterior(demo).context("posterior q(z|Y)")?);
        }
        Ok(Predicted {
            prediction,
            verdicts: Vec::new(),
            oracle_ms: 0.0,
        })
    }

    fn judge(&self, episode: &Episode, predicted: &mut Predicted) {
        let t = Instant::now();
        predicted.verdicts = if episode.meshes.action.is_empty() || episode.meshes.anchor.is_empty()
        {
            Vec::new()
        } else {
            match Oracle::new(&episode.meshes.action, &episode.meshes.anchor) {
                Ok(oracle) => judge_all(&oracle, &predicted.prediction.samples),
                Err(e) => {
                    eprintln!(
                        "viz: warning: {}: no oracle ({e}); placements not judged",
                        episode.source.display()
                    );
                    Vec::new()
                }
            }
        };
        predicted.oracle_ms = t.elapsed().as_secs_f64() * 1e3;
    }
}
