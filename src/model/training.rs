//! Training-facing API (for `taxposed train`): plain-data examples, the batch, the loss with
//! each term, one Adam step with global-norm gradient clipping, and checkpoints (weights +
//! config + optimizer state).
//!
//! Frames: each example is centred on its observed anchor centroid; the ground truth is
//! conjugated accordingly, so the losses are those of the world frame.

use super::config::{ModelConfig, Variant};
use super::error::ModelError;
use super::gumbel::{gumbel_hard, gumbel_noise};
use super::layers::{float_tensor, to_host};
use super::losses::{jsd_loss, kl_to_uniform, pose_losses};
use super::network::TaxPoseD;
use super::procrustes::RigidBatch;
use super::sharded::{sharded_loss_and_grads, Shard};
use crate::episode::{Cloud, Observation};
use crate::geometry::farthest_point::farthest_point_indices;
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::module::{ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// A freshly initialised network for `config`, deterministic for `seed` (host-side draws).
pub(crate) fn init_network(config: &ModelConfig, seed: u64, device: &Device) -> TaxPoseD {
    super::init::seeded(TaxPoseD::new(config, device), seed)
}

/// One training example, world frame.
///
/// `demo` (Y) and `observation` (X) must hold the same points in the same order per object
/// (X is Y moved, as in the reference's augmentation), because the latent drawn from q(z|Y)
/// is an index into X. [`TrainingExample::from_observation`] builds such a demo.
#[derive(Clone, Debug)]
pub struct TrainingExample {
    /// Y: the demonstration (action placed on the anchor).
    pub demo: Observation,
    /// X: the observation the model must solve.
    pub observation: Observation,
    /// Ground truth: maps the observed action X_A onto its placement.
    pub placed_from_observed: Isometry3<f64>,
}

impl TrainingExample {
    /// An example whose demo is the observation with the action moved into place:
    /// `Y_A = T X_A`, `Y_B = X_B` (point-for-point corresponding by construction).
    pub fn from_observation(
        observation: Observation,
        placed_from_observed: Isometry3<f64>,
    ) -> Self {
        let demo = Observation {
            action: observation.action.transformed(&placed_from_observed),
            anchor: observation.anchor.clone(),
        };
        Self {
            demo,
            observation,
            placed_from_observed,
        }
    }
}

/// A batch on a device: `[B, N, 3]` action and `[B, M, 3]` anchor clouds of the demo and of the
/// observation (each example centred on its observed anchor centroid), and the ground truth.
#[derive(Clone, Debug)]
pub struct Batch {
    /// `[B, N, 3]` Y_A.
    pub demo_action: Tensor<3>,
    /// `[B, M, 3]` Y_B.
    pub demo_anchor: Tensor<3>,
    /// `[B, N, 3]` X_A, centred frame.
    pub action: Tensor<3>,
    /// `[B, M, 3]` X_B, centred frame.
    pub anchor: Tensor<3>,
    /// Ground-truth `placed_from_observed` in the centred frame.
    pub ground_truth: RigidBatch,
}

fn check_cloud(c: &Cloud, what: &str, i: usize) -> Result<(), ModelError> {
    if c.is_empty() {
        return Err(ModelError::BadInput(format!(
            "example {i}: {what} cloud is empty"
        )));
    }
    if c.points_m
        .iter()
        .any(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(ModelError::BadInput(format!(
            "example {i}: {what} cloud has non-finite points"
        )));
    }
    Ok(())
}

fn indices_for(c: &Cloud, n: usize) -> Vec<usize> {
    if c.len() == n {
        (0..n).collect()
    } else {
        farthest_point_indices(&c.points_m, n)
    }
}

fn flatten(c: &Cloud, idx: &[usize], offset: &Vector3<f64>, out: &mut Vec<f32>) {
    for &i in idx {
        let p = c.points_m[i];
        out.extend([
            (p.x as f64 - offset.x) as f32,
            (p.y as f64 - offset.y) as f32,
            (p.z as f64 - offset.z) as f32,
        ]);
    }
}

impl Batch {
    /// Examples in the batch (B).
    pub fn size(&self) -> usize {
        self.action.dims()[0]
    }

    /// Builds a batch: each object farthest-point downsampled (or padded) to the config's
    /// budget, the same indices taken from the demo.
    pub fn new(
        examples: &[TrainingExample],
        config: &ModelConfig,
        device: &Device,
    ) -> Result<Self, ModelError> {
        if examples.is_empty() {
            return Err(ModelError::BadInput("empty batch".into()));
        }
        let (n, m, b) = (config.points_action, config.points_anchor, examples.len());
        let (mut da, mut db, mut xa, mut xb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut rot, mut tr) = (Vec::with_capacity(b * 9), Vec::with_capacity(b * 3));
        for (i, ex) in examples.iter().enumerate() {
            check_cloud(&ex.observation.action, "observed action", i)?;
            check_cloud(&ex.observation.anchor, "observed anchor", i)?;
            check_cloud(&ex.demo.action, "demo action", i)?;
            check_cloud(&ex.demo.anchor, "demo anchor", i)?;
            if ex.demo.action.len() != ex.observation.action.len()
                || ex.demo.anchor.len() != ex.observation.anchor.len()
            {
                return Err(ModelError::BadInput(format!(
                    "example {i}: demo and observation must correspond point for point \
                     (action {} vs {}, anchor {} vs {})",
                    ex.demo.action.len(),
                    ex.observation.action.len(),
                    ex.demo.anchor.len(),
                    ex.observation.anchor.len()
                )));
            }
            let ia = indices_for(&ex.observation.action, n);
            let ib = indices_for(&ex.observation.anchor, m);
            let c = ex
                .observation
                .anchor
                .centroid_m()
                .map(|p| p.coords)
                .unwrap_or_default();
            flatten(&ex.observation.action, &ia, &c, &mut xa);
            flatten(&ex.observation.anchor, &ib, &c, &mut xb);
            let zero = Vector3::zeros();
            flatten(&ex.demo.action, &ia, &zero, &mut da);
            flatten(&ex.demo.anchor, &ib, &zero, &mut db);
            let centred = Translation3::from(-c) * ex.placed_from_observed * Translation3::from(c);
            let r = centred.rotation.to_rotation_matrix();
            for row in 0..3 {
                for col in 0..3 {
                    rot.push(r[(row, col)] as f32);
                }
            }
            tr.extend(centred.translation.vector.iter().map(|&v| v as f32));
        }
        Ok(Self {
            demo_action: float_tensor(da, [b, n, 3], device),
            demo_anchor: float_tensor(db, [b, m, 3], device),
            action: float_tensor(xa, [b, n, 3], device),
            anchor: float_tensor(xb, [b, m, 3], device),
            ground_truth: RigidBatch {
                rotation: float_tensor(rot, [b, 3, 3], device),
                translation: float_tensor(tr, [b, 1, 3], device),
            },
        })
    }
}

/// Which training stage (reference schedule).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Stage 1: q(z|Y) and the decoder, with KL(q ‖ uniform).
    Posterior,
    /// Stage 2: also p(z|X), by the JSD to q(z|Y); the decoder keeps training.
    Prior,
}

