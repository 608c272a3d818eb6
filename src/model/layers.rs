//! Small building blocks: per-point MLPs (with or without BatchNorm), the reference
//! LayerNorm, and host/tensor conversion helpers.

use super::layer_norm_rows::layer_norm_rows;
use super::matmul::linear;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::ops::{Backward, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::module::Param;
use burn::nn::{BatchNorm, BatchNormConfig, Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;

/// A float tensor from host data, `shape` elements in row-major order.
pub fn float_tensor<const D: usize>(
    data: Vec<f32>,
    shape: [usize; D],
    device: &Device,
) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// A 1-D index tensor from host indices.
pub fn index_tensor(data: &[usize], device: &Device) -> Tensor<1, Int> {
    let data: Vec<i32> = data.iter().map(|&i| i as i32).collect();
    let n = data.len();
    Tensor::from_data(TensorData::new(data, [n]), device)
}

/// The tensor's values on the host as f32, row-major (any float dtype).
pub fn to_host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().iter::<f32>().collect()
}

/// The tensor's values on the host as f32 without consuming it.
pub fn to_host_ref<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.to_data().iter::<f32>().collect()
}

/// Runs a fused op of two inputs with a hand-written backward on Flex: `run` takes the inputs'
/// primitives and gives the output and the state `backward` needs. Under autodiff (without
/// checkpointing) the output is recorded with `backward` (the state is kept only where a
/// gradient is wanted); on plain Flex only the output is kept. `None` on every other backend,
/// where the caller composes burn's ops.
pub(crate) fn flex_op2<const DA: usize, const DB: usize, const DO: usize, Bw>(
    a: &Tensor<DA>,
    b: &Tensor<DB>,
    backward: Bw,
    run: impl FnOnce(FlexTensor, FlexTensor) -> (FlexTensor, Bw::State),
) -> Option<Tensor<DO>>
where
    Bw: Backward<Flex, 2>,
{
    if let (Ok(pa), Ok(pb)) = (
        a.clone().try_into_primitive::<Autodiff<Flex>>(),
        b.clone().try_into_primitive::<Autodiff<Flex>>(),
    ) {
        let (out, state) = run(pa.primitive().clone(), pb.primitive().clone());
        let result = match backward
            .prepare::<NoCheckpointing>([pa.node(), pb.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(state, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        return Some(Tensor::from_primitive::<Autodiff<Flex>>(result));
    }
    if let (Ok(pa), Ok(pb)) = (
        a.clone().try_into_primitive::<Flex>(),
        b.clone().try_into_primitive::<Flex>(),
    ) {
        return Some(Tensor::from_primitive::<Flex>(run(pa, pb).0));
    }
    None
}

/// A contiguous f32 Flex tensor of `shape` from `values` (row-major), as the fused kernels
/// return their results.
pub(crate) fn flex_tensor(values: Vec<f32>, shape: Shape) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

/// A Flex tensor's values, contiguous, as f32 (copied only when strided), as the fused kernels
/// read their inputs.
pub(crate) fn flex_values(t: &FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => {
            std::borrow::Cow::Owned(t.to_contiguous().as_slice::<f32>().unwrap_or(&[]).to_vec())
        }
    }
}

/// Linear (no bias) + BatchNorm + ReLU on `[.., C_in]`, the 1×1 conv block of DGCNN and
/// PointNet++. BatchNorm normalises over every leading dimension.
#[derive(Module, Debug)]
pub struct ConvBnRelu {
    /// `[C_in, C_out]` weight.
    pub linear: Linear,
    /// Per-channel BatchNorm.
    pub norm: BatchNorm,
}

impl ConvBnRelu {
    /// A new block `c_in → c_out`.
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            linear: LinearConfig::new(c_in, c_out).with_bias(false).init(device),
            norm: BatchNormConfig::new(c_out).init(device),
        }
    }

    /// `[.., C_in] → [.., C_out]`.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let dims = x.dims();
        let c_in = dims[D - 1];
        let rows = x.shape().num_elements() / c_in.max(1);
        let h = linear(&self.linear, x.reshape([rows, c_in]));
        let c_out = h.dims()[1];
        let h = relu(batch_norm_rows(&self.norm, h));
        let mut out = dims;
        out[D - 1] = c_out;
        h.reshape(out)
    }
}

