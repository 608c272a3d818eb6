//! Inference: one observation and K in, a [`Prediction`] out.
//!
//! The prior p(z|X) runs once; the distinct ones of the K latent draws are decoded as one batch
//! (equal draws decode to equal poses, so each is decoded once). Deterministic for a
//! seed. All points and transforms are in the **world frame** of the observation, metres.
//!
//! (Contract shared by `viz`, `eval` and `train`; the model issue implements [`Predictor`].)

use crate::episode::{Cloud, Observation};
use crate::geometry::cloud_parts::parts;
use crate::geometry::distinct::distinct;
use crate::geometry::farthest_point::{farthest_point_indices, farthest_point_indices_spaced};
use crate::geometry::push_out::{push_out_all, PushOut};
use crate::model::config::{LatentDraws, LatentPick};
use crate::model::gumbel::{gumbel_argmax, gumbel_noise, one_hot};
use crate::model::layers::{float_tensor, to_host};
use crate::model::systematic::{per_part_draws, systematic_draws};
use crate::model::training::{init_network, load_config, load_network, sibling};
use crate::model::{ModelConfig, ModelError, TaxPoseD};
use crate::refine::{Refined, Refiner};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// What the model believes for one observation.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// `[N_A, 3]` the action points the model saw (after downsampling), world frame, metres.
    pub action_points_m: Vec<Point3<f32>>,
    /// `[N_B, 3]` the anchor points the model saw, world frame, metres.
    pub anchor_points_m: Vec<Point3<f32>>,
    /// `[N_A]` p(z_A = i | X) per action point; sums to 1. Uniform for the uniform-prior
    /// variant; empty for the TAX-Pose baseline (no latent).
    pub prior_action: Vec<f32>,
    /// `[N_B]` p(z_B = j | X) per anchor point; sums to 1 (empty for TAX-Pose).
    pub prior_anchor: Vec<f32>,
    /// q(z|Y) per point of the demo, where a demo was given (see [`Predictor::posterior`]).
    pub posterior: Option<Posterior>,
    /// The K samples, in draw order.
    pub samples: Vec<Sample>,
    /// Wall time per stage, milliseconds.
    pub timing: StageTiming,
}

/// q(z|Y) over the demo clouds.
#[derive(Clone, Debug)]
pub struct Posterior {
    /// `[M_A, 3]` demo action points, world frame.
    pub action_points_m: Vec<Point3<f32>>,
    /// `[M_B, 3]` demo anchor points, world frame.
    pub anchor_points_m: Vec<Point3<f32>>,
    /// `[M_A]` q(z_A | Y), sums to 1.
    pub action: Vec<f32>,
    /// `[M_B]` q(z_B | Y), sums to 1.
    pub anchor: Vec<f32>,
}

/// One latent draw z_k = (p_A, p_B) and the cross-pose decoded from it.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Index into `action_points_m` of the sampled p_A (None for TAX-Pose).
    pub action_index: Option<usize>,
    /// Index into `anchor_points_m` of the sampled p_B (None for TAX-Pose).
    pub anchor_index: Option<usize>,
    /// p_A, world frame (the action centroid for TAX-Pose).
    pub latent_action_m: Point3<f32>,
    /// p_B, world frame (the anchor centroid for TAX-Pose).
    pub latent_anchor_m: Point3<f32>,
    /// `[N_A]` ‖x_i − p_A‖, metres.
    pub distance_action_m: Vec<f32>,
    /// `[N_B]` ‖y_j − p_B‖, metres.
    pub distance_anchor_m: Vec<f32>,
    /// `[N_A, 3]` predicted flow f_i (x_i + f_i is x_i's predicted place), world frame, metres.
    pub flow_action_m: Vec<Vector3<f32>>,
    /// `[N_B, 3]` predicted anchor flow g_j: y_j + g_j is the point of the *observed* action
    /// cloud that the placement puts onto y_j (the dual flow), world frame, metres.
    pub flow_anchor_m: Vec<Vector3<f32>>,
    /// `[N_A]` per-point Procrustes weights of the action pairs; sums to 1.
    pub weights_action: Vec<f32>,
    /// `[N_B]` per-point Procrustes weights of the anchor pairs; sums to 1.
    pub weights_anchor: Vec<f32>,
    /// The predicted cross-pose `placed_from_observed` (world frame): applied to the observed
    /// action cloud it gives the predicted placement. With the collision-aware push on, the
    /// pose after it.
    pub transform: Isometry3<f64>,
    /// The collision-aware push (`push_out` in the configuration): the pose before and after,
    /// and how far it moved. None when the configuration has it off.
    pub push: Option<PushOut>,
    /// The local refinement stage (`refiner` in the configuration): the placement before and
    /// after it; `transform` is then `refine.after`. None without a refiner, or where the
    /// crop around the placement was too small to refine.
    pub refine: Option<Refined>,
}