/// Weights of the loss terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossWeights {
    /// Point displacement (1).
    pub displacement: f64,
    /// Direct correspondence (1, as in the reference code).
    pub direct: f64,
    /// Correspondence consistency (0.1, as in the reference code).
    pub consistency: f64,
    /// KL(q ‖ uniform) (1 with a latent).
    pub kl_uniform: f64,
    /// JSD(q, p) (1 in stage 2 of the learned prior).
    pub jsd: f64,
}

impl LossWeights {
    /// The reference weights for a variant and stage.
    pub fn for_stage(variant: Variant, stage: Stage) -> Self {
        let latent = variant.has_latent();
        Self {
            displacement: 1.0,
            direct: 1.0,
            consistency: 0.1,
            kl_uniform: if latent { 1.0 } else { 0.0 },
            jsd: if variant == Variant::LearnedPrior && stage == Stage::Prior {
                1.0
            } else {
                0.0
            },
        }
    }
}

/// Each loss term's value (unweighted) and the weighted total, host numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossValues {
    /// Weighted sum.
    pub total: f64,
    /// Point displacement.
    pub displacement: f64,
    /// Direct correspondence.
    pub direct: f64,
    /// Correspondence consistency.
    pub consistency: f64,
    /// KL(q ‖ uniform), action + anchor (0 when not computed).
    pub kl_uniform: f64,
    /// JSD(q, p), action + anchor (0 when not computed).
    pub jsd: f64,
}

