//! The cross-object transformer of TAX-Pose: one pre-LayerNorm encoder layer over the *other*
//! object and one decoder layer over the object itself (self-attention, cross-attention to the
//! encoded other object, feed-forward), final LayerNorms, no dropout, no positional encoding.
//! The decoder's cross-attention weights, averaged over heads, are the soft correspondence.

use super::attention_core;
use super::layers::RefLayerNorm;
use super::matmul::{linear, matmul};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;

/// Multi-head attention with separate query/key/value/output projections.
#[derive(Module, Debug)]
pub struct Attention {
    /// Query projection `W → W`.
    pub query: Linear,
    /// Key projection.
    pub key: Linear,
    /// Value projection.
    pub value: Linear,
    /// Output projection.
    pub output: Linear,
    /// Number of heads.
    pub heads: usize,
}

impl Attention {
    /// Attention of width `width` with `heads` heads.
    pub fn new(width: usize, heads: usize, device: &Device) -> Self {
        let lin = || LinearConfig::new(width, width).init(device);
        Self {
            query: lin(),
            key: lin(),
            value: lin(),
            output: lin(),
            heads,
        }
    }

    fn split(&self, x: Tensor<3>) -> Tensor<4> {
        let [b, l, w] = x.dims();
        x.reshape([b, l, self.heads, w / self.heads])
            .swap_dims(1, 2)
    }

    /// `query`: `[B, Lq, W]`, `context`: `[B, Lk, W]` → `[B, Lq, W]`, and, when asked, the
    /// attention weights averaged over heads `[B, Lq, Lk]` (rows sum to 1).
    pub fn forward(
        &self,
        query: Tensor<3>,
        context: Tensor<3>,
        weights: bool,
    ) -> (Tensor<3>, Option<Tensor<3>>) {
        let [b, lq, w] = query.dims();
        let q = linear(&self.query, query);
        let k = linear(&self.key, context.clone());
        let v = linear(&self.value, context);
        // On Flex the core runs as two fused kernels on the unsplit projections
        // ([`attention_core`]): a tenth or more of a training step was the composed ops'
        // passes and allocations over the `[B, heads, L_q, L_k]` scores.
        if let Some(att) = attention_core::probabilities(&q, &k, self.heads) {
            if let Some(ctx) = attention_core::context(&att, &v) {
                let lk = att.dims()[3];
                let avg = weights.then(|| att.mean_dim(1).reshape([b, lq, lk]));
                return (linear(&self.output, ctx), avg);
            }
        }
        let (q, k, v) = (self.split(q), self.split(k), self.split(v));
        let (ctx, avg) = if weights {
            let dh = (w / self.heads) as f64;
            let scores = matmul(q, k.swap_dims(2, 3)).div_scalar(dh.sqrt());
            let att = softmax(scores, 3);
            let ctx = matmul(att.clone(), v);
            let lk = att.dims()[3];
            (ctx, Some(att.mean_dim(1).reshape([b, lq, lk])))
        } else {
            (
                attention(q, k, v, None, None, AttentionModuleOptions::default()),
                None,
            )
        };
        let ctx = ctx.swap_dims(1, 2).reshape([b, lq, w]);
        (linear(&self.output, ctx), avg)
    }
}

/// Position-wise feed-forward `W → FF → W` with ReLU.
#[derive(Module, Debug)]
pub struct FeedForward {
    /// `W → FF`.
    pub inner: Linear,
    /// `FF → W`.
    pub outer: Linear,
}

impl FeedForward {
    /// A feed-forward block.
    pub fn new(width: usize, ff: usize, device: &Device) -> Self {
        Self {
            inner: LinearConfig::new(width, ff).init(device),
            outer: LinearConfig::new(ff, width).init(device),
        }
    }

    /// `[B, L, W] → [B, L, W]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        linear(&self.outer, relu(linear(&self.inner, x)))
    }
}

/// One encoder layer and one decoder layer, pre-norm, with final norms.
#[derive(Module, Debug)]
pub struct CrossTransformer {
    enc_norm_attn: RefLayerNorm,
    enc_attn: Attention,
    enc_norm_ff: RefLayerNorm,
    enc_ff: FeedForward,
    enc_norm_out: RefLayerNorm,
    dec_norm_self: RefLayerNorm,
    dec_self: Attention,
    dec_norm_cross: RefLayerNorm,
    dec_cross: Attention,
    dec_norm_ff: RefLayerNorm,
    dec_ff: FeedForward,
    dec_norm_out: RefLayerNorm,
}

impl CrossTransformer {
    /// A cross transformer of width `width`, `heads` heads, feed-forward `ff`.
    pub fn new(width: usize, heads: usize, ff: usize, device: &Device) -> Self {
        let ln = || RefLayerNorm::new(width, device);
        Self {
            enc_norm_attn: ln(),
            enc_attn: Attention::new(width, heads, device),
            enc_norm_ff: ln(),
            enc_ff: FeedForward::new(width, ff, device),
            enc_norm_out: ln(),
            dec_norm_self: ln(),
            dec_self: Attention::new(width, heads, device),
            dec_norm_cross: ln(),
            dec_cross: Attention::new(width, heads, device),
            dec_norm_ff: ln(),
            dec_ff: FeedForward::new(width, ff, device),
            dec_norm_out: ln(),
        }
    }

    /// `own`: `[B, N, W]`, `other`: `[B, M, W]` → the decoded own features `[B, N, W]`, and
    /// (with `weights`) the cross-attention of own points over other points `[B, N, M]`.
    pub fn forward(
        &self,
        own: Tensor<3>,
        other: Tensor<3>,
        weights: bool,
    ) -> (Tensor<3>, Option<Tensor<3>>) {
        // Encoder over the other object.
        let h = self.enc_norm_attn.forward(other.clone());
        let mut m = other + self.enc_attn.forward(h.clone(), h, false).0;
        m = m.clone() + self.enc_ff.forward(self.enc_norm_ff.forward(m));
        let memory = self.enc_norm_out.forward(m);
        // Decoder over the object itself.
        let h = self.dec_norm_self.forward(own.clone());
        let mut x = own + self.dec_self.forward(h.clone(), h, false).0;
        let (cross, att) =
            self.dec_cross
                .forward(self.dec_norm_cross.forward(x.clone()), memory, weights);
        x = x + cross;
        x = x.clone() + self.dec_ff.forward(self.dec_norm_ff.forward(x));
        (self.dec_norm_out.forward(x), att)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::test_tensors::{max_abs_diff, normal};

    #[test]
    fn the_fused_attention_core_matches_burns_attention_kernel() {
        // The inference path on Flex (the kernels of `attention_core`) against burn's own
        // attention op on the same projections.
        let device = Device::flex();
        let att = Attention::new(32, 4, &device);
        let query = normal([3, 20, 32], 0.0, 1.0, 1, &device);
        let context = normal([3, 27, 32], 0.0, 1.0, 2, &device);
        let (ours, _) = att.forward(query.clone(), context.clone(), false);
        let q = att.split(att.query.forward(query));
        let k = att.split(att.key.forward(context.clone()));
        let v = att.split(att.value.forward(context));
        let ctx = attention(q, k, v, None, None, AttentionModuleOptions::default())
            .swap_dims(1, 2)
            .reshape([3, 20, 32]);
        let reference = att.output.forward(ctx);
        let diff = max_abs_diff(ours, reference);
        assert!(diff < 1e-5, "{diff}");
    }
}
