//! Vector Neurons (Deng et al., ICCV 2021): layers whose features are 3-vectors that turn with
//! the input, so a rotation of the input rotates every feature.
//!
//! Layout: channels last, the vector axis just before them, `[.., 3, C]`, so that a VN linear
//! layer is one matrix multiply over the channels. A rotation Q acts on the vector axis:
//! `V ↦ Q V`. Every layer here commutes with it exactly (linear without bias, the direction-
//! preserving leaky ReLU, means), and the first edge convolution's cross product makes the
//! network SO(3)- and not O(3)-equivariant: a mirrored input is not the mirrored output.

use super::matmul::{linear, matmul};
use burn::module::Param;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;

use super::vn_edge_mean::{edge_mean_points, edge_mean_split, EdgeGraph};
use super::vn_leaky_rows::leaky_rows;

/// Added to ‖d‖² in the leaky ReLU so a zero direction stays finite.
const DIRECTION_EPS: f64 = 1e-6;

/// Slope of the VN leaky ReLU (the yardstick's 0.2).
const SLOPE: f64 = 0.2;

/// A VN linear layer: `[.., 3, C_in] → [.., 3, C_out]`, `V ↦ V W`, no bias.
#[derive(Module, Debug)]
pub struct VnLinear {
    /// `[C_in, C_out]` channel-mixing weight.
    pub linear: Linear,
}

impl VnLinear {
    /// A layer `c_in → c_out` channels.
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            linear: LinearConfig::new(c_in, c_out).with_bias(false).init(device),
        }
    }

    /// `[.., 3, C_in] → [.., 3, C_out]`, as one `[rows, C_in] × [C_in, C_out]` product
    /// ([`linear`] folds the leading dimensions into the rows).
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        linear(&self.linear, x)
    }
}

/// The VN leaky ReLU of features `q` by directions `d` (same shape, vector axis `vec_dim`):
/// per channel, `q` is kept where `⟨q, d⟩ ≥ 0`; otherwise its component along `d` is removed,
/// blended with slope 0.2. Equivariant: both inputs turn together and the dot products don't
/// change.
pub fn vn_leaky_relu<const D: usize>(q: Tensor<D>, d: Tensor<D>, vec_dim: usize) -> Tensor<D> {
    let dot = (q.clone() * d.clone()).sum_dim(vec_dim);
    let dd = (d.clone() * d.clone())
        .sum_dim(vec_dim)
        .add_scalar(DIRECTION_EPS);
    let coef = (dot.clamp_max(0.0) / dd).mul_scalar(1.0 - SLOPE);
    q - d * coef
}

/// A VN linear layer producing features and directions, then the leaky ReLU:
/// `[.., 3, C_in] → [.., 3, C_out]`.
#[derive(Module, Debug)]
pub struct VnLeaky {
    /// `C_in → 2·C_out`: the features, then the directions (C_out is half its width).
    pub linear: VnLinear,
}

impl VnLeaky {
    /// A block `c_in → c_out`.
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            linear: VnLinear::new(c_in, 2 * c_out, device),
        }
    }

    /// `[.., 3, C_in] → [.., 3, C_out]` (vector axis second to last).
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        leaky_rows(self.linear.forward(x))
    }

    /// The block on `[local_p, global]` for every point p without forming the concatenation:
    /// `local` `[B, N, 3, C_l]`, `global` `[B, 3, C_g]` (the same for every point; C_l + C_g
    /// = C_in) → `[B, N, 3, C_out]`. The linear map splits, `[l, g] W = l W_l + g W_g`, so
    /// `g W_g` is computed once per item and broadcast.
    pub fn forward_with_global(&self, local: Tensor<4>, global: Tensor<3>) -> Tensor<4> {
        let [b, n, _, c_l] = local.dims();
        let c_g = global.dims()[2];
        let w = self.linear.linear.weight.val();
        let c2 = w.dims()[1];
        let e_l = matmul(local.reshape([b * n * 3, c_l]), w.clone().narrow(0, 0, c_l))
            .reshape([b, n, 3, c2]);
        let e_g =
            matmul(global.reshape([b * 3, c_g]), w.narrow(0, c_l, c_g)).reshape([b, 1, 3, c2]);
        leaky_rows(e_l + e_g)
    }
}

