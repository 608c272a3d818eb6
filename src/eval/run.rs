//! The evaluation loop of `taxposed eval`: fixed test scenes (unseen mugs, random rack poses,
//! `sim::episode_for(racks, seed + i, Split::Test)`), K predictions per scene and model, every
//! placement judged by the physics oracle.
//!
//! Scene generation and oracle checks run on `threads` worker threads (one scene each at a
//! time); the networks run on the main thread (burn parallelises inside).

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use nalgebra::Isometry3;

use crate::episode::Episode;
use crate::eval::metrics::{
    mass_per_rack, rack_regions_from_meshes, racks_of, EpisodeScore, SampleScore, Summary,
    SweepScore,
};
use crate::eval::report::{Cell, EvalReport, ModelInfo, EVAL_REPORT_FORMAT};
use crate::geometry::distinct::on_distinct_poses;
use crate::infer::Predictor;
use crate::model::config::{LatentDraws, LatentPick};
use crate::model::{ModelConfig, ModelError, Variant};
use crate::ranking::{plausibility, Plausibility};
use crate::refine::Refiner;
use crate::sim::mug::Mug;
use crate::sim::{episode_with_mug, MugPose, Oracle, Outcome, SimError, Split};
use crate::viz::sweep::{decode_sweep, SweepMode};

/// Errors of an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A test scene could not be made.
    #[error("test scene ({racks} racks, seed {seed}): {source}")]
    Scene {
        /// Racks.
        racks: usize,
        /// Scene seed.
        seed: u64,
        /// The sim's error.
        source: SimError,
    },
    /// A model failed on a scene.
    #[error("model {model} on {episode}: {source}")]
    Predict {
        /// Model label.
        model: String,
        /// Episode name.
        episode: String,
        /// The model's error.
        source: ModelError,
    },
    /// The options cannot work.
    #[error("{0}")]
    Options(String),
}

/// What to evaluate on.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// Rack counts, one table row each per model.
    pub racks: Vec<usize>,
    /// Scenes per rack count.
    pub episodes: usize,
    /// Samples per scene, K.
    pub samples: usize,
    /// How the test scenes pose the mug (the paper's setting: arbitrary).
    pub mug_pose: MugPose,
    /// Scene i of a rack count is `episode_for(racks, seed + i, Split::Test)`; predictions use
    /// seed `seed + i` as well.
    pub seed: u64,
    /// Worker threads for scenes and oracle checks.
    pub threads: usize,
    /// Print one line per finished (model, racks) cell to stderr.
    pub verbose: bool,
    /// Also run the latent sweep on every scene for the learned-prior models (N_B decodes per
    /// scene: slow).
    pub sweep: bool,
    /// A mesh mug in every scene instead of the procedural mugs (`None`: procedural).
    pub mug: Option<Mug>,
}

/// One model to evaluate.
pub struct EvalModel {
    /// Table label.
    pub label: String,
    /// Where its weights came from.
    pub weights: PathBuf,
    /// The loaded network.
    pub predictor: Predictor,
    /// SHA-256 of the weights file.
    pub weights_sha256: Option<String>,
}

impl EvalModel {
    /// The model in `weights`, labelled by its variant.
    pub fn load(weights: &std::path::Path) -> Result<Self, ModelError> {
        let predictor = Predictor::load(weights)?;
        Ok(Self {
            label: variant_label(predictor.config().variant).to_string(),
            weights: weights.to_path_buf(),
            weights_sha256: predictor.weights_sha256(),
            predictor,
        })
    }

    /// The same model under the table label `label` (its ablation rows build on it).
    pub fn labelled(self, label: &str) -> Self {
        Self {
            label: label.to_string(),
            ..self
        }
    }

