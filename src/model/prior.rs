//! The learned prior p(z|X): a DGCNN per object (3-D input, each object centred on its own
//! mean), a cross-object transformer per direction (its output used directly, no residual), and
//! a shared per-point MLP giving one logit per point.
//!
//! With [`ModelConfig::vector_neurons`] the DGCNNs are Vector Neurons embeddings, whose
//! read-out is rotation invariant: p(z|X) is then unchanged, point by point, by any rigid
//! motion of either object.

use super::config::ModelConfig;
use super::dgcnn::Dgcnn;
use super::layers::Mlp;
use super::transformer::CrossTransformer;
use super::vn_embedding::VnEmbedding;
use burn::prelude::*;

/// p(z|X) over the action points and over the anchor points.
#[derive(Module, Debug)]
pub struct Prior {
    emb_action: Option<Dgcnn>,
    emb_anchor: Option<Dgcnn>,
    vn_action: Option<VnEmbedding>,
    vn_anchor: Option<VnEmbedding>,
    tf_action: CrossTransformer,
    tf_anchor: CrossTransformer,
    head: Mlp,
    #[module(skip)]
    scale: f64,
}

impl Prior {
    /// A prior with the configuration's sizes.
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let vn = c.vector_neurons.as_ref();
        let dgcnn = || {
            vn.is_none()
                .then(|| Dgcnn::new(3, &c.edge_channels, c.width, c.k, device))
        };
        let vne = || vn.map(|_| VnEmbedding::new(&c.edge_channels, c.k, c.width, 0, device));
        Self {
            emb_action: dgcnn(),
            emb_anchor: dgcnn(),
            vn_action: vne(),
            vn_anchor: vne(),
            tf_action: CrossTransformer::new(c.width, c.heads, c.ff, device),
            tf_anchor: CrossTransformer::new(c.width, c.heads, c.ff, device),
            head: Mlp::new(c.width, &c.prior_hidden, 1, device),
            scale: vn.map_or(1.0, |v| v.scale_per_m),
        }
    }

    /// `action`: `[B, N, 3]`, `anchor`: `[B, M, 3]` → logits of p(z_A|X) `[B, N]` and of
    /// p(z_B|X) `[B, M]`.
    pub fn forward(&self, action: Tensor<3>, anchor: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, n, _] = action.dims();
        let m = anchor.dims()[1];
        let a = action.clone() - action.mean_dim(1);
        let y = anchor.clone() - anchor.mean_dim(1);
        let embed = |d: &Option<Dgcnn>, v: &Option<VnEmbedding>, x: Tensor<3>| match (d, v) {
            (_, Some(v)) => v.forward(x.mul_scalar(self.scale), None).invariant,
            (Some(d), None) => d.forward(x),
            (None, None) => unreachable!("a prior has a DGCNN or a VN embedding per object"),
        };
        let ea = embed(&self.emb_action, &self.vn_action, a);
        let eb = embed(&self.emb_anchor, &self.vn_anchor, y);
        let (ta, _) = self.tf_action.forward(ea.clone(), eb.clone(), false);
        let (tb, _) = self.tf_anchor.forward(eb, ea, false);
        let la = self.head.forward(ta).reshape([b, n]);
        let lb = self.head.forward(tb).reshape([b, m]);
        (la, lb)
    }
}
