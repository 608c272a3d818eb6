//! The latent conditioning: the distance of every point to the sampled point,
//! `F_i = ‖x_i − p‖₂`, SE(3)-invariant. Where the distance is 0 (the selected point itself, or
//! a duplicate of it) the value is 0 and the gradient is masked to 0 instead of `0 · ∞ = NaN`.

use burn::prelude::*;

/// `points`: `[B, N, 3]`, `latent`: `[B, 1, 3]` → `[B, N, 1]` distances, metres.
pub fn distance_feature(points: Tensor<3>, latent: Tensor<3>) -> Tensor<3> {
    let sq = (points - latent).square().sum_dim(2);
    let zero = sq.clone().lower_equal_elem(1e-14);
    sq.mask_fill(zero.clone(), 1.0).sqrt().mask_fill(zero, 0.0)
}