    /// For a learned-prior model: the same weights with the prior replaced by the uniform
    /// prior (the uniform-prior variant of TAX-PoseD sharing this decoder); `None` otherwise.
    pub fn with_uniform_prior(&self) -> Option<Self> {
        if self.predictor.config().variant != Variant::LearnedPrior {
            return None;
        }
        let mut network = self.predictor.network().clone();
        network.prior = None;
        network.variant = Variant::UniformPrior;
        let mut config = self
            .predictor
            .config()
            .clone()
            .with_variant_set(Variant::UniformPrior);
        // A uniform prior has no mode: p_A is sampled, as p_B.
        config.action_latent = None;
        Some(Self {
            // Under its variant's label the row keeps its table name; under a label of its
            // own it says whose weights it shares.
            label: if self.label == variant_label(Variant::LearnedPrior) {
                format!("{} (same weights)", variant_label(Variant::UniformPrior))
            } else {
                format!("{} (uniform prior)", self.label)
            },
            weights: self.weights.clone(),
            weights_sha256: self.weights_sha256.clone(),
            predictor: Predictor::from_network(network, config)
                .with_refiner(self.predictor.refiner().cloned()),
        })
    }

    /// The same model with `refiner` as its refinement stage after the push, for a model with a
    /// latent (TAX-PoseD); the configuration's `refiner` records `path`. A TAX-Pose is returned
    /// unchanged.
    pub fn with_refiner(self, refiner: Arc<Refiner>, path: &std::path::Path) -> Self {
        if !self.predictor.config().variant.has_latent() {
            return self;
        }
        let mut config = self.predictor.config().clone();
        config.refiner = Some(path.display().to_string());
        Self {
            predictor: Predictor::from_network(self.predictor.network().clone(), config)
                .with_refiner(Some(refiner))
                .with_weights_sha256(self.weights_sha256.clone()),
            ..self
        }
    }

    /// For a model with a refinement stage: the same weights without it (its "(no
    /// refinement)" ablation row); `None` otherwise.
    pub fn without_refinement(&self) -> Option<Self> {
        self.predictor.refiner()?;
        let mut config = self.predictor.config().clone();
        config.refiner = None;
        let mut row = self.same_network_with("no refinement", config);
        row.predictor = row.predictor.with_refiner(None);
        Some(row)
    }

    /// For a learned-prior model that samples p_A: the same weights with p_A at the mode of
    /// p(z_A|X) in every draw (`action_latent: Mode`), p_B still sampled; `None` otherwise.
    pub fn with_action_mode(&self) -> Option<Self> {
        let config = self.predictor.config();
        if config.variant != Variant::LearnedPrior || config.action_latent == Some(LatentPick::Mode)
        {
            return None;
        }
        let mut config = config.clone();
        config.action_latent = Some(LatentPick::Mode);
        Some(self.same_network_with("p_A at mode", config))
    }

    /// For a learned-prior model that takes p_A at its mode: the same weights with p_A sampled
    /// in every draw, as the paper does (the "(p_A sampled)" row); `None` otherwise.
    pub fn with_sampled_action(&self) -> Option<Self> {
        let config = self.predictor.config();
        if config.variant != Variant::LearnedPrior || config.action_latent != Some(LatentPick::Mode)
        {
            return None;
        }
        let mut config = config.clone();
        config.action_latent = None;
        Some(self.same_network_with("p_A sampled", config))
    }

    /// For a model whose configuration has the collision-aware push on: the same weights with
    /// the push off (its ablation row); `None` otherwise.
    pub fn without_push(&self) -> Option<Self> {
        self.ablation("no push", |c| c.push_out.is_some(), |c| c.push_out = None)
    }

    /// For a model whose configuration samples the anchor by spacing
    /// (`anchor_spacing_m`): the same weights with exactly `points_anchor` anchor points, as
    /// in the paper (its "(fixed N_B)" ablation row); `None` otherwise.
    pub fn with_fixed_anchor_points(&self) -> Option<Self> {
        self.ablation(
            "fixed N_B",
            |c| c.anchor_spacing_m.is_some(),
            |c| c.anchor_spacing_m = None,
        )
    }

