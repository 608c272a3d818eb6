//! Losses (sums over points and xyz, mean over the batch): point displacement, direct
//! correspondence, correspondence consistency — each for the action pairs and, as in the dual
//! flow, for the anchor pairs — and the latent terms: KL(q ‖ uniform) and the Jensen–Shannon
//! divergence between q(z|Y) (stop-gradient) and p(z|X).

use super::config::PoseLossForm;
use super::network::Decoded;
use super::procrustes::RigidBatch;
use burn::prelude::*;
use burn::tensor::activation::{log_softmax, softmax};

/// `Σ_points Σ_xyz (a − b)²`, mean over the batch: `[B, N, 3]` × 2 → `[1]`.
fn sum_sq(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    let bsz = a.dims()[0] as f64;
    (a - b).square().sum().div_scalar(bsz)
}

/// `mean_points ‖a − b‖` in decimetres, mean over the batch: `[B, N, 3]` × 2 → `[1]`. The
/// distance is `sqrt(‖·‖² + 1e-10 dm²)`, so its gradient stays finite at 0.
fn mean_dist_dm(a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    (a - b)
        .mul_scalar(10.0)
        .square()
        .sum_dim(2)
        .add_scalar(1e-10)
        .sqrt()
        .mean()
}

/// One pose term in the configured form.
fn term(form: PoseLossForm, a: Tensor<3>, b: Tensor<3>) -> Tensor<1> {
    match form {
        PoseLossForm::SumSquaredM => sum_sq(a, b),
        PoseLossForm::MeanDistanceDm => mean_dist_dm(a, b),
    }
}

/// The three pose terms for one decoded batch against the ground truth `gt`
/// (`placed_from_observed` in the batch frame). `action` `[B, N, 3]`, `anchor` `[B, M, 3]`.
pub struct PoseLosses {
    /// `Σ‖T̂ x − T x‖² + Σ‖T̂⁻¹ y − T⁻¹ y‖²`.
    pub displacement: Tensor<1>,
    /// `Σ‖f − (T x − x)‖² + Σ‖g − (T⁻¹ y − y)‖²`.
    pub direct: Tensor<1>,
    /// `Σ‖f − sg(T̂ x − x)‖² + Σ‖g − sg(T̂⁻¹ y − y)‖²`.
    pub consistency: Tensor<1>,
}

/// Point displacement, direct correspondence and correspondence consistency, each in `form`
/// (with [`PoseLossForm::MeanDistanceDm`] every `Σ‖·‖²` above is a mean distance in dm);
/// without `dual_flow`, the action terms only.
pub fn pose_losses(
    action: Tensor<3>,
    anchor: Tensor<3>,
    decoded: &Decoded,
    gt: &RigidBatch,
    form: PoseLossForm,
    dual_flow: bool,
) -> PoseLosses {
    let sum_sq = |a, b| term(form, a, b);
    if !dual_flow {
        let pred = &decoded.transform;
        let fa = decoded.output.flow_action.clone();
        let gt_a = gt.apply(action.clone());
        let pr_a = pred.apply(action.clone());
        return PoseLosses {
            displacement: sum_sq(pr_a.clone(), gt_a.clone()),
            direct: sum_sq(fa.clone(), gt_a - action.clone()),
            consistency: sum_sq(fa, (pr_a - action).detach()),
        };
    }
    let pred = &decoded.transform;
    let fa = decoded.output.flow_action.clone();
    let fb = decoded.output.flow_anchor.clone();
    let gt_a = gt.apply(action.clone());
    let gt_b = gt.apply_inverse(anchor.clone());
    let pr_a = pred.apply(action.clone());
    let pr_b = pred.apply_inverse(anchor.clone());
    let displacement = sum_sq(pr_a.clone(), gt_a.clone()) + sum_sq(pr_b.clone(), gt_b.clone());
    let direct =
        sum_sq(fa.clone(), gt_a - action.clone()) + sum_sq(fb.clone(), gt_b - anchor.clone());
    let consistency = sum_sq(fa, (pr_a - action).detach()) + sum_sq(fb, (pr_b - anchor).detach());
    PoseLosses {
        displacement,
        direct,
        consistency,
    }
}

/// `KL(q ‖ uniform) = Σ q log q + log N` per row, mean over the batch: logits `[B, N]` → `[1]`.
pub fn kl_to_uniform(logits: Tensor<2>) -> Tensor<1> {
    let [b, n] = logits.dims();
    let logq = log_softmax(logits, 1);
    let q = logq.clone().exp();
    (q * logq)
        .sum()
        .div_scalar(b as f64)
        .add_scalar((n as f64).ln())
}

/// `JSD(q, p) = ½ KL(q ‖ m) + ½ KL(p ‖ m)`, `m = ½(q + p)` clamped at 1e-8, per row, for
/// probabilities `[B, N]` (rows sum to 1) → `[B]`.
pub fn jsd_probs(q: Tensor<2>, p: Tensor<2>) -> Tensor<1> {
    let [b, _] = q.dims();
    let m = (q.clone() + p.clone()).mul_scalar(0.5).clamp_min(1e-8);
    let logm = m.log();
    let kl = |x: Tensor<2>| (x.clone() * (x.clamp_min(1e-8).log() - logm.clone())).sum_dim(1);
    (kl(q) + kl(p)).mul_scalar(0.5).reshape([b])
}

/// The prior loss: JSD between q(z|Y) (stop-gradient) and p(z|X) from their logits `[B, N]`,
/// mean over the batch → `[1]`.
pub fn jsd_loss(q_logits: Tensor<2>, p_logits: Tensor<2>) -> Tensor<1> {
    let q = softmax(q_logits.detach(), 1);
    let p = softmax(p_logits, 1);
    jsd_probs(q, p).mean()
}
