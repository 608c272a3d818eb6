//! Inference: one observation and K in, a [`Prediction`] out.
//!
//! The prior p(z|X) runs once; the K latent draws are decoded as one batch. Deterministic for a
//! seed. All points and transforms are in the **world frame** of the observation, metres.
//!
//! (Contract shared by `viz`, `eval` and `train`; the model issue implements [`Predictor`].)

use nalgebra::{Isometry3, Point3, Vector3};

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
    /// `[N_B, 3]` predicted anchor flow g_j (y_j + g_j corresponds to a placed action point).
    pub flow_anchor_m: Vec<Vector3<f32>>,
    /// `[N_A]` per-point Procrustes weights of the action pairs; sums to 1.
    pub weights_action: Vec<f32>,
    /// `[N_B]` per-point Procrustes weights of the anchor pairs; sums to 1.
    pub weights_anchor: Vec<f32>,
    /// The predicted cross-pose `placed_from_observed` (world frame): applied to the observed
    /// action cloud it gives the predicted placement.
    pub transform: Isometry3<f64>,
}

/// Milliseconds per inference stage.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTiming {
    /// Downsampling, centring and tensor upload.
    pub prepare_ms: f64,
    /// p(z|X) forward pass.
    pub prior_ms: f64,
    /// Gumbel draws + decoder forward for all K + Procrustes.
    pub decode_ms: f64,
}