    /// For a model that sets a floor on its spaced anchor (`anchor_points_fewest`): the same
    /// weights with the default floor, the spacing alone (its "(spacing only)" ablation row);
    /// `None` otherwise.
    pub fn with_spacing_only(&self) -> Option<Self> {
        self.ablation(
            "spacing only",
            |c| c.anchor_spacing_m.is_some() && c.anchor_points_fewest.is_some(),
            |c| c.anchor_points_fewest = None,
        )
    }

    /// For a model that draws from a tempered prior (`prior_temperature`): the same weights
    /// drawing from the learned prior as it is (its "(untempered prior)" ablation row); `None`
    /// otherwise.
    pub fn with_untempered_prior(&self) -> Option<Self> {
        self.ablation(
            "untempered prior",
            |c| c.prior_temperature.is_some(),
            |c| c.prior_temperature = None,
        )
    }

    /// For a model that makes its p_B draws over the anchor's parts (`anchor_draws:
    /// Systematic` or `PerPart`): the same weights with K independent draws, as in the paper
    /// (its "(independent draws)" ablation row); `None` otherwise.
    pub fn with_independent_draws(&self) -> Option<Self> {
        self.ablation(
            "independent draws",
            |c| {
                c.anchor_draws
                    .is_some_and(|d| d != LatentDraws::Independent)
            },
            |c| c.anchor_draws = None,
        )
    }

    /// The ablation row `"{label} ({suffix})"` of a model whose configuration `applies` to: the
    /// same weights under the configuration that `edit` makes of it; `None` where it does not
    /// apply.
    fn ablation(
        &self,
        suffix: &str,
        applies: impl FnOnce(&ModelConfig) -> bool,
        edit: impl FnOnce(&mut ModelConfig),
    ) -> Option<Self> {
        let mut config = self.predictor.config().clone();
        if !applies(&config) {
            return None;
        }
        edit(&mut config);
        Some(self.same_network_with(suffix, config))
    }

    /// The same network and weights under another inference `config`, labelled
    /// `"{label} ({suffix})"`: an ablation row.
    fn same_network_with(&self, suffix: &str, config: ModelConfig) -> Self {
        Self {
            label: format!("{} ({suffix})", self.label),
            weights: self.weights.clone(),
            weights_sha256: self.weights_sha256.clone(),
            predictor: Predictor::from_network(self.predictor.network().clone(), config)
                .with_refiner(self.predictor.refiner().cloned()),
        }
    }
}

/// The table label of a variant: `TAX-PoseD (learned prior)`, `TAX-PoseD (uniform prior)`,
/// `TAX-Pose`.
pub fn variant_label(variant: Variant) -> &'static str {
    match variant {
        Variant::LearnedPrior => "TAX-PoseD (learned prior)",
        Variant::UniformPrior => "TAX-PoseD (uniform prior)",
        Variant::TaxPose => "TAX-Pose",
    }
}

/// Runs `work(i)` for `i in 0..n` on `threads` threads; results in index order.
fn parallel_map<T: Send, E: Send>(
    n: usize,
    threads: usize,
    work: impl Fn(usize) -> Result<T, E> + Sync,
) -> Result<Vec<T>, E> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<T, E>>>> = Mutex::new((0..n).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1).min(n.max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    break;
                }
                let r = work(i);
                results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every index is worked on"))
        .collect()
}

/// What one model predicted on one scene.
struct Predicted {
    transforms: Vec<Isometry3<f64>>,
    /// `[K]` the observation-only plausibility of each sample.
    plausibility: Vec<Plausibility>,
    prior_mass: Option<Vec<f64>>,
    /// The sweep's `[N_B]` placements with p(z_B|X) `[N_B]` (`--sweep`, learned prior only).
    sweep: Option<(Vec<Isometry3<f64>>, Vec<f32>)>,
}

