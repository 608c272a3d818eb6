//! Hard Gumbel-softmax with straight-through gradients, and the latent point it selects.
//!
//! The noise is drawn on the host from a seeded generator, so draws are reproducible and do
//! not depend on the backend's global random state.

use super::layers::{float_tensor, to_host_ref};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use rand::Rng;

/// One hard draw per batch row.
#[derive(Clone, Debug)]
pub struct GumbelDraw {
    /// `[B, N]` exactly one-hot in value; its gradient is that of the soft sample
    /// `softmax((logits + g) / τ)`.
    pub selection: Tensor<2>,
    /// `[B]` the selected index per row.
    pub index: Vec<usize>,
}

/// `count` standard Gumbel samples `−ln(−ln u)`, `u ∈ (0, 1)`.
pub fn gumbel_noise(rng: &mut impl Rng, count: usize) -> Vec<f32> {
    (0..count)
        .map(|_| {
            let u: f64 = rng.random::<f64>().clamp(1e-12, 1.0 - 1e-12);
            (-(-u.ln()).ln()) as f32
        })
        .collect()
}

/// Hard, straight-through Gumbel-softmax over dim 1 of `logits` (`[B, N]`) with the given
/// noise (`[B·N]`, row-major) and temperature `tau`.
pub fn gumbel_hard(logits: Tensor<2>, noise: Vec<f32>, tau: f64) -> GumbelDraw {
    let [b, n] = logits.dims();
    let dev = logits.device();
    let host = to_host_ref(&logits);
    let mut index = Vec::with_capacity(b);
    let mut hard = vec![0.0f32; b * n];
    for r in 0..b {
        let best = gumbel_argmax(&host[r * n..(r + 1) * n], &noise[r * n..(r + 1) * n]);
        index.push(best);
        hard[r * n + best] = 1.0;
    }
    let g = float_tensor(noise, [b, n], &dev);
    let soft = softmax((logits + g).div_scalar(tau), 1);
    // hard + (soft − soft): the value is exactly the one-hot, the gradient that of `soft`.
    let selection = float_tensor(hard, [b, n], &dev) + (soft.clone() - soft.detach());
    GumbelDraw { selection, index }
}

/// The index a hard Gumbel draw selects: the argmax of `logits + noise` (`[N]` each), the first
/// of equal values. What [`gumbel_hard`] picks per row, without the tensors for its gradient.
pub fn gumbel_argmax(logits: &[f32], noise: &[f32]) -> usize {
    let mut best = 0;
    let mut val = f32::NEG_INFINITY;
    for (j, (l, g)) in logits.iter().zip(noise).enumerate() {
        let v = l + g;
        if v > val {
            val = v;
            best = j;
        }
    }
    best
}

/// A fixed draw: row r selects `index[r]` of `n` points, `[B, n]` exactly one-hot and without
/// gradient (decoding chosen latents, e.g. the latent sweep). Indices must be `< n`.
pub fn one_hot(index: Vec<usize>, n: usize, device: &Device) -> GumbelDraw {
    let mut hard = vec![0.0f32; index.len() * n];
    for (r, &j) in index.iter().enumerate() {
        hard[r * n + j] = 1.0;
    }
    GumbelDraw {
        selection: float_tensor(hard, [index.len(), n], device),
        index,
    }
}

/// The selected point `Σᵢ sᵢ xᵢ`: `selection` `[B, N]`, `points` `[B, N, 3]` → `[B, 1, 3]`.
/// With a one-hot selection the value is exactly the selected point.
pub fn select_point(selection: Tensor<2>, points: Tensor<3>) -> Tensor<3> {
    (points * selection.unsqueeze_dim::<3>(2)).sum_dim(1)
}