/// `norm` applied to `x`: `[rows, C]`, channels last, with the same parameters, statistics
/// (biased batch variance) and running-average update as burn's `BatchNorm::forward`.
///
/// burn's batch norm wants channels in dimension 1 and moves them to the front with a
/// transposing copy, forward and backward; on rows the statistics are plain column means, so
/// none is needed. Training behaviour (batch statistics, running averages updated) is chosen as
/// burn chooses it: an autodiff device and a layer not frozen.
pub fn batch_norm_rows(norm: &BatchNorm, x: Tensor<2>) -> Tensor<2> {
    let gamma = norm.gamma.val().unsqueeze_dim::<2>(0);
    let beta = norm.beta.val().unsqueeze_dim::<2>(0);
    if x.device().is_autodiff() && norm.training.is_enabled() {
        let mean = x.clone().mean_dim(0);
        let centred = x - mean.clone();
        let variance = centred.clone().square().mean_dim(0);
        let inv_std = variance.clone().add_scalar(norm.epsilon).sqrt().recip();
        let out = centred * (inv_std * gamma) + beta;
        let device = out.device();
        let running = |state: &burn::module::RunningState<Tensor<1>>, batch: Tensor<2>| {
            let old = state.value_sync().to_device(&device);
            let batch = batch.detach().squeeze_dim::<1>(0);
            state.update(
                (old.mul_scalar(1.0 - norm.momentum) + batch.mul_scalar(norm.momentum)).detach(),
            );
        };
        running(&norm.running_mean, mean);
        running(&norm.running_var, variance);
        out
    } else {
        let device = x.device();
        let mean = norm
            .running_mean
            .value()
            .to_device(&device)
            .unsqueeze_dim::<2>(0);
        let var = norm
            .running_var
            .value()
            .to_device(&device)
            .unsqueeze_dim::<2>(0);
        let scale = var.add_scalar(norm.epsilon).sqrt().recip() * gamma;
        (x - mean) * scale + beta
    }
}

/// A stack of [`ConvBnRelu`] blocks.
#[derive(Module, Debug)]
pub struct ConvStack {
    /// The blocks in order.
    pub blocks: Vec<ConvBnRelu>,
}

impl ConvStack {
    /// Blocks `c_in → channels[0] → channels[1] → …`.
    pub fn new(c_in: usize, channels: &[usize], device: &Device) -> Self {
        let mut blocks = Vec::with_capacity(channels.len());
        let mut c = c_in;
        for &o in channels {
            blocks.push(ConvBnRelu::new(c, o, device));
            c = o;
        }
        Self { blocks }
    }

    /// `[.., C_in] → [.., channels.last()]`.
    pub fn forward<const D: usize>(&self, mut x: Tensor<D>) -> Tensor<D> {
        for b in &self.blocks {
            x = b.forward(x);
        }
        x
    }
}

/// A per-point MLP with ReLU between layers and a linear last layer (biases on).
#[derive(Module, Debug)]
pub struct Mlp {
    /// The layers; ReLU after all but the last.
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// `c_in → hidden… → c_out`.
    pub fn new(c_in: usize, hidden: &[usize], c_out: usize, device: &Device) -> Self {
        let mut layers = Vec::with_capacity(hidden.len() + 1);
        let mut c = c_in;
        for &h in hidden.iter().chain(std::iter::once(&c_out)) {
            layers.push(LinearConfig::new(c, h).init(device));
            c = h;
        }
        Self { layers }
    }

    /// `[.., C_in] → [.., C_out]`.
    pub fn forward<const D: usize>(&self, mut x: Tensor<D>) -> Tensor<D> {
        let last = self.layers.len().saturating_sub(1);
        for (i, l) in self.layers.iter().enumerate() {
            x = linear(l, x);
            if i < last {
                x = relu(x);
            }
        }
        x
    }
}

