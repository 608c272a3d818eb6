//! The real stages of a run: the episode readers, the model's `Predictor` and the physics oracle.

use crate::args::{Config, Input, RefinerChoice, Weights};
use crate::pipeline::{Predicted, Stages};
use anyhow::{bail, Context, Result};
use std::time::Instant;
use taxposed::episode::{read_episode, read_ply_pair, Episode, ReadOptions};
use taxposed::infer::Predictor;
use taxposed::model::on_pool::on_pool;
use taxposed::refine::Refiner;
use taxposed::sim::SimError;
use taxposed::viz::judge::{episode_oracle, judge_samples};
use taxposed::viz::report::ModelInfo;
use taxposed::viz::sweep::{decode_sweep, judge_sweep, SweepMode, SweepVerdicts};

/// Readers, model and oracle for one run.
pub struct RealStages {
    predictor: Predictor,
    read: ReadOptions,
    samples: usize,
    seed: u64,
    sweep: Option<SweepMode>,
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
        let predictor = match &config.refiner {
            RefinerChoice::FromConfig => predictor,
            RefinerChoice::Off => predictor.with_refiner(None),
            RefinerChoice::Given(p) => predictor.with_refiner(Some(
                Refiner::load(p).with_context(|| format!("--refiner {}", p.display()))?,
            )),
        };
        Ok(Self {
            predictor,
            read: ReadOptions {
                at_s: config.read.at_s,
                action_topic: config.read.action_topic.clone(),
                anchor_topic: config.read.anchor_topic.clone(),
            },
            samples: config.samples,
            seed: config.seed,
            sweep: config.sweep,
        })
    }

    /// The model's prediction (and the latent sweep's decodes) for one episode, unjudged.
    fn run_model(&self, episode: &Episode) -> Result<Predicted> {
        // One hand-off to rayon's pool for the whole prediction, not one per parallel op.
        let mut prediction = on_pool(|| {
            self.predictor
                .predict(&episode.observation, self.samples, self.seed)
        })
        .context("model")?;
        // The TAX-Pose baseline has no q(z|Y): its recording simply has no posterior view data.
        let has_latent = self.predictor.config().variant.has_latent();
        if let Some(demo) = episode.demo.as_ref().filter(|_| has_latent) {
            prediction.posterior =
                Some(self.predictor.posterior(demo).context("posterior q(z|Y)")?);
        }
        let sweep = match self.sweep {
            Some(mode) => Some(
                decode_sweep(&self.predictor, &episode.observation, &prediction, mode)
                    .context("latent sweep")?,
            ),
            None => None,
        };
        Ok(Predicted {
            prediction,
            verdicts: Vec::new(),
            oracle: None,
            oracle_ms: 0.0,
            sweep,
            sweep_verdicts: SweepVerdicts::default(),
        })
    }

    /// The report's `model` block.
    pub fn model_info(&self) -> ModelInfo {
        ModelInfo {
            name: "taxposed".into(),
            config: self.predictor.config().name.clone(),
            weights_sha256: self.predictor.weights_sha256(),
            backend: self.predictor.backend_name().into(),
            refiner_sha256: self
                .predictor
                .refiner()
                .map(|r| r.weights_sha256().unwrap_or_else(|| "random".into())),
        }
    }
}

fn weights_exist(p: &std::path::Path) -> bool {
    p.exists() || p.with_extension("bpk").exists()
}

impl Stages for RealStages {
    fn load(&self, input: &Input) -> Result<Episode> {
        Ok(match input {
            Input::Episode(p) => read_episode(p, &self.read)?,
            Input::PlyPair { action, anchor } => read_ply_pair(action, anchor)?,
        })
    }

    fn predict(&self, episode: &Episode) -> Result<Predicted> {
        // The oracle needs only the meshes: it is built on a second thread while the model
        // runs (the decoder leaves a core mostly idle).
        let (predicted, oracle) = std::thread::scope(|scope| {
            let oracle = scope.spawn(|| episode_oracle(episode));
            let predicted = self.run_model(episode);
            // A panic inside the physics library leaves this episode unjudged, not the run.
            let oracle = oracle.join().unwrap_or_else(|_| {
                Some(Err(SimError::Mesh("building the oracle panicked".into())))
            });
            (predicted, oracle)
        });
        let mut predicted = predicted?;
        predicted.oracle = oracle;
        Ok(predicted)
    }

    fn judge(&self, episode: &Episode, predicted: &mut Predicted) {
        let t = Instant::now();
        predicted.verdicts = match predicted.oracle.take() {
            None => Vec::new(),
            Some(Ok(oracle)) => {
                if let Some(sweep) = &predicted.sweep {
                    predicted.sweep_verdicts = judge_sweep(&oracle, sweep);
                }
                judge_samples(&oracle, &predicted.prediction.samples)
            }
            Some(Err(e)) => {
                eprintln!(
                    "viz: warning: {}: no oracle ({e}); placements not judged",
                    episode.source.display()
                );
                Vec::new()
            }
        };
        // The sweep's checks are reported as the sweep's time, not the samples'.
        predicted.oracle_ms = t.elapsed().as_secs_f64() * 1e3 - predicted.sweep_verdicts.oracle_ms;
    }
}
