//! The Vector Neurons leaky ReLU of per-point features as one fused pass with a hand-written
//! backward.
//!
//! [`super::vector_neurons::vn_leaky_relu`] composes it from burn's ops: a product and a sum for
//! ⟨q, d⟩, another pair for ‖d‖², a clamp, a division, a product and a difference, each with
//! its own output and, under autodiff, its own backward pass. In a training step the VN blocks
//! after every edge convolution and before the frame run it on `[B, N, 3, 2C]` features. Here
//! each channel's two 3-vectors are read once and its output written once, forward, and the
//! backward recomputes it from the saved input (the per-edge kernels of
//! [`super::vn_edge_mean`], one "edge" per point). On Flex (with or without autodiff) the
//! kernel runs; elsewhere the composed ops do. Tested against them in value and gradient.

use super::lanes::with_avx2;
use super::layers::{flex_tensor, flex_values};
use super::vector_neurons::vn_leaky_relu;
use super::vn_edge_mean::{accumulate_leaky, edge_gradient};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use rayon::prelude::*;

/// Rows (points) per parallel task.
const ROWS_PER_TASK: usize = 128;

/// `e` `[.., 3, 2C]` (per row: C features q, then C directions d, vector axis second to last)
/// → `[.., 3, C]`: per channel, `vn_leaky_relu(q, d)`.
pub fn leaky_rows<const D: usize>(e: Tensor<D>) -> Tensor<D> {
    fused(&e).unwrap_or_else(|| {
        let c = e.dims()[D - 1] / 2;
        vn_leaky_relu(e.clone().narrow(D - 1, 0, c), e.narrow(D - 1, c, c), D - 2)
    })
}

fn out_shape(dims: &[usize]) -> Shape {
    let mut out = dims.to_vec();
    let last = out.len() - 1;
    out[last] /= 2;
    Shape::from(out)
}

fn fused<const D: usize>(e: &Tensor<D>) -> Option<Tensor<D>> {
    let dims = e.dims();
    if D < 2 || dims[D - 2] != 3 || !dims[D - 1].is_multiple_of(2) {
        return None;
    }
    if let Ok(t) = e.clone().try_into_primitive::<Autodiff<Flex>>() {
        let out = flex_tensor(forward(t.primitive()), out_shape(&dims));
        let result = match LeakyRowsBackward
            .prepare::<NoCheckpointing>([t.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(t.primitive().clone(), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(result));
    }
    if let Ok(t) = e.clone().try_into_primitive::<Flex>() {
        let out = flex_tensor(forward(&t), out_shape(&dims));
        return Some(Tensor::from_primitive::<Flex>(out));
    }
    None
}

with_avx2! {
/// The forward: `[R, 3, 2C]` → `[R, 3, C]` values.
fn forward(e: &FlexTensor) -> Vec<f32> {
    let es = flex_values(e);
    let c2 = e.layout().shape()[e.layout().shape().num_dims() - 1];
    let (row_in, row_out) = (3 * c2, 3 * c2 / 2);
    let rows = es.len() / row_in.max(1);
    let mut out = vec![0.0f32; rows * row_out];
    out.par_chunks_mut(row_out.max(1))
        .zip(es.par_chunks(row_in.max(1)))
        .with_min_len(ROWS_PER_TASK)
        .for_each(|(o, r)| accumulate_leaky(r, o));
    out
}
}

#[derive(Debug)]
struct LeakyRowsBackward;

impl Backward<Flex, 1> for LeakyRowsBackward {
    /// The input `[.., 3, 2C]`.
    type State = FlexTensor;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<Flex>(&ops.node);
        let [parent] = ops.parents;
        let Some(node) = parent else {
            return;
        };
        let e = ops.state;
        let ge = backward_values(&e, &grad);
        grads.register::<Flex>(node.id, flex_tensor(ge, e.layout().shape().clone()));
    }
}

with_avx2! {
/// The gradient of the input `e` `[R, 3, 2C]` from the output's `grad` `[R, 3, C]`.
fn backward_values(e: &FlexTensor, grad: &FlexTensor) -> Vec<f32> {
    let (es, gs) = (flex_values(e), flex_values(grad));
    let shape = e.layout().shape();
    let c2 = shape[shape.num_dims() - 1];
    let (row_in, row_out) = (3 * c2, 3 * c2 / 2);
    let mut ge = vec![0.0f32; es.len()];
    ge.par_chunks_mut(row_in.max(1))
        .zip(
            es.par_chunks(row_in.max(1))
                .zip(gs.par_chunks(row_out.max(1))),
        )
        .with_min_len(ROWS_PER_TASK)
        .for_each(|(g_in, (r, g_out))| edge_gradient(r, g_out, 1.0, g_in));
    ge
}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::{max_abs_diff, normal};

    #[test]
    fn the_kernel_matches_the_composed_leaky_relu_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        let e = normal([2, 5, 3, 8], 0.0, 1.0, 3, &device);
        let w = normal([2, 5, 3, 4], 0.0, 1.0, 4, &device);
        let run = |ours: bool| {
            let e = e.clone().require_grad();
            let y = if ours {
                fused(&e).expect("autodiff flex")
            } else {
                vn_leaky_relu(e.clone().narrow(3, 0, 4), e.clone().narrow(3, 4, 4), 2)
            };
            let grads = (y.clone() * w.clone()).sum().backward();
            (y.inner(), e.grad(&grads).expect("a gradient"))
        };
        let (y, g) = run(true);
        let (y_ref, g_ref) = run(false);
        assert!(max_abs_diff(y, y_ref) < 1e-5);
        // Both branches occur: some channels pass unchanged (⟨q, d⟩ ≥ 0), some are bent.
        let host = to_host(g.clone());
        assert!(host.iter().any(|v| v.abs() > 1e-2));
        assert!(max_abs_diff(g, g_ref) < 1e-5);
        // Without autodiff the kernel runs too, with the same values; a 3-D input is taken.
        let plain = normal([7, 3, 6], 0.0, 1.0, 5, &Device::flex());
        let reference = vn_leaky_relu(
            plain.clone().narrow(2, 0, 3),
            plain.clone().narrow(2, 3, 3),
            1,
        );
        assert!(max_abs_diff(leaky_rows(plain), reference) < 1e-6);
    }

    #[test]
    fn the_kernel_matches_finite_differences() {
        let device = Device::flex().autodiff();
        let e = normal([4, 3, 6], 0.0, 1.0, 8, &device).require_grad();
        let w = normal([4, 3, 3], 0.0, 1.0, 9, &device);
        let grads = (leaky_rows(e.clone()) * w.clone()).sum().backward();
        let g = to_host(e.grad(&grads).expect("a gradient"));
        let base = to_host(e.clone().inner());
        let wh = to_host(w.clone().inner());
        let loss = |v: &[f32]| -> f64 {
            let t = Tensor::<3>::from_data(TensorData::new(v.to_vec(), [4, 3, 6]), &Device::flex());
            to_host(leaky_rows(t))
                .iter()
                .zip(&wh)
                .map(|(a, b)| (*a as f64) * (*b as f64))
                .sum()
        };
        let h = 1e-3f32;
        for i in (0..base.len()).step_by(5) {
            let (mut up, mut down) = (base.clone(), base.clone());
            up[i] += h;
            down[i] -= h;
            let numeric = (loss(&up) - loss(&down)) / (2.0 * h as f64);
            assert!(
                (numeric - g[i] as f64).abs() < 2e-2,
                "entry {i}: {numeric} vs {}",
                g[i]
            );
        }
    }
}