/// Milliseconds per inference stage.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTiming {
    /// Downsampling, centring and tensor upload.
    pub prepare_ms: f64,
    /// p(z|X) forward pass.
    pub prior_ms: f64,
    /// Gumbel draws + decoder forward for all K + Procrustes + the collision-aware push (+ the
    /// refinement stage, where there is a refiner).
    pub decode_ms: f64,
}

/// The inference device: CUDA or wgpu when the crate is built with that feature, else flex.
pub fn inference_device() -> Device {
    #[cfg(feature = "cuda")]
    {
        return Device::cuda(0);
    }
    #[cfg(all(feature = "wgpu", not(feature = "cuda")))]
    {
        return Device::wgpu(burn::tensor::DeviceKind::DefaultDevice);
    }
    #[allow(unreachable_code)]
    Device::flex()
}

/// The name of [`inference_device`]'s backend.
fn device_name() -> &'static str {
    if cfg!(feature = "cuda") {
        "cuda"
    } else if cfg!(feature = "wgpu") {
        "wgpu"
    } else {
        "flex"
    }
}

/// Name of the shipped weights (without extension) in `assets/`.
pub const DEFAULT_WEIGHTS_STEM: &str = "taxposed";

/// A trained (or randomly initialised) network ready to predict.
#[derive(Debug)]
pub struct Predictor {
    model: TaxPoseD,
    config: ModelConfig,
    device: Device,
    weights_sha256: Option<String>,
    /// The local refinement stage, where the configuration names a refiner.
    refiner: Option<Arc<Refiner>>,
}

/// One observation downsampled and centred.
struct Prepared {
    /// World-frame points the model sees.
    action_m: Vec<Point3<f32>>,
    anchor_m: Vec<Point3<f32>>,
    /// The common offset subtracted (the anchor centroid), world frame.
    offset_m: Vector3<f64>,
    /// `[1, N, 3]`, `[1, M, 3]` centred tensors.
    action: Tensor<3>,
    anchor: Tensor<3>,
}

fn check_cloud(c: &Cloud, what: &str) -> Result<(), ModelError> {
    if c.is_empty() {
        return Err(ModelError::BadInput(format!("the {what} cloud is empty")));
    }
    if let Some(i) = c
        .points_m
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(ModelError::BadInput(format!(
            "the {what} cloud has a non-finite point (index {i})"
        )));
    }
    Ok(())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The `[B]` Procrustes cross-poses in the world frame, from the centred frame's rotations
/// (`[B, 3, 3]` row-major) and translations (`[B, 3]`), the centring offset `offset_m` (world
/// frame, metres) undone.
fn world_transforms(
    rot: &[f32],
    tr: &[f32],
    batch: usize,
    offset_m: &Vector3<f64>,
) -> Vec<Isometry3<f64>> {
    let to_world = Translation3::from(*offset_m);
    (0..batch)
        .map(|r| {
            let rm = Matrix3::from_row_iterator(rot[r * 9..r * 9 + 9].iter().map(|&v| v as f64));
            let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rm));
            let t = Vector3::new(tr[r * 3] as f64, tr[r * 3 + 1] as f64, tr[r * 3 + 2] as f64);
            let centred = Isometry3::from_parts(Translation3::from(t), rotation);
            to_world * centred * to_world.inverse()
        })
        .collect()
}

