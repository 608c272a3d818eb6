//! DGCNN embedding with a static kNN graph: edge feature `[x_j, x_i]`, a chain of 1×1 edge
//! convolutions (BatchNorm + ReLU) with a max over neighbours after each, the maxima
//! concatenated and projected to the width.

use super::knn::knn_graph;
use super::layers::ConvBnRelu;
use burn::prelude::*;

/// DGCNN: `[B, N, D] → [B, N, W]`.
#[derive(Module, Debug)]
pub struct Dgcnn {
    /// Edge convolutions `2D → c₀ → c₁ → …`.
    pub edges: Vec<ConvBnRelu>,
    /// `Σcᵢ → W` projection of the concatenated maxima.
    pub out: ConvBnRelu,
    /// Neighbours per point, self included.
    pub k: usize,
}

impl Dgcnn {
    /// A DGCNN on `in_dims`-D points with the given edge channels, output `width`, `k`
    /// neighbours.
    pub fn new(
        in_dims: usize,
        edge_channels: &[usize],
        width: usize,
        k: usize,
        device: &Device,
    ) -> Self {
        let mut edges = Vec::with_capacity(edge_channels.len());
        let mut c = 2 * in_dims;
        for &o in edge_channels {
            edges.push(ConvBnRelu::new(c, o, device));
            c = o;
        }
        let total: usize = edge_channels.iter().sum();
        Self {
            edges,
            out: ConvBnRelu::new(total, width, device),
            k,
        }
    }

    /// `points`: `[B, N, D]` → `[B, N, W]`. The graph is built on `points` (values only).
    pub fn forward(&self, points: Tensor<3>) -> Tensor<3> {
        let [b, n, d] = points.dims();
        let k = self.k.min(n);
        let idx = knn_graph(&points, k);
        let xj = points
            .clone()
            .reshape([b * n, d])
            .select(0, idx)
            .reshape([b, n, k, d]);
        let xi = points.unsqueeze_dim::<4>(2).expand([b, n, k, d]);
        let mut e = Tensor::cat(vec![xj, xi], 3);
        let mut maxima = Vec::with_capacity(self.edges.len());
        for layer in &self.edges {
            e = layer.forward(e);
            let c = e.dims()[3];
            maxima.push(e.clone().max_dim(2).reshape([b, n, c]));
        }
        self.out.forward(Tensor::cat(maxima, 2))
    }
}
