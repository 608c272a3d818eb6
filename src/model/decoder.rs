//! The TAX-Pose decoder conditioned on z: a DGCNN per object on the (centred, distance-feature)
//! input, a cross-object transformer per direction added to the DGCNN features, soft
//! correspondence from the last cross-attention, and a per-point head giving a residual flow
//! and a weight logit.

use super::config::ModelConfig;
use super::dgcnn::Dgcnn;
use super::layers::Mlp;
use super::transformer::CrossTransformer;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softmax};

/// Per-point outputs of the decoder.
#[derive(Clone, Debug)]
pub struct DecoderOutput {
    /// `[B, N, 3]` action flow f (x_i + f_i is x_i's predicted place), input frame.
    pub flow_action: Tensor<3>,
    /// `[B, M, 3]` anchor flow g (y_j + g_j is the action point that lands on y_j).
    pub flow_anchor: Tensor<3>,
    /// `[B, N]` Procrustes weights of the action pairs (softmax over points).
    pub weights_action: Tensor<2>,
    /// `[B, M]` Procrustes weights of the anchor pairs.
    pub weights_anchor: Tensor<2>,
}

/// The decoder p(T | X, z).
#[derive(Module, Debug)]
pub struct Decoder {
    emb_action: Dgcnn,
    emb_anchor: Dgcnn,
    tf_action: CrossTransformer,
    tf_anchor: CrossTransformer,
    head_action: Mlp,
    head_anchor: Mlp,
}

impl Decoder {
    /// A decoder with the configuration's sizes (input 4-D with a latent, 3-D for TAX-Pose).
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.decoder_in_dims();
        Self {
            emb_action: Dgcnn::new(d, &c.edge_channels, c.width, c.k, device),
            emb_anchor: Dgcnn::new(d, &c.edge_channels, c.width, c.k, device),
            tf_action: CrossTransformer::new(c.width, c.heads, c.ff, device),
            tf_anchor: CrossTransformer::new(c.width, c.heads, c.ff, device),
            head_action: Mlp::new(c.width, &c.head_hidden, 4, device),
            head_anchor: Mlp::new(c.width, &c.head_hidden, 4, device),
        }
    }

    /// `action_in`: `[B, N, D]` and `anchor_in`: `[B, M, D]` (centred coordinates, plus the
    /// distance feature for D = 4); `action`: `[B, N, 3]` and `anchor`: `[B, M, 3]` the raw
    /// coordinates in the common frame, used for the correspondences and flows.
    pub fn forward(
        &self,
        action_in: Tensor<3>,
        anchor_in: Tensor<3>,
        action: Tensor<3>,
        anchor: Tensor<3>,
    ) -> DecoderOutput {
        let [b, n, _] = action.dims();
        let m = anchor.dims()[1];
        let ea = self.emb_action.forward(action_in);
        let eb = self.emb_anchor.forward(anchor_in);
        let (ta, sa) = self.tf_action.forward(ea.clone(), eb.clone(), true);
        let (tb, sb) = self.tf_anchor.forward(eb.clone(), ea.clone(), true);
        let (sa, sb) = (
            sa.expect("weights requested"),
            sb.expect("weights requested"),
        );
        let ha = self.head_action.forward(ea + ta);
        let hb = self.head_anchor.forward(eb + tb);
        let corr_a = sa.matmul(anchor.clone()) - action.clone();
        let corr_b = sb.matmul(action) - anchor;
        let flow_action = corr_a + ha.clone().narrow(2, 0, 3);
        let flow_anchor = corr_b + hb.clone().narrow(2, 0, 3);
        let weights_action = softmax(sigmoid(ha.narrow(2, 3, 1).reshape([b, n])), 1);
        let weights_anchor = softmax(sigmoid(hb.narrow(2, 3, 1).reshape([b, m])), 1);
        DecoderOutput {
            flow_action,
            flow_anchor,
            weights_action,
            weights_anchor,
        }
    }
}