/// The differentiable total and the per-term values.
pub struct LossTerms {
    /// `[1]` weighted total, ready for `backward()`.
    pub total: Tensor<1>,
    /// Values of every term.
    pub values: LossValues,
}

fn scalar(t: &Tensor<1>) -> f64 {
    t.clone().into_scalar::<f32>() as f64
}

/// The loss of `model` on `batch`: latents drawn from q(z|Y) with Gumbel noise from `rng`.
pub fn compute_loss(
    model: &TaxPoseD,
    config: &ModelConfig,
    batch: &Batch,
    weights: &LossWeights,
    rng: &mut ChaCha8Rng,
) -> LossTerms {
    let mut values = LossValues::default();
    let mut extra: Vec<Tensor<1>> = Vec::new();
    let decoded = match model.posterior_logits(batch.demo_action.clone(), batch.demo_anchor.clone())
    {
        Some((qa, qb)) => {
            let [b, n] = qa.dims();
            let m = qb.dims()[1];
            let za = gumbel_hard(qa.clone(), gumbel_noise(rng, b * n), config.gumbel_tau);
            let zb = gumbel_hard(qb.clone(), gumbel_noise(rng, b * m), config.gumbel_tau);
            if weights.kl_uniform > 0.0 {
                let kl = kl_to_uniform(qa.clone()) + kl_to_uniform(qb.clone());
                values.kl_uniform = scalar(&kl);
                extra.push(kl.mul_scalar(weights.kl_uniform));
            }
            if weights.jsd > 0.0 && model.prior.is_some() {
                if let Some((pa, pb)) =
                    model.prior_logits(batch.action.clone(), batch.anchor.clone())
                {
                    let j = jsd_loss(qa, pa) + jsd_loss(qb, pb);
                    values.jsd = scalar(&j);
                    extra.push(j.mul_scalar(weights.jsd));
                }
            }
            model.decode(batch.action.clone(), batch.anchor.clone(), Some((&za, &zb)))
        }
        None => model.decode(batch.action.clone(), batch.anchor.clone(), None),
    };
    let pose = pose_losses(
        batch.action.clone(),
        batch.anchor.clone(),
        &decoded,
        &batch.ground_truth,
        config.pose_loss_form(),
        config.dual_flow(),
    );
    values.displacement = scalar(&pose.displacement);
    values.direct = scalar(&pose.direct);
    values.consistency = scalar(&pose.consistency);
    let mut total = pose.displacement.mul_scalar(weights.displacement)
        + pose.direct.mul_scalar(weights.direct)
        + pose.consistency.mul_scalar(weights.consistency);
    for e in extra {
        total = total + e;
    }
    values.total = scalar(&total);
    LossTerms { total, values }
}

struct GradNorm<'a> {
    grads: &'a GradientsParams,
    sum_sq: f64,
    finite: bool,
}

impl ModuleVisitor for GradNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = g.square().sum().into_scalar::<f32>() as f64;
            self.finite &= s.is_finite();
            self.sum_sq += s;
        }
    }
}

struct GradScale<'a> {
    grads: &'a mut GradientsParams,
    scale: f64,
}

impl ModuleVisitor for GradScale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.scale));
        }
    }
}

/// The global L2 norm of all parameter gradients, and whether every one is finite.
pub fn global_grad_norm(model: &TaxPoseD, grads: &GradientsParams) -> (f64, bool) {
    let mut v = GradNorm {
        grads,
        sum_sq: 0.0,
        finite: true,
    };
    model.visit(&mut v);
    (v.sum_sq.sqrt(), v.finite)
}

