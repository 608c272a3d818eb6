//! Softmax over the last dimension as one fused pass with a hand-written backward.
//!
//! burn composes softmax from a max, a subtraction, an exponential, a sum and a division, and
//! differentiates each; on the attention scores `[B, heads, L_q, L_k]` of the four cross
//! transformers of a training step that is about fifteen passes over tensors of up to 1.2 M
//! values. Here the forward is one pass per row and the backward, from the saved output P, is
//! `dX = P ⊙ (dP − Σ_row dP ⊙ P)`: one pass. On the Flex backend (with or without autodiff)
//! the fused kernel runs; elsewhere burn's softmax does. Tested against burn's softmax (values and
//! gradients).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use rayon::prelude::*;

use super::fast_exp::exp_f32;
use super::layers::{flex_tensor, flex_values};

/// Softmax over the last dimension of `x` (any shape `[.., L]`).
pub fn softmax_last<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(&x).unwrap_or_else(|| softmax(x, D - 1))
}

/// Whether `x` is a Flex tensor tracked by autodiff (without checkpointing).
pub fn is_autodiff_flex<const D: usize>(x: &Tensor<D>) -> bool {
    x.clone().try_into_primitive::<Autodiff<Flex>>().is_ok()
}

/// Whether `x` is a Flex tensor, with or without autodiff (where [`softmax_last`] runs its
/// kernel).
pub fn is_flex<const D: usize>(x: &Tensor<D>) -> bool {
    is_autodiff_flex(x) || x.clone().try_into_primitive::<Flex>().is_ok()
}

/// Rows per parallel task (a row is well under a microsecond).
const ROWS_PER_TASK: usize = 256;

fn fused<const D: usize>(x: &Tensor<D>) -> Option<Tensor<D>> {
    let row = x.dims()[D - 1];
    if let Ok(t) = x.clone().try_into_primitive::<Autodiff<Flex>>() {
        let out = forward(t.primitive(), row);
        let result = match SoftmaxBackward
            .prepare::<NoCheckpointing>([t.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((out.clone(), row), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(result));
    }
    if let Ok(t) = x.clone().try_into_primitive::<Flex>() {
        return Some(Tensor::from_primitive::<Flex>(forward(&t, row)));
    }
    None
}

fn forward(x: &FlexTensor, row: usize) -> FlexTensor {
    let xs = flex_values(x);
    let mut out = vec![0.0f32; xs.len()];
    out.par_chunks_mut(row.max(1))
        .zip(xs.par_chunks(row.max(1)))
        .with_min_len(ROWS_PER_TASK)
        .for_each(|(o, r)| {
            let max = r.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            // The exponentials in a loop of their own (it vectorises), then their sum in order.
            for (oi, &xi) in o.iter_mut().zip(r) {
                *oi = exp_f32(xi - max);
            }
            let sum: f32 = o.iter().sum();
            let inv = 1.0 / sum;
            o.iter_mut().for_each(|v| *v *= inv);
        });
    flex_tensor(out, x.layout().shape().clone())
}

#[derive(Debug)]
struct SoftmaxBackward;

impl Backward<Flex, 1> for SoftmaxBackward {
    /// The output P and the row length.
    type State = (FlexTensor, usize);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [parent] = ops.parents;
        let Some(node) = parent else {
            return;
        };
        let (p, row) = ops.state;
        let (ps, gs) = (flex_values(&p), flex_values(&grad));
        let mut dx = vec![0.0f32; ps.len()];
        dx.par_chunks_mut(row.max(1))
            .zip(ps.par_chunks(row.max(1)).zip(gs.par_chunks(row.max(1))))
            .with_min_len(ROWS_PER_TASK)
            .for_each(|(d, (pr, gr))| {
                let dot: f32 = pr.iter().zip(gr).map(|(a, b)| a * b).sum();
                for ((di, &pi), &gi) in d.iter_mut().zip(pr).zip(gr) {
                    *di = pi * (gi - dot);
                }
            });
        let shape = p.layout().shape().clone();
        grads.register::<Flex>(node.id, flex_tensor(dx, shape));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::{max_abs_diff, normal};

    #[test]
    fn the_kernel_matches_burns_softmax_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        let x = normal([2, 3, 5, 7], 0.0, 3.0, 5, &device);
        let w = normal([2, 3, 5, 7], 0.0, 1.0, 6, &device);
        assert!(is_autodiff_flex(&x));
        let grad_of = |fused_path: bool| {
            let x = x.clone().require_grad();
            let y = if fused_path {
                fused(&x).expect("autodiff flex")
            } else {
                softmax(x.clone(), 3)
            };
            let grads = (y.clone() * w.clone()).sum().backward();
            (y.inner(), x.grad(&grads).expect("a gradient"))
        };
        let (yf, gf) = grad_of(true);
        let (yr, gr) = grad_of(false);
        assert!(max_abs_diff(yf.clone(), yr) < 1e-6);
        assert!(to_host(gr.clone()).iter().any(|g| g.abs() > 1e-2));
        assert!(max_abs_diff(gf, gr) < 1e-5);
        // Rows sum to one.
        let sums = to_host(yf.sum_dim(3));
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5));
        // Inference (no autodiff) takes the kernel too.
        let plain = normal([2, 3, 5, 7], 0.0, 3.0, 7, &Device::flex());
        let fused_plain = fused(&plain).expect("flex");
        assert!(max_abs_diff(fused_plain, softmax(plain, 3)) < 1e-6);
    }
}
