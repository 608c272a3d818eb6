//! Differentiable weighted "dual flow" Procrustes.
//!
//! burn has no differentiable SVD, so the rotation is computed on the host in f64
//! ([`crate::geometry::procrustes`]) and rebuilt on the device as
//! `R = R₀ + J · vec(H − stopgrad(H))`: its value is exactly `R₀` and its gradient the exact
//! Jacobian `J = ∂R/∂H` at `H`.

use super::layers::{float_tensor, to_host_ref};
use crate::geometry::procrustes::{rotation_from_covariance as host_rotation, rotation_jacobian};
use burn::prelude::*;
use nalgebra::Matrix3;

/// A batch of rigid transforms acting on row vectors: `x' = x Rᵀ + t`.
#[derive(Clone, Debug)]
pub struct RigidBatch {
    /// `[B, 3, 3]` rotations.
    pub rotation: Tensor<3>,
    /// `[B, 1, 3]` translations.
    pub translation: Tensor<3>,
}

impl RigidBatch {
    /// Apply to points `[B, N, 3]`.
    pub fn apply(&self, points: Tensor<3>) -> Tensor<3> {
        points.matmul(self.rotation.clone().swap_dims(1, 2)) + self.translation.clone()
    }

    /// Apply the inverse to points `[B, N, 3]`: `(x − t) R`.
    pub fn apply_inverse(&self, points: Tensor<3>) -> Tensor<3> {
        (points - self.translation.clone()).matmul(self.rotation.clone())
    }
}

/// The proper rotation for each cross-covariance `H` `[B, 3, 3]` (see
/// [`crate::geometry::procrustes::rotation_from_covariance`]), differentiable in `H`.
pub fn rotation_from_covariance(h: Tensor<3>) -> Tensor<3> {
    let [b, _, _] = h.dims();
    let dev = h.device();
    let host = to_host_ref(&h);
    let track = dev.is_autodiff();
    let mut r0 = Vec::with_capacity(b * 9);
    let mut jac = Vec::with_capacity(if track { b * 81 } else { 0 });
    for item in host.chunks_exact(9) {
        let hm = Matrix3::from_row_iterator(item.iter().map(|&v| v as f64));
        let r = host_rotation(&hm);
        for i in 0..3 {
            for j in 0..3 {
                r0.push(r[(i, j)] as f32);
            }
        }
        if track {
            for row in rotation_jacobian(&hm) {
                jac.extend(row.iter().map(|&v| v as f32));
            }
        }
    }
    let r0 = float_tensor(r0, [b, 3, 3], &dev);
    if !track {
        return r0;
    }
    let j = float_tensor(jac, [b, 9, 9], &dev);
    let dh = (h.clone() - h.detach()).reshape([b, 9, 1]);
    r0 + j.matmul(dh).reshape([b, 3, 3])
}

/// Weighted centroids and cross-covariance of pairs `src → tgt` (`[B, N, 3]`) with weights
/// `[B, N]` (normalised here): `H = Σ wᵢ (pᵢ − p̄)(qᵢ − q̄)ᵀ`.
fn covariance(
    src: Tensor<3>,
    tgt: Tensor<3>,
    weights: Tensor<2>,
) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let w = weights.clone() / weights.sum_dim(1);
    let w = w.unsqueeze_dim::<3>(2);
    let ps = (src.clone() * w.clone()).sum_dim(1);
    let pt = (tgt.clone() * w.clone()).sum_dim(1);
    let sc = src - ps.clone();
    let tc = tgt - pt.clone();
    ((sc * w).swap_dims(1, 2).matmul(tc), ps, pt)
}

/// The dual-flow fit: action pairs `x_i → x_i + f_i` (weights `w_action`) and anchor pairs
/// `y_j + g_j → y_j` (weights `w_anchor`), one rotation from the summed covariances, the
/// translation the point-count weighted mean of the two estimates. Shapes: `action` `[B, N, 3]`,
/// `flow_action` `[B, N, 3]`, `w_action` `[B, N]`, `anchor` `[B, M, 3]`, `flow_anchor`
/// `[B, M, 3]`, `w_anchor` `[B, M]`.
pub fn dual_flow_procrustes(
    action: Tensor<3>,
    flow_action: Tensor<3>,
    w_action: Tensor<2>,
    anchor: Tensor<3>,
    flow_anchor: Tensor<3>,
    w_anchor: Tensor<2>,
) -> RigidBatch {
    let n = action.dims()[1] as f64;
    let m = anchor.dims()[1] as f64;
    let (ha, psa, pta) = covariance(action.clone(), action + flow_action, w_action);
    let (hb, psb, ptb) = covariance(anchor.clone() + flow_anchor, anchor, w_anchor);
    let rotation = rotation_from_covariance(ha + hb);
    let rt = rotation.clone().swap_dims(1, 2);
    let ta = pta - psa.matmul(rt.clone());
    let tb = ptb - psb.matmul(rt);
    let translation = (ta.mul_scalar(n) + tb.mul_scalar(m)).div_scalar(n + m);
    RigidBatch {
        rotation,
        translation,
    }
}

/// The single-direction fit (the equivariant yardstick's): action pairs `x_i → x_i + f_i`
/// only, weights `w_action`. Shapes: `action`, `flow_action` `[B, N, 3]`, `w_action` `[B, N]`.
pub fn action_flow_procrustes(
    action: Tensor<3>,
    flow_action: Tensor<3>,
    w_action: Tensor<2>,
) -> RigidBatch {
    let (h, ps, pt) = covariance(action.clone(), action + flow_action, w_action);
    let rotation = rotation_from_covariance(h);
    let translation = pt - ps.matmul(rotation.clone().swap_dims(1, 2));
    RigidBatch {
        rotation,
        translation,
    }
}