/// Scale all gradients so their global norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`); returns the norm before clipping.
pub fn clip_global_norm(model: &TaxPoseD, grads: &mut GradientsParams, max_norm: f64) -> f64 {
    let (norm, _) = global_grad_norm(model, grads);
    if norm > max_norm && norm.is_finite() {
        let mut s = GradScale {
            grads,
            scale: max_norm / (norm + 1e-6),
        };
        model.visit(&mut s);
    }
    norm
}

/// What one optimiser step did.
#[derive(Clone, Copy, Debug)]
pub struct StepReport {
    /// The loss terms before the step.
    pub losses: LossValues,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
}

/// Hyper-parameters of the optimiser.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimSettings {
    /// Adam learning rate (reference 1e-4).
    pub learning_rate: f64,
    /// Global gradient-norm clip (reference 1e-3).
    pub clip_norm: f64,
    /// Adam ε (PyTorch's 1e-8; burn's default is 1e-5).
    pub epsilon: f32,
}

impl Default for OptimSettings {
    fn default() -> Self {
        Self {
            learning_rate: 1e-4,
            clip_norm: 1e-3,
            epsilon: 1e-8,
        }
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct TrainerState {
    step: u64,
    seed: u64,
    settings: OptimSettings,
}

/// The network on an autodiff device with its Adam optimiser.
pub struct Trainer {
    /// The network being trained (autodiff device).
    pub model: TaxPoseD,
    /// Its configuration.
    pub config: ModelConfig,
    /// Optimiser settings.
    pub settings: OptimSettings,
    /// Steps taken so far.
    pub step: u64,
    optim: ModuleOptimizer,
    seed: u64,
    rng: ChaCha8Rng,
    device: Device,
}

fn adam(settings: &OptimSettings) -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(settings.epsilon).init()
}

/// `<path>` with the extension replaced (`.bpk` weights, `.json` config, …).
pub fn sibling(path: &Path, ext: &str) -> PathBuf {
    let base = if path.extension().is_some_and(|e| e == "bpk" || e == "json") {
        path.with_extension("")
    } else {
        path.to_path_buf()
    };
    let mut s = base.into_os_string();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// Write `config` as `<path>.json` and `model`'s weights as `<path>.bpk`.
pub fn save_weights(model: &TaxPoseD, config: &ModelConfig, path: &Path) -> Result<(), ModelError> {
    let json = sibling(path, "json");
    let bpk = sibling(path, "bpk");
    let text = serde_json::to_string_pretty(config).map_err(|e| ModelError::Save {
        path: json.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&json, text).map_err(|source| ModelError::Io { path: json, source })?;
    // `valid()` first: it synchronises the BatchNorm running statistics (a record of a
    // training module can hold them one update stale).
    model.valid().save_file(&bpk).map_err(|e| ModelError::Save {
        path: bpk,
        message: e.to_string(),
    })
}

/// Read `<path>.json` as a model configuration.
pub fn load_config(path: &Path) -> Result<ModelConfig, ModelError> {
    let json = sibling(path, "json");
    let text = std::fs::read_to_string(&json).map_err(|source| ModelError::Io {
        path: json.clone(),
        source,
    })?;
    let config: ModelConfig = serde_json::from_str(&text).map_err(|e| ModelError::Config {
        path: json.clone(),
        message: e.to_string(),
    })?;
    config.validate().map_err(|message| ModelError::Config {
        path: json,
        message,
    })?;
    Ok(config)
}

/// Load `<path>.bpk` into a network built for `config` on `device`, naming the first mismatch.
pub fn load_network(
    config: &ModelConfig,
    path: &Path,
    device: &Device,
) -> Result<TaxPoseD, ModelError> {
    let bpk = sibling(path, "bpk");
    if !bpk.is_file() {
        return Err(ModelError::Io {
            path: bpk,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let fresh = TaxPoseD::new(config, device);
    // burn panics on a tensor stored with an integer dtype where the network has a float one
    // (found by fuzzing): that is a mismatch too.
    let mismatch = |message: String| ModelError::WeightsMismatch {
        path: bpk.clone(),
        config: config.name.clone(),
        message,
    };
    let model = crate::panic_guard::catch_quietly(std::panic::AssertUnwindSafe(|| {
        fresh.try_load_file(&bpk)
    }))
    .ok_or_else(|| {
        mismatch(
            "a stored tensor does not convert to the network's float parameters (wrong dtype?)"
                .into(),
        )
    })?
    .map_err(|e| mismatch(first_problem(&e.to_string())))?;
    let mut check = WeightRange {
        tensors: 0,
        bad: None,
    };
    model.visit(&mut check);
    if let Some((index, max_abs)) = check.bad {
        return Err(ModelError::ImplausibleWeights {
            path: bpk,
            message: format!(
                "parameter tensor {index} holds {max_abs} (NaN, infinite or past ±{MAX_ABS_WEIGHT:e})"
            ),
        });
    }
    Ok(model)
}

/// Largest absolute parameter value a loaded network may hold. Trained weights here are
/// O(1); past this a file is corrupt, and the network's outputs would be meaningless.
pub const MAX_ABS_WEIGHT: f32 = 1e6;

/// Finds the first float parameter that is non-finite or past [`MAX_ABS_WEIGHT`].
struct WeightRange {
    tensors: usize,
    bad: Option<(usize, f32)>,
}

impl ModuleVisitor for WeightRange {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let index = self.tensors;
        self.tensors += 1;
        if self.bad.is_some() {
            return;
        }
        let t = param.val();
        // On Flex the values are read where they lie: burn's `abs` would allocate (and the
        // kernel zero) a copy of every parameter, which was most of `viz`'s model load.
        // `None`: not contiguous f32 on Flex; the values are then copied to the host.
        let in_place = |flex: &FlexTensor| flex.as_slice::<f32>().map(first_implausible);
        let checked = if let Ok(p) = t.clone().try_into_primitive::<Flex>() {
            in_place(&p)
        } else if let Ok(p) = t.clone().try_into_primitive::<Autodiff<Flex>>() {
            in_place(p.primitive())
        } else {
            None
        };
        let bad = checked.unwrap_or_else(|| first_implausible(&to_host(t)));
        self.bad = bad.map(|v| (index, v));
    }
}

/// The first value of `values` that is NaN or infinite, else the largest |v| where it is past
/// [`MAX_ABS_WEIGHT`], else `None`.
fn first_implausible(values: &[f32]) -> Option<f32> {
    let mut max_abs = 0.0f32;
    for &v in values {
        if !v.is_finite() {
            return Some(v);
        }
        max_abs = max_abs.max(v.abs());
    }
    (max_abs > MAX_ABS_WEIGHT).then_some(max_abs)
}

/// burn lists every mismatching tensor; keep the first and count the rest (one line).
fn first_problem(message: &str) -> String {
    let Some(start) = message.find("[\"") else {
        return message.to_string();
    };
    let head = message[..start].trim_end().trim_end_matches(':');
    let body = message[start + 2..].trim_end().trim_end_matches("\"]");
    let items: Vec<&str> = body.split("\", \"").collect();
    match items.len() {
        0 | 1 => format!("{head}: {body}"),
        n => format!("{head}: {} (and {} more)", items[0], n - 1),
    }
}

impl Trainer {
    /// A new network for `config`, initialised from `seed`, on `Device::flex().autodiff()`.
    pub fn new(
        config: ModelConfig,
        seed: u64,
        settings: OptimSettings,
    ) -> Result<Self, ModelError> {
        config.validate().map_err(ModelError::InvalidConfig)?;
        let device = Device::flex().autodiff();
        let model = init_network(&config, seed, &device);
        Ok(Self {
            model,
            config,
            settings,
            step: 0,
            optim: adam(&settings),
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed),
            device,
        })
    }

    /// The training device (flex with autodiff).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Build a batch on the training device.
    pub fn batch(&self, examples: &[TrainingExample]) -> Result<Batch, ModelError> {
        Batch::new(examples, &self.config, &self.device)
    }

    /// The loss on `batch` without stepping (e.g. for validation; gradients are discarded).
    pub fn loss(&mut self, batch: &Batch, weights: &LossWeights) -> LossValues {
        compute_loss(&self.model, &self.config, batch, weights, &mut self.rng).values
    }

    /// One step: loss, backward, global-norm clip, Adam update.
    pub fn step(&mut self, batch: &Batch, weights: &LossWeights) -> StepReport {
        self.step_shards(std::slice::from_ref(batch), weights)
    }

    /// One step on a batch given as shards (`model::sharded`): each shard's loss and backward
    /// on its own thread of the rayon pool, the gradients summed, then the clip and Adam update
    /// of [`Trainer::step`]. One shard is exactly [`Trainer::step`]; the first shard draws its
    /// latents from the trainer's generator, each other shard from a generator seeded by it.
    pub fn step_shards(&mut self, batches: &[Batch], weights: &LossWeights) -> StepReport {
        let mut others: Vec<ChaCha8Rng> = (1..batches.len())
            .map(|_| ChaCha8Rng::seed_from_u64(self.rng.next_u64()))
            .collect();
        let mut rngs: Vec<&mut ChaCha8Rng> = vec![&mut self.rng];
        rngs.extend(others.iter_mut());
        let mut shards: Vec<Shard<'_>> = batches
            .iter()
            .zip(rngs)
            .map(|(batch, rng)| Shard { batch, rng })
            .collect();
        let (losses, mut grads) =
            sharded_loss_and_grads(&self.model, &self.config, &mut shards, weights);
        let grad_norm = clip_global_norm(&self.model, &mut grads, self.settings.clip_norm);
        self.model = self
            .optim
            .step(self.settings.learning_rate, self.model.clone(), grads);
        self.step += 1;
        StepReport { losses, grad_norm }
    }

    /// Save weights (`.bpk`), config (`.json`), optimiser state (`.optim.bpk`) and the step
    /// counter (`.state.json`) under `path` (extension ignored).
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), ModelError> {
        save_weights(&self.model, &self.config, path)?;
        let optim = sibling(path, "optim.bpk");
        self.optim.save(&optim).map_err(|e| ModelError::Save {
            path: optim,
            message: e.to_string(),
        })?;
        let state = sibling(path, "state.json");
        let s = TrainerState {
            step: self.step,
            seed: self.seed,
            settings: self.settings,
        };
        let text = serde_json::to_string_pretty(&s).map_err(|e| ModelError::Save {
            path: state.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&state, text).map_err(|source| ModelError::Io {
            path: state,
            source,
        })
    }

    /// Resume from [`Trainer::save_checkpoint`]'s files.
    pub fn load_checkpoint(path: &Path) -> Result<Self, ModelError> {
        let config = load_config(path)?;
        let device = Device::flex().autodiff();
        let model = load_network(&config, path, &device)?;
        let state_path = sibling(path, "state.json");
        let text = std::fs::read_to_string(&state_path).map_err(|source| ModelError::Io {
            path: state_path.clone(),
            source,
        })?;
        let state: TrainerState = serde_json::from_str(&text).map_err(|e| ModelError::Config {
            path: state_path,
            message: e.to_string(),
        })?;
        let optim_path = sibling(path, "optim.bpk");
        let optim =
            adam(&state.settings)
                .load(&optim_path)
                .map_err(|e| ModelError::WeightsMismatch {
                    path: optim_path,
                    config: config.name.clone(),
                    message: e.to_string(),
                })?;
        Ok(Self {
            model,
            config,
            settings: state.settings,
            step: state.step,
            optim,
            seed: state.seed,
            rng: ChaCha8Rng::seed_from_u64(state.seed ^ 0x5eed ^ state.step),
            device,
        })
    }

    /// Save only what inference needs (`.bpk` + `.json`), readable by
    /// [`crate::infer::Predictor::load`].
    pub fn save_weights(&self, path: &Path) -> Result<(), ModelError> {
        save_weights(&self.model, &self.config, path)
    }
}