/// The first VN edge convolution, on points: per edge (i, j) the three vectors x_i, x_j and
/// x_i × x_j are mixed into C features and C directions, the leaky ReLU applied, the mean
/// taken over the k neighbours, then a per-point VN leaky block.
#[derive(Module, Debug)]
pub struct VnPointEdge {
    /// `[3, 2C]` weights of x_i, x_j, x_i × x_j for the features and the directions.
    pub mix: Param<Tensor<2>>,
    /// Per-point `C → C` block after the mean.
    pub post: VnLeaky,
    /// C.
    pub channels: usize,
}

impl VnPointEdge {
    /// An edge convolution with `c` output channels.
    pub fn new(c: usize, device: &Device) -> Self {
        Self {
            mix: Param::from_tensor(Tensor::random(
                [3, 2 * c],
                burn::tensor::Distribution::Uniform(-1.0, 1.0),
                device,
            )),
            post: VnLeaky::new(c, c, device),
            channels: c,
        }
    }

    /// `points`: `[B, N, 3]` (centred), `graph`: the kNN graph of the `B·N` points →
    /// `[B, N, 3, C]`.
    pub fn forward(&self, points: Tensor<3>, graph: &EdgeGraph) -> Tensor<4> {
        self.post
            .forward(edge_mean_points(points, self.mix.val(), graph))
    }
}

/// A later VN edge convolution: the VN linear map of the edge (f_i, f_j) computed per point
/// (`P f_i + Q f_j`, k× cheaper than on every edge), gathered, the leaky ReLU, the mean over
/// the neighbours, then a per-point VN leaky block.
#[derive(Module, Debug)]
pub struct VnEdge {
    /// `C_in → 2·C_out` on f_i.
    pub own: VnLinear,
    /// `C_in → 2·C_out` on f_j.
    pub neighbour: VnLinear,
    /// Per-point `C_out → C_out` block after the mean.
    pub post: VnLeaky,
    /// C_out.
    pub channels: usize,
}

impl VnEdge {
    /// An edge convolution `c_in → c_out`.
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            own: VnLinear::new(c_in, 2 * c_out, device),
            neighbour: VnLinear::new(c_in, 2 * c_out, device),
            post: VnLeaky::new(c_out, c_out, device),
            channels: c_out,
        }
    }

    /// `features`: `[B, N, 3, C_in]`, `graph`: the kNN graph of the `B·N` points →
    /// `[B, N, 3, C_out]`.
    pub fn forward(&self, features: Tensor<4>, graph: &EdgeGraph) -> Tensor<4> {
        let own = self.own.forward(features.clone());
        let neighbour = self.neighbour.forward(features);
        self.post.forward(edge_mean_split(own, neighbour, graph))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::layers::to_host;
    use crate::model::test_tensors::normal;

    #[test]
    fn the_split_global_block_equals_the_block_on_the_concatenation() {
        let device = Device::flex();
        let (b, n, c_l, c_g) = (2, 7, 6, 6);
        let block = VnLeaky::new(c_l + c_g, 5, &device);
        let local = normal([b, n, 3, c_l], 0.0, 1.0, 1, &device);
        let global = normal([b, 3, c_g], 0.0, 1.0, 2, &device);
        let cat = Tensor::cat(
            vec![
                local.clone(),
                global.clone().unsqueeze_dim::<4>(1).expand([b, n, 3, c_g]),
            ],
            3,
        );
        let reference = to_host(block.forward(cat));
        let split = to_host(block.forward_with_global(local, global));
        assert_eq!(reference.len(), b * n * 3 * 5);
        assert!(reference.iter().any(|x| x.abs() > 0.1));
        let err = reference
            .iter()
            .zip(&split)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 1e-5, "{err}");
    }
}