/// Index of the largest value (the first of equal ones); `None` for an empty slice.
pub(crate) fn arg_max(p: &[f32]) -> Option<usize> {
    p.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
        .map(|(i, _)| i)
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The decoder's outputs for some rows, on the host, row-major (`[B, …]` flattened).
#[derive(Default)]
struct HostDecoded {
    /// `[B, N, 3]` action flows.
    flows_a: Vec<f32>,
    /// `[B, M, 3]` anchor flows.
    flows_b: Vec<f32>,
    /// `[B, N]` action weights.
    w_a: Vec<f32>,
    /// `[B, M]` anchor weights.
    w_b: Vec<f32>,
    /// `[B, 3, 3]` rotations (centred frame).
    rot: Vec<f32>,
    /// `[B, 3]` translations (centred frame), metres.
    tr: Vec<f32>,
    /// `[B, 1, 3]` p_A (centred frame), metres.
    lat_a: Vec<f32>,
    /// `[B, 1, 3]` p_B (centred frame), metres.
    lat_b: Vec<f32>,
}

impl HostDecoded {
    /// The parts' rows one after the other, in order.
    fn concat(parts: Vec<HostDecoded>) -> HostDecoded {
        let mut all = HostDecoded::default();
        for p in parts {
            all.flows_a.extend(p.flows_a);
            all.flows_b.extend(p.flows_b);
            all.w_a.extend(p.w_a);
            all.w_b.extend(p.w_b);
            all.rot.extend(p.rot);
            all.tr.extend(p.tr);
            all.lat_a.extend(p.lat_a);
            all.lat_b.extend(p.lat_b);
        }
        all
    }
}

impl Predictor {
    /// Load `<weights>.bpk` and its configuration `<weights>.json` (`weights` may name either
    /// or neither extension). Errors name the file and, for weights that do not fit the
    /// configuration, the first mismatching tensor.
    pub fn load(weights: &Path) -> Result<Predictor, ModelError> {
        let config = load_config(weights)?;
        let device = inference_device();
        let bpk = sibling(weights, "bpk");
        // The file's hash (for the report) on a second thread while the network loads.
        let (model, sha256) = std::thread::scope(|scope| {
            let hash = scope.spawn(|| {
                std::fs::read(&bpk)
                    .map(|bytes| hex(&Sha256::digest(&bytes)))
                    .map_err(|source| ModelError::Io {
                        path: bpk.clone(),
                        source,
                    })
            });
            let model = load_network(&config, weights, &device);
            let sha256 = hash
                .join()
                .unwrap_or_else(|payload| std::panic::resume_unwind(payload));
            (model, sha256)
        });
        let model = model?;
        let sha256 = sha256?;
        let refiner = match &config.refiner {
            Some(rel) => {
                let path = bpk.parent().unwrap_or(Path::new(".")).join(rel);
                let refiner = Refiner::load(&path).map_err(|e| {
                    ModelError::BadInput(format!(
                        "{}: its refiner {}: {e}",
                        sibling(weights, "json").display(),
                        path.display()
                    ))
                })?;
                Some(refiner)
            }
            None => None,
        };
        Ok(Self {
            model: model.valid(),
            config,
            device,
            weights_sha256: Some(sha256),
            refiner,
        })
    }

    /// A randomly initialised network (for tests and benchmarks), deterministic for `seed`.
    ///
    /// # Panics
    /// If `config` does not validate (a programming error; configurations from files go
    /// through [`Predictor::load`], which returns the error instead).
    pub fn from_config(config: &ModelConfig, seed: u64) -> Predictor {
        if let Err(e) = config.validate() {
            panic!("Predictor::from_config: {e}");
        }
        let device = inference_device();
        let model = init_network(config, seed, &device);
        Self {
            model,
            config: config.clone(),
            device,
            weights_sha256: None,
            refiner: None,
        }
    }

    /// Wrap an already built network (e.g. a trainer's, moved to inference).
    pub fn from_network(model: TaxPoseD, config: ModelConfig) -> Predictor {
        let device = inference_device();
        Self {
            model: model.valid().to_device(&device),
            config,
            device,
            weights_sha256: None,
            refiner: None,
        }
    }

    /// The same predictor with `refiner` as its refinement stage (`None`: without one). The
    /// configuration's `refiner` names the file [`Predictor::load`] reads; this sets the
    /// network itself.
    pub fn with_refiner(mut self, refiner: Option<Arc<Refiner>>) -> Self {
        self.refiner = refiner;
        self
    }

    /// The same predictor reporting `sha256` as its weights' digest (for a network moved
    /// between predictors).
    pub fn with_weights_sha256(mut self, sha256: Option<String>) -> Self {
        self.weights_sha256 = sha256;
        self
    }

    /// The refinement stage, where there is one.
    pub fn refiner(&self) -> Option<&Arc<Refiner>> {
        self.refiner.as_ref()
    }

    /// The shipped weights: `assets/taxposed.bpk` of the source tree if it exists, else
    /// `assets/taxposed.bpk` or `taxposed.bpk` next to the executable; the source-tree path
    /// when none exists (so the error names it).
    pub fn default_weights() -> PathBuf {
        let file = format!("{DEFAULT_WEIGHTS_STEM}.bpk");
        let source = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets")
            .join(&file);
        if source.is_file() {
            return source;
        }
        if let Ok(exe) = std::env::current_exe() {
            if let Some(dir) = exe.parent() {
                for cand in [dir.join("assets").join(&file), dir.join(&file)] {
                    if cand.is_file() {
                        return cand;
                    }
                }
            }
        }
        source
    }

    /// The configuration.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The network.
    pub fn network(&self) -> &TaxPoseD {
        &self.model
    }

    /// SHA-256 of the `.bpk` file (None for a random initialisation).
    pub fn weights_sha256(&self) -> Option<String> {
        self.weights_sha256.clone()
    }

    /// The burn backend running the model ("flex" on CPU).
    pub fn backend_name(&self) -> &'static str {
        device_name()
    }

    /// The collision-aware push of each placement (None when the configuration has it off),
    /// against the full observed clouds.
    fn push(&self, observation: &Observation, poses: &[Isometry3<f64>]) -> Option<Vec<PushOut>> {
        self.config.push_out.as_ref().map(|cfg| {
            push_out_all(
                &observation.action.points_m,
                &observation.anchor.points_m,
                poses,
                cfg,
            )
        })
    }

    /// The refinement stage on each placement (None without a refiner).
    fn refine(
        &self,
        observation: &Observation,
        poses: &[Isometry3<f64>],
    ) -> Result<Option<Vec<Option<Refined>>>, ModelError> {
        self.refiner
            .as_ref()
            .map(|r| r.refine_all(observation, poses))
            .transpose()
    }

    fn prepare(&self, obs: &Observation) -> Result<Prepared, ModelError> {
        check_cloud(&obs.action, "action")?;
        check_cloud(&obs.anchor, "anchor")?;
        let pick = |c: &Cloud, idx: Vec<usize>| -> Vec<Point3<f32>> {
            idx.into_iter().map(|i| c.points_m[i]).collect()
        };
        let n = self.config.points_action;
        let action_m = pick(&obs.action, farthest_point_indices(&obs.action.points_m, n));
        let anchor_idx = match self.config.anchor_spacing_m {
            Some(spacing_m) => {
                let (fewest, most) = self.config.anchor_points_range();
                farthest_point_indices_spaced(&obs.anchor.points_m, spacing_m as f32, fewest, most)
            }
            None => farthest_point_indices(&obs.anchor.points_m, self.config.points_anchor),
        };
        let anchor_m = pick(&obs.anchor, anchor_idx);
        let m = anchor_m.len();
        let mut c = Vector3::<f64>::zeros();
        for p in &anchor_m {
            c += p.coords.cast::<f64>();
        }
        let offset_m = c / anchor_m.len() as f64;
        let flat = |pts: &[Point3<f32>]| -> Vec<f32> {
            pts.iter()
                .flat_map(|p| {
                    [
                        (p.x as f64 - offset_m.x) as f32,
                        (p.y as f64 - offset_m.y) as f32,
                        (p.z as f64 - offset_m.z) as f32,
                    ]
                })
                .collect()
        };
        let action = float_tensor(flat(&action_m), [1, n, 3], &self.device);
        let anchor = float_tensor(flat(&anchor_m), [1, m, 3], &self.device);
        Ok(Prepared {
            action_m,
            anchor_m,
            offset_m,
            action,
            anchor,
        })
    }

    /// K cross-poses for one observation: p(z|X) once, K draws (hard Gumbel samples; for p_B
    /// shared out over the anchor's parts where `anchor_draws` says so), the decoder batched
    /// over K. Deterministic for `seed`. Everything returned is in the observation's world
    /// frame. Runs on the calling thread: a caller outside rayon's pool that predicts once at
    /// a time can hand the whole call to it with [`crate::model::on_pool::on_pool`] (as `viz`
    /// does); `eval`'s own threads each predict where they are.
    pub fn predict(
        &self,
        observation: &Observation,
        samples_k: usize,
        seed: u64,
    ) -> Result<Prediction, ModelError> {
        if samples_k == 0 {
            return Err(ModelError::BadInput("samples_k must be at least 1".into()));
        }
        let t0 = Instant::now();
        let prep = self.prepare(observation)?;
        let prepare_ms = ms(t0);
        let (n, m) = (self.config.points_action, prep.anchor_m.len());

        let t1 = Instant::now();
        let prior = self
            .model
            .prior_logits(prep.action.clone(), prep.anchor.clone());
        let (prior_action, prior_anchor) = match &prior {
            Some((la, lb)) => (
                to_host(softmax(la.clone(), 1)),
                to_host(softmax(lb.clone(), 1)),
            ),
            None => (Vec::new(), Vec::new()),
        };
        let prior_ms = ms(t1);

        let t2 = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let action_mode = self.config.action_latent == Some(LatentPick::Mode);
        let action_argmax = arg_max(&prior_action);
        // The K draws of (p_A, p_B), as indices: `gumbel_hard`'s picks, without its gradient
        // tensors, or for p_B the draws over the anchor's parts (`anchor_draws`).
        let picks: Option<Vec<(usize, usize)>> = prior.map(|(la, lb)| {
            let (la, lb) = (self.tempered(to_host(la)), self.tempered(to_host(lb)));
            // The noise is drawn either way, so p_B's draws do not depend on how p_A is picked,
            // nor p_A's on how p_B's are made.
            let noise_a = gumbel_noise(&mut rng, samples_k * n);
            let noise_b = gumbel_noise(&mut rng, samples_k * m);
            let anchor_picks: Vec<usize> = match self.config.anchor_draws {
                Some(LatentDraws::Systematic) => {
                    systematic_draws(&lb, &parts(&prep.anchor_m), samples_k, &mut rng)
                }
                Some(LatentDraws::PerPart) => {
                    per_part_draws(&lb, &parts(&prep.anchor_m), samples_k, &mut rng)
                }
                Some(LatentDraws::Independent) | None => {
                    noise_b.chunks(m).map(|gb| gumbel_argmax(&lb, gb)).collect()
                }
            };
            noise_a
                .chunks(n)
                .zip(anchor_picks)
                .map(|(ga, j)| {
                    let i = match action_argmax.filter(|_| action_mode) {
                        Some(i) => i,
                        None => gumbel_argmax(&la, ga),
                    };
                    (i, j)
                })
                .collect()
        });
        // Equal draws decode to equal poses: decode each distinct (p_A, p_B) once, in order of
        // first appearance; `row_of[k]` is the decoded row of sample k.
        let (row_of, firsts) = match &picks {
            Some(p) => distinct(p),
            None => (vec![0; samples_k], Vec::new()),
        };
        let indices: Option<(Vec<usize>, Vec<usize>)> =
            picks.map(|p| firsts.iter().map(|&k| p[k]).unzip());
        let batch = if indices.is_some() { firsts.len() } else { 1 };
        // With p_A at the mode every row's action input is the same: embed it once.
        let shared_action = action_mode && action_argmax.is_some();
        let HostDecoded {
            flows_a,
            flows_b,
            w_a,
            w_b,
            rot,
            tr,
            lat_a,
            lat_b,
        } = self.decode_split(&prep, indices.as_ref(), batch, shared_action);
        let draw_index = |r: usize| indices.as_ref().map(|(ia, ib)| (ia[r], ib[r]));

        let c = prep.offset_m;
        let dist = |pts: &[Point3<f32>], p: &Point3<f32>| -> Vec<f32> {
            pts.iter().map(|q| (q - p).norm()).collect()
        };
        let procrustes = world_transforms(&rot, &tr, batch, &prep.offset_m);
        let pushes = self.push(observation, &procrustes);
        let stage1: Vec<Isometry3<f64>> = match &pushes {
            Some(p) => p.iter().map(|p| p.after).collect(),
            None => procrustes.clone(),
        };
        let refined = self.refine(observation, &stage1)?;
        let mut samples = Vec::with_capacity(samples_k);
        for &r in &row_of {
            let push = pushes.as_ref().map(|p| p[r]);
            let refine = refined.as_ref().and_then(|v| v[r].clone());
            let transform = refine.as_ref().map_or(stage1[r], |f| f.after);
            let world = |v: &[f32], i: usize| {
                Point3::new(
                    (v[i * 3] as f64 + c.x) as f32,
                    (v[i * 3 + 1] as f64 + c.y) as f32,
                    (v[i * 3 + 2] as f64 + c.z) as f32,
                )
            };
            let latent_action_m = world(&lat_a, r);
            let latent_anchor_m = world(&lat_b, r);
            let vecs = |v: &[f32], len: usize| -> Vec<Vector3<f32>> {
                (0..len)
                    .map(|i| {
                        Vector3::new(
                            v[(r * len + i) * 3],
                            v[(r * len + i) * 3 + 1],
                            v[(r * len + i) * 3 + 2],
                        )
                    })
                    .collect()
            };
            let (action_index, anchor_index) = draw_index(r).unzip();
            let (distance_action_m, distance_anchor_m) = match (action_index, anchor_index) {
                (Some(i), Some(j)) => (
                    dist(&prep.action_m, &prep.action_m[i]),
                    dist(&prep.anchor_m, &prep.anchor_m[j]),
                ),
                _ => (
                    dist(&prep.action_m, &latent_action_m),
                    dist(&prep.anchor_m, &latent_anchor_m),
                ),
            };
            samples.push(Sample {
                action_index,
                anchor_index,
                latent_action_m,
                latent_anchor_m,
                distance_action_m,
                distance_anchor_m,
                flow_action_m: vecs(&flows_a, n),
                flow_anchor_m: vecs(&flows_b, m),
                weights_action: w_a[r * n..(r + 1) * n].to_vec(),
                weights_anchor: w_b[r * m..(r + 1) * m].to_vec(),
                transform,
                push,
                refine,
            });
        }
        let decode_ms = ms(t2);
        Ok(Prediction {
            action_points_m: prep.action_m,
            anchor_points_m: prep.anchor_m,
            prior_action,
            prior_anchor,
            posterior: None,
            samples,
            timing: StageTiming {
                prepare_ms,
                prior_ms,
                decode_ms,
            },
        })
    }

    /// Prior logits as the draws use them: divided by `prior_temperature` where it is set.
    fn tempered(&self, mut logits: Vec<f32>) -> Vec<f32> {
        if let Some(t) = self.config.prior_temperature {
            let t = t as f32;
            logits.iter_mut().for_each(|l| *l /= t);
        }
        logits
    }

    /// The decoder over `batch` rows of the prepared clouds (row r conditioned on the draw
    /// `(ia[r], ib[r])`, or no draw for TAX-Pose), read back to the host. The rows are split
    /// into one contiguous part per thread, decoded side by side: every row is computed on its
    /// own (per-row attention and norms, per-element matrix products), so the result is the
    /// same as one batch, bit for bit (tested).
    fn decode_split(
        &self,
        prep: &Prepared,
        indices: Option<&(Vec<usize>, Vec<usize>)>,
        batch: usize,
        shared_action: bool,
    ) -> HostDecoded {
        // One part per thread of the pool (`RAYON_NUM_THREADS`), so a run held to one core
        // stays on one.
        let parts = rayon::current_num_threads().clamp(1, batch.max(1));
        let per = batch.div_ceil(parts).max(1);
        let ranges: Vec<std::ops::Range<usize>> = (0..batch)
            .step_by(per)
            .map(|start| start..(start + per).min(batch))
            .collect();
        if ranges.len() <= 1 {
            return self.decode_rows_host(prep, indices, 0..batch, shared_action);
        }
        let decoded: Vec<HostDecoded> = ranges
            .into_par_iter()
            .map(|rows| self.decode_rows_host(prep, indices, rows, shared_action))
            .collect();
        HostDecoded::concat(decoded)
    }

    /// [`Predictor::decode_split`]'s rows `rows`, in one batch on this thread.
    fn decode_rows_host(
        &self,
        prep: &Prepared,
        indices: Option<&(Vec<usize>, Vec<usize>)>,
        rows: std::ops::Range<usize>,
        shared_action: bool,
    ) -> HostDecoded {
        let (n, m) = (self.config.points_action, prep.anchor_m.len());
        let draws = indices.map(|(ia, ib)| {
            (
                one_hot(ia[rows.clone()].to_vec(), n, &self.device),
                one_hot(ib[rows.clone()].to_vec(), m, &self.device),
            )
        });
        let batch = rows.len();
        let action = prep.action.clone().repeat_dim(0, batch);
        let anchor = prep.anchor.clone().repeat_dim(0, batch);
        let decoded = self.model.decode_rows(
            action,
            anchor,
            draws.as_ref().map(|(a, b)| (a, b)),
            [shared_action, false],
        );
        HostDecoded {
            flows_a: to_host(decoded.output.flow_action),
            flows_b: to_host(decoded.output.flow_anchor),
            w_a: to_host(decoded.output.weights_action),
            w_b: to_host(decoded.output.weights_anchor),
            rot: to_host(decoded.transform.rotation),
            tr: to_host(decoded.transform.translation),
            lat_a: to_host(decoded.latent_action),
            lat_b: to_host(decoded.latent_anchor),
        }
    }

    /// The cross-pose decoded from each chosen latent `(i, j)` (p_A = action point i, p_B =
    /// anchor point j of the points the model sees, as in [`Prediction`]), with the push
    /// applied where the configuration has it on: `[L]` `placed_from_observed`, world frame.
    /// Decoded in batches of `batch` rows (memory grows with it). The TAX-Pose baseline has no
    /// latent and answers with an error, as does an index out of range.
    pub fn decode_latents(
        &self,
        observation: &Observation,
        latents: &[(usize, usize)],
        batch: usize,
    ) -> Result<Vec<Isometry3<f64>>, ModelError> {
        if !self.config.variant.has_latent() {
            return Err(ModelError::BadInput(format!(
                "the {} variant has no latent to choose",
                self.config.variant.as_str()
            )));
        }
        let prep = self.prepare(observation)?;
        let (n, m) = (self.config.points_action, prep.anchor_m.len());
        if let Some((i, j)) = latents.iter().find(|(i, j)| *i >= n || *j >= m) {
            return Err(ModelError::BadInput(format!(
                "latent ({i}, {j}) is out of range for {n} action and {m} anchor points"
            )));
        }
        let mut out = Vec::with_capacity(latents.len());
        for chunk in latents.chunks(batch.max(1)) {
            let b = chunk.len();
            let za = one_hot(chunk.iter().map(|l| l.0).collect(), n, &self.device);
            let zb = one_hot(chunk.iter().map(|l| l.1).collect(), m, &self.device);
            let same = |f: fn(&(usize, usize)) -> usize| chunk.iter().all(|l| f(l) == f(&chunk[0]));
            let decoded = self.model.decode_rows(
                prep.action.clone().repeat_dim(0, b),
                prep.anchor.clone().repeat_dim(0, b),
                Some((&za, &zb)),
                [same(|l| l.0), same(|l| l.1)],
            );
            let rot = to_host(decoded.transform.rotation);
            let tr = to_host(decoded.transform.translation);
            let poses = world_transforms(&rot, &tr, b, &prep.offset_m);
            let poses = match self.push(observation, &poses) {
                Some(pushes) => pushes.iter().map(|p| p.after).collect(),
                None => poses,
            };
            match self.refine(observation, &poses)? {
                Some(refined) => out.extend(
                    poses
                        .iter()
                        .zip(refined)
                        .map(|(p, r)| r.map_or(*p, |r| r.after)),
                ),
                None => out.extend(poses),
            }
        }
        Ok(out)
    }

    /// q(z|Y) over a demo (downsampled like an observation), world frame. The TAX-Pose
    /// baseline has no q(z|Y) and answers with an error.
    pub fn posterior(&self, demo: &Observation) -> Result<Posterior, ModelError> {
        let prep = self.prepare(demo)?;
        let Some((qa, qb)) = self.model.posterior_logits(prep.action, prep.anchor) else {
            return Err(ModelError::BadInput(format!(
                "the {} variant has no q(z|Y)",
                self.config.variant.as_str()
            )));
        };
        Ok(Posterior {
            action_points_m: prep.action_m,
            anchor_points_m: prep.anchor_m,
            action: to_host(softmax(qa, 1)),
            anchor: to_host(softmax(qb, 1)),
        })
    }
}