/// The reference implementation's LayerNorm: `γ (x − mean) / (std + 1e-6) + β` over the last
/// dimension, with the unbiased standard deviation.
#[derive(Module, Debug)]
pub struct RefLayerNorm {
    /// `[C]` scale γ.
    pub gamma: Param<Tensor<1>>,
    /// `[C]` shift β.
    pub beta: Param<Tensor<1>>,
}

impl RefLayerNorm {
    /// A LayerNorm over `channels` features (γ = 1, β = 0).
    pub fn new(channels: usize, device: &Device) -> Self {
        Self {
            gamma: Initializer::Ones.init([channels], device),
            beta: Initializer::Zeros.init([channels], device),
        }
    }

    /// `[B, L, C] → [B, L, C]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        layer_norm_rows(x, self.gamma.val(), self.beta.val())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::test_tensors::{normal, uniform};
    use burn::module::RunningState;

    /// A BatchNorm over `c` channels with the given γ, β and running statistics.
    fn norm(c: usize, seed: u64, device: &Device) -> BatchNorm {
        let r = |lo, hi, k| uniform([c], lo, hi, seed * 4 + k, device);
        let mut n = BatchNormConfig::new(c).init(device);
        n.gamma = Param::from_tensor(r(0.5, 1.5, 0));
        n.beta = Param::from_tensor(r(-0.5, 0.5, 1));
        n.running_mean = RunningState::new(r(-0.2, 0.2, 2));
        n.running_var = RunningState::new(r(0.5, 2.0, 3));
        n
    }

    /// Device-side on purpose: it reads gradients of autodiff tensors after `backward`, which
    /// the host-side [`crate::model::test_tensors::max_abs_diff`] cannot.
    fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn row_batch_norm_matches_burns_in_training_and_inference() {
        let dev = Device::flex().autodiff();
        let (rows, c) = (37, 5);
        let x = normal([rows, c], 1.0, 2.0, 3, &dev);
        let w = normal([rows, c], 0.0, 1.0, 4, &dev);
        let (ours, theirs) = (norm(c, 7, &dev), norm(c, 7, &dev));

        // Training: output, input gradient, γ/β gradients and the running statistics.
        let xa = x.clone().require_grad();
        let ya = batch_norm_rows(&ours, xa.clone());
        let ga = (ya.clone() * w.clone()).sum().backward();
        let xb = x.clone().require_grad();
        let yb = theirs.forward(xb.clone());
        let gb = (yb.clone() * w).sum().backward();
        assert!(max_abs_diff(ya, yb) < 1e-5);
        let grad = |t: &Tensor<2>, g| t.grad(g).expect("gradient");
        assert!(max_abs_diff(grad(&xa, &ga), grad(&xb, &gb)) < 1e-4);
        let pgrad = |p: &Param<Tensor<1>>, g| p.val().grad(g).expect("gradient");
        assert!(max_abs_diff(pgrad(&ours.gamma, &ga), pgrad(&theirs.gamma, &gb)) < 1e-4);
        assert!(max_abs_diff(pgrad(&ours.beta, &ga), pgrad(&theirs.beta, &gb)) < 1e-4);
        let stat = |s: &RunningState<Tensor<1>>| s.value_sync();
        assert!(max_abs_diff(stat(&ours.running_mean), stat(&theirs.running_mean)) < 1e-6);
        assert!(max_abs_diff(stat(&ours.running_var), stat(&theirs.running_var)) < 1e-6);
        // The update moved them (momentum 0.1 towards the batch's mean ≈ 1, variance ≈ 4).
        assert!(stat(&ours.running_var).mean().into_scalar::<f32>() > 1.3);

        // Inference (no autodiff): the running statistics.
        let plain = Device::flex();
        let (ours, theirs) = (norm(c, 9, &plain), norm(c, 9, &plain));
        let x = x.inner();
        let d = max_abs_diff(batch_norm_rows(&ours, x.clone()), theirs.forward(x));
        assert!(d < 1e-5, "{d}");
    }
}
