//! The TAX-Pose decoder conditioned on z: a DGCNN per object on the (centred, distance-feature)
//! input, a cross-object transformer per direction added to the DGCNN features, soft
//! correspondence from the last cross-attention, and a per-point head giving a residual flow
//! and a weight logit.
//!
//! With [`ModelConfig::vector_neurons`] the DGCNNs are Vector Neurons embeddings instead
//! ([`VnEmbedding`]): the features the transformers see are rotation invariant, the
//! correspondences are attention-weighted averages of the other object's raw points, and the
//! residual is three invariant coefficients times the other object's frame vectors. The
//! decoder is then exactly SE(3) bi-equivariant: move the action by T_A and the anchor by T_B,
//! and every flow target moves with the object it lies on.

use super::config::{ModelConfig, PointWeights};
use super::dgcnn::Dgcnn;
use super::layers::Mlp;
use super::matmul::matmul;
use super::transformer::CrossTransformer;
use super::vn_embedding::VnEmbedding;
use burn::prelude::*;
use burn::tensor::activation::{sigmoid, softmax, softplus};

/// Input of one object to the decoder.
#[derive(Clone, Debug)]
pub struct ObjectInput {
    /// `[B, N, 3]` the object's points minus its centre (the sampled latent point, or the mean
    /// for TAX-Pose), metres.
    pub centred: Tensor<3>,
    /// `[B, N, 1]` the distance feature ‖x − p‖ (None for TAX-Pose).
    pub distance: Option<Tensor<3>>,
    /// `[B, N, 3]` the raw points in the common frame, for correspondences and flows.
    pub points: Tensor<3>,
    /// Every row of `centred` and `distance` is the same (e.g. a latent sweep with this
    /// object's latent fixed): the embedding runs on row 0 and is repeated, for the same
    /// values at 1/B of the cost.
    pub rows_identical: bool,
}

/// One object's embedding: features `[B, N, W]`, and for VN its frame `[B, 3, 3]` (scaled
/// units).
fn embed(
    dgcnn: &Option<Dgcnn>,
    vn: &Option<VnEmbedding>,
    scale: f64,
    input: &ObjectInput,
) -> (Tensor<3>, Option<Tensor<3>>) {
    let b = input.centred.dims()[0];
    if input.rows_identical && b > 1 {
        let first = ObjectInput {
            centred: input.centred.clone().narrow(0, 0, 1),
            distance: input.distance.clone().map(|d| d.narrow(0, 0, 1)),
            points: input.points.clone().narrow(0, 0, 1),
            rows_identical: false,
        };
        let (e, frame) = embed(dgcnn, vn, scale, &first);
        return (e.repeat_dim(0, b), frame.map(|f| f.repeat_dim(0, b)));
    }
    match (dgcnn, vn) {
        (_, Some(v)) => {
            let f = v.forward(
                input.centred.clone().mul_scalar(scale),
                input.distance.clone().map(|d| d.mul_scalar(scale)),
            );
            (f.invariant, Some(f.frame))
        }
        (Some(d), None) => {
            let x = match &input.distance {
                Some(dist) => Tensor::cat(vec![input.centred.clone(), dist.clone()], 2),
                None => input.centred.clone(),
            };
            (d.forward(x), None)
        }
        (None, None) => unreachable!("a decoder has a DGCNN or a VN embedding per object"),
    }
}

/// `[B, N, 3]` residual: `coefficients` `[B, N, 3]` times the frame vectors (columns of
/// `frame` `[B, 3, 3]`, scaled units) divided by `scale`, metres; or the coefficients as a
/// free vector (metres) without a frame.
pub(crate) fn residual(coefficients: Tensor<3>, frame: Option<Tensor<3>>, scale: f64) -> Tensor<3> {
    match frame {
        Some(f) => matmul(coefficients, f.swap_dims(1, 2)).div_scalar(scale),
        None => coefficients,
    }
}

/// Procrustes weights over the points from per-point logits `[B, N]`.
fn point_weights(logits: Tensor<2>, how: PointWeights) -> Tensor<2> {
    match how {
        PointWeights::SoftmaxSigmoid => softmax(sigmoid(logits), 1),
        PointWeights::Softplus => {
            let w = softplus(logits, 1.0).add_scalar(1e-4);
            let sum = w.clone().sum_dim(1);
            w / sum
        }
    }
}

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
    emb_action: Option<Dgcnn>,
    emb_anchor: Option<Dgcnn>,
    vn_action: Option<VnEmbedding>,
    vn_anchor: Option<VnEmbedding>,
    tf_action: CrossTransformer,
    tf_anchor: CrossTransformer,
    head_action: Mlp,
    head_anchor: Mlp,
    #[module(skip)]
    scale: f64,
    #[module(skip)]
    weighting: PointWeights,
}

impl Decoder {
    /// A decoder with the configuration's sizes (input 4-D with a latent, 3-D for TAX-Pose).
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.decoder_in_dims();
        let vn = c.vector_neurons.as_ref();
        let dgcnn = || {
            vn.is_none()
                .then(|| Dgcnn::new(d, &c.edge_channels, c.width, c.k, device))
        };
        let extra = usize::from(c.variant.has_latent());
        let vne = || vn.map(|_| VnEmbedding::new(&c.edge_channels, c.k, c.width, extra, device));
        Self {
            emb_action: dgcnn(),
            emb_anchor: dgcnn(),
            vn_action: vne(),
            vn_anchor: vne(),
            tf_action: CrossTransformer::new(c.width, c.heads, c.ff, device),
            tf_anchor: CrossTransformer::new(c.width, c.heads, c.ff, device),
            head_action: Mlp::new(c.width, &c.head_hidden, 4, device),
            head_anchor: Mlp::new(c.width, &c.head_hidden, 4, device),
            scale: vn.map_or(1.0, |v| v.scale_per_m),
            weighting: vn.map_or(PointWeights::SoftmaxSigmoid, |v| v.weights),
        }
    }

    /// The decoder's outputs for the two objects (see [`ObjectInput`]).
    pub fn forward(&self, action: &ObjectInput, anchor: &ObjectInput) -> DecoderOutput {
        let [b, n, _] = action.points.dims();
        let m = anchor.points.dims()[1];
        let (ea, frame_a) = embed(&self.emb_action, &self.vn_action, self.scale, action);
        let (eb, frame_b) = embed(&self.emb_anchor, &self.vn_anchor, self.scale, anchor);
        let (ta, sa) = self.tf_action.forward(ea.clone(), eb.clone(), true);
        let (tb, sb) = self.tf_anchor.forward(eb.clone(), ea.clone(), true);
        let (sa, sb) = (
            sa.expect("weights requested"),
            sb.expect("weights requested"),
        );
        let ha = self.head_action.forward(ea + ta);
        let hb = self.head_anchor.forward(eb + tb);
        let corr_a = matmul(sa, anchor.points.clone()) - action.points.clone();
        let corr_b = matmul(sb, action.points.clone()) - anchor.points.clone();
        // The action's residual lies on the anchor, so it turns with the anchor's frame, and
        // the other way round.
        let flow_action = corr_a + residual(ha.clone().narrow(2, 0, 3), frame_b, self.scale);
        let flow_anchor = corr_b + residual(hb.clone().narrow(2, 0, 3), frame_a, self.scale);
        let weights_action = point_weights(ha.narrow(2, 3, 1).reshape([b, n]), self.weighting);
        let weights_anchor = point_weights(hb.narrow(2, 3, 1).reshape([b, m]), self.weighting);
        DecoderOutput {
            flow_action,
            flow_anchor,
            weights_action,
            weights_anchor,
        }
    }
}
