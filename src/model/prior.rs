//! The learned prior p(z|X): a DGCNN per object (3-D input, each object centred on its own
//! mean), a cross-object transformer per direction (its output used directly, no residual), and
//! a shared per-point MLP giving one logit per point.

use super::config::ModelConfig;
use super::dgcnn::Dgcnn;
use super::layers::Mlp;
use super::transformer::CrossTransformer;
use burn::prelude::*;

/// p(z|X) over the action points and over the anchor points.
#[derive(Module, Debug)]
pub struct Prior {
    emb_action: Dgcnn,
    emb_anchor: Dgcnn,
    tf_action: CrossTransformer,
    tf_anchor: CrossTransformer,
    head: Mlp,
}

impl Prior {
    /// A prior with the configuration's sizes.
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        Self {
            emb_action: Dgcnn::new(3, &c.edge_channels, c.width, c.k, device),
            emb_anchor: Dgcnn::new(3, &c.edge_channels, c.width, c.k, device),
            tf_action: CrossTransformer::new(c.width, c.heads, c.ff, device),
            tf_anchor: CrossTransformer::new(c.width, c.heads, c.ff, device),
            head: Mlp::new(c.width, &c.prior_hidden, 1, device),
        }
    }

    /// `action`: `[B, N, 3]`, `anchor`: `[B, M, 3]` → logits of p(z_A|X) `[B, N]` and of
    /// p(z_B|X) `[B, M]`.
    pub fn forward(&self, action: Tensor<3>, anchor: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, n, _] = action.dims();
        let m = anchor.dims()[1];
        let a = action.clone() - action.mean_dim(1);
        let y = anchor.clone() - anchor.mean_dim(1);
        let ea = self.emb_action.forward(a);
        let eb = self.emb_anchor.forward(y);
        let (ta, _) = self.tf_action.forward(ea.clone(), eb.clone(), false);
        let (tb, _) = self.tf_anchor.forward(eb, ea, false);
        let la = self.head.forward(ta).reshape([b, n]);
        let lb = self.head.forward(tb).reshape([b, m]);
        (la, lb)
    }
}