/// The sweep's figures from its placements, judged by `oracle`.
fn score_sweep(oracle: &Oracle, placements: &[Isometry3<f64>], prior: &[f32]) -> SweepScore {
    let success: Vec<bool> = placements
        .iter()
        .map(|t| t.to_homogeneous().iter().all(|v| v.is_finite()) && oracle.check(t).success)
        .collect();
    let works = success.iter().filter(|&&s| s).count();
    SweepScore {
        success_under_prior: prior
            .iter()
            .zip(&success)
            .filter(|(_, s)| **s)
            .map(|(&p, _)| f64::from(p))
            .sum(),
        uniform_share: works as f64 / success.len().max(1) as f64,
        best_possible: if works > 0 { 1.0 } else { 0.0 },
    }
}

/// Evaluates every model on the same test scenes; one [`Summary`] row per (model, racks).
pub fn evaluate(models: &[EvalModel], opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    if opts.episodes == 0 || opts.samples == 0 || opts.racks.is_empty() {
        return Err(EvalError::Options(
            "--episodes, --samples and --racks must be at least 1".into(),
        ));
    }
    let t0 = Instant::now();
    let mut rows = Vec::new();
    let mut cells = Vec::new();
    for &racks in &opts.racks {
        let scenes: Vec<Episode> = parallel_map(opts.episodes, opts.threads, |i| {
            let seed = opts.seed + i as u64;
            episode_with_mug(racks, seed, Split::Test, opts.mug_pose, opts.mug.as_ref()).map_err(
                |source| EvalError::Scene {
                    racks,
                    seed,
                    source,
                },
            )
        })?;
        // Predictions: all models, all scenes (main thread).
        let mut predicted: Vec<Vec<Predicted>> = Vec::with_capacity(models.len());
        for m in models {
            let mut per_scene = Vec::with_capacity(scenes.len());
            for (i, ep) in scenes.iter().enumerate() {
                let p = m
                    .predictor
                    .predict(&ep.observation, opts.samples, opts.seed + i as u64)
                    .map_err(|source| EvalError::Predict {
                        model: m.label.clone(),
                        episode: ep.name.clone(),
                        source,
                    })?;
                let rack_names = racks_of(&ep.targets);
                let prior_mass = (!p.prior_anchor.is_empty()).then(|| {
                    let regions = rack_regions_from_meshes(&ep.meshes.anchor);
                    mass_per_rack(&p.anchor_points_m, &p.prior_anchor, &regions, &rack_names)
                });
                let sweep = if opts.sweep && m.predictor.config().variant == Variant::LearnedPrior {
                    let sw = decode_sweep(&m.predictor, &ep.observation, &p, SweepMode::Anchor)
                        .map_err(|source| EvalError::Predict {
                            model: m.label.clone(),
                            episode: ep.name.clone(),
                            source,
                        })?;
                    Some((sw.anchor_placements, p.prior_anchor.clone()))
                } else {
                    None
                };
                per_scene.push(Predicted {
                    transforms: p.samples.iter().map(|s| s.transform).collect(),
                    plausibility: plausibility(&ep.observation, &p),
                    prior_mass,
                    sweep,
                });
            }
            predicted.push(per_scene);
        }
        // Oracle checks: per scene, every model's samples.
        let scored: Vec<Vec<EpisodeScore>> = parallel_map(scenes.len(), opts.threads, |i| {
            let ep = &scenes[i];
            let oracle = Oracle::new(&ep.meshes.action, &ep.meshes.anchor).map_err(|source| {
                EvalError::Scene {
                    racks,
                    seed: opts.seed + i as u64,
                    source,
                }
            })?;
            let rack_names = racks_of(&ep.targets);
            let centroid = ep.observation.action.centroid_m();
            Ok(predicted
                .iter()
                .map(|per_scene| {
                    let p = &per_scene[i];
                    // Equal placements (equal latent draws) get equal verdicts: check each once.
                    let outcomes: Vec<Option<Outcome>> =
                        on_distinct_poses(&p.transforms, |distinct| {
                            distinct
                                .iter()
                                .map(|t| {
                                    t.to_homogeneous()
                                        .iter()
                                        .all(|v| v.is_finite())
                                        .then(|| oracle.check(t))
                                })
                                .collect()
                        });
                    let samples = p
                        .transforms
                        .iter()
                        .zip(&p.plausibility)
                        .zip(outcomes)
                        .map(|((t, plaus), outcome)| {
                            let Some(outcome) = outcome else {
                                return SampleScore::new(
                                    t,
                                    &[],
                                    None,
                                    Some(false),
                                    Some("non_finite".into()),
                                );
                            };
                            SampleScore {
                                plausibility: Some(*plaus),
                                ..SampleScore::new(
                                    t,
                                    &ep.targets,
                                    centroid.as_ref(),
                                    Some(outcome.success),
                                    outcome.failure.map(|f| f.as_str().to_string()),
                                )
                            }
                        })
                        .collect();
                    EpisodeScore {
                        name: ep.name.clone(),
                        racks: rack_names.clone(),
                        samples,
                        prior_mass: p.prior_mass.clone(),
                        sweep: p
                            .sweep
                            .as_ref()
                            .map(|(placements, prior)| score_sweep(&oracle, placements, prior)),
                    }
                })
                .collect())
        })?;
        for (mi, m) in models.iter().enumerate() {
            let episodes: Vec<EpisodeScore> = scored
                .iter()
                .map(|per_model| per_model[mi].clone())
                .collect();
            let row = Summary::new(&m.label, racks, &episodes);
            if opts.verbose {
                let sweep = row.sweep.map_or_else(String::new, |s| {
                    format!(
                        ", sweep: {:.3} under the prior, {:.3} uniform, any latent {:.2}",
                        s.success_under_prior, s.uniform_share, s.best_possible
                    )
                });
                eprintln!(
                    "{}: {racks} racks, {} episodes: place {:.2}, best of {} {:.2}, coverage {:.2}{sweep} ({:.0} s so far)",
                    m.label,
                    episodes.len(),
                    row.place_success,
                    opts.samples,
                    row.best_of_k_success,
                    row.coverage,
                    t0.elapsed().as_secs_f64()
                );
            }
            rows.push(row);
            cells.push(Cell {
                model: mi,
                racks,
                episodes,
            });
        }
    }
    // Rows grouped by model, then racks.
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by_key(|&i| (cells[i].model, cells[i].racks));
    let rows: Vec<Summary> = order.iter().map(|&i| rows[i].clone()).collect();
    let cells: Vec<Cell> = order.iter().map(|&i| cells[i].clone()).collect();
    Ok(EvalReport {
        format: EVAL_REPORT_FORMAT.into(),
        seed: opts.seed,
        samples: opts.samples,
        mug_pose: opts.mug_pose,
        mug_mesh: opts
            .mug
            .as_ref()
            .and_then(Mug::mesh_name)
            .map(str::to_owned),
        models: models
            .iter()
            .map(|m| ModelInfo {
                label: m.label.clone(),
                weights: m.weights.display().to_string(),
                weights_sha256: m.weights_sha256.clone(),
                config: m.predictor.config().name.clone(),
                variant: m.predictor.config().variant.as_str().into(),
                refiner_sha256: m
                    .predictor
                    .refiner()
                    .map(|r| r.weights_sha256().unwrap_or_else(|| "random".into())),
            })
            .collect(),
        rows,
        cells,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_map_keeps_order_and_reports_errors() {
        let v = parallel_map(10, 3, |i| Ok::<_, String>(i * i)).unwrap();
        assert_eq!(v, (0..10).map(|i| i * i).collect::<Vec<_>>());
        let e = parallel_map(5, 2, |i| {
            if i == 3 {
                Err(format!("bad {i}"))
            } else {
                Ok(i)
            }
        });
        assert_eq!(e.unwrap_err(), "bad 3");
        assert!(parallel_map(0, 2, Ok::<_, ()>).unwrap().is_empty());
    }
}
