//! Small building blocks: per-point MLPs (with or without BatchNorm), the reference
//! LayerNorm, and host/tensor conversion helpers.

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
        let h = self.linear.forward(x.reshape([rows, c_in]));
        let c_out = h.dims()[1];
        let h = relu(self.norm.forward(h));
        let mut out = dims;
        out[D - 1] = c_out;
        h.reshape(out)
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
            x = l.forward(x);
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
        let (var, mean) = x.clone().var_mean(2);
        let std = var.sqrt().add_scalar(1e-6);
        let y = (x - mean) / std;
        y * self.gamma.val().unsqueeze_dims::<3>(&[0, 1])
            + self.beta.val().unsqueeze_dims::<3>(&[0, 1])
    }
}
