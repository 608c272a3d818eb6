//! The Vector Neurons embedding of one object: VN edge convolutions on the centred cloud, a
//! global mean, an equivariant frame of three vectors, and the invariant read-out of every
//! point's vector features in that frame.
//!
//! For a rotation Q of the centred input: the frame turns, `F ↦ Q F`; the point features turn,
//! `V ↦ Q V`; so `Vᵀ F` (the read-out) does not change. Translations never reach it, because the
//! caller centres the cloud (on its mean, or on the sampled latent point).

use super::knn::knn_indices;
use super::layers::{to_host_ref, Mlp};
use super::matmul::matmul;
use super::vector_neurons::{VnEdge, VnLeaky, VnLinear, VnPointEdge};
use super::vn_edge_mean::EdgeGraph;
use burn::prelude::*;

/// What the embedding gives for one object.
#[derive(Clone, Debug)]
pub struct VnFeatures {
    /// `[B, N, W]` rotation-invariant per-point features.
    pub invariant: Tensor<3>,
    /// `[B, 3, 3]` the object's equivariant frame: column c is the c-th frame vector, in the
    /// input's (scaled) units and axes.
    pub frame: Tensor<3>,
}

/// VN embedding: `[B, N, 3]` centred points (plus invariant scalars per point) → invariant
/// features `[B, N, W]` and a frame `[B, 3, 3]`.
#[derive(Module, Debug)]
pub struct VnEmbedding {
    /// The first edge convolution, on x_i, x_j, x_i × x_j.
    pub first: VnPointEdge,
    /// The later edge convolutions.
    pub edges: Vec<VnEdge>,
    /// `[point features, global mean]` (2·ΣC) → 2·C_last channels (applied without forming the
    /// concatenation: [`VnLeaky::forward_with_global`]).
    pub mix: VnLeaky,
    /// Pooled `2·C_last → C_last` before the frame.
    pub frame_hidden: VnLeaky,
    /// `C_last → 3` frame vectors.
    pub frame_out: VnLinear,
    /// Invariant read-out (3 · 2·C_last scalars, plus the extra scalars) → W.
    pub out: Mlp,
    /// Neighbours per point, self included.
    pub k: usize,
    /// Extra invariant scalars per point the read-out takes (the distance feature: 1).
    pub extra: usize,
}

impl VnEmbedding {
    /// An embedding with VN edge convolutions of `channels` (at least one), `k` neighbours,
    /// output width `width`, and `extra` invariant input scalars per point.
    pub fn new(channels: &[usize], k: usize, width: usize, extra: usize, device: &Device) -> Self {
        let c0 = channels.first().copied().unwrap_or(32);
        let mut edges = Vec::new();
        let mut c_in = c0;
        for &c in channels.iter().skip(1) {
            edges.push(VnEdge::new(c_in, c, device));
            c_in = c;
        }
        let total: usize = channels.iter().sum::<usize>().max(c0);
        let last = c_in;
        Self {
            first: VnPointEdge::new(c0, device),
            edges,
            mix: VnLeaky::new(2 * total, 2 * last, device),
            frame_hidden: VnLeaky::new(2 * last, last, device),
            frame_out: VnLinear::new(last, 3, device),
            out: Mlp::new(3 * 2 * last + extra, &[2 * width], width, device),
            k,
            extra,
        }
    }

    /// `centred`: `[B, N, 3]` the object's points minus its centre, scaled; `extra`: `[B, N, E]`
    /// invariant scalars per point (E = `self.extra`), or `None` when E = 0.
    pub fn forward(&self, centred: Tensor<3>, extra: Option<Tensor<3>>) -> VnFeatures {
        let [b, n, _] = centred.dims();
        let k = self.k.min(n);
        let host = to_host_ref(&centred);
        let graph = EdgeGraph::new(&knn_indices(&host, b, n, 3, k), b, n, k, &centred.device());
        let mut f = self.first.forward(centred, &graph);
        let mut all = vec![f.clone()];
        for e in &self.edges {
            f = e.forward(f, &graph);
            all.push(f.clone());
        }
        let f = Tensor::cat(all, 3);
        let total = f.dims()[3];
        let g = f.clone().mean_dim(1).reshape([b, 3, total]);
        let v = self.mix.forward_with_global(f, g);
        let c2 = v.dims()[3];
        let pooled = v.clone().mean_dim(1);
        let frame = self
            .frame_out
            .forward(self.frame_hidden.forward(pooled))
            .reshape([b, 3, 3]);
        // [B, N, C2, 3] × [B, 3, 3]: every channel's coordinates in the frame.
        let inv = matmul(v.swap_dims(2, 3).reshape([b, n * c2, 3]), frame.clone()).reshape([
            b,
            n,
            c2 * 3,
        ]);
        let inv = match extra {
            Some(e) if self.extra > 0 => Tensor::cat(vec![inv, e], 2),
            _ => inv,
        };
        VnFeatures {
            invariant: self.out.forward(inv),
            frame,
        }
    }
}
