//! The whole TAX-PoseD network for one configuration: encoder q(z|Y) and learned prior p(z|X)
//! where the variant has them, and the decoder with its Procrustes head.

use super::config::{ModelConfig, Variant};
use super::decoder::{Decoder, DecoderOutput, ObjectInput};
use super::distance::distance_feature;
use super::encoder::Encoder;
use super::gumbel::{select_point, GumbelDraw};
use super::prior::Prior;
use super::procrustes::{action_flow_procrustes, dual_flow_procrustes, RigidBatch};
use burn::prelude::*;

/// TAX-PoseD (or, by variant, TAX-PoseD with a uniform prior, or TAX-Pose).
#[derive(Module, Debug)]
pub struct TaxPoseD {
    /// q(z|Y); absent for TAX-Pose.
    pub encoder: Option<Encoder>,
    /// p(z|X); present only for the learned-prior variant.
    pub prior: Option<Prior>,
    /// p(T | X, z).
    pub decoder: Decoder,
    /// Which variant this network is.
    #[module(skip)]
    pub variant: Variant,
    /// Whether Procrustes fits the anchor pairs too (the dual flow).
    #[module(skip)]
    pub dual_flow: bool,
}

/// What one decoder pass gives, per batch row.
#[derive(Clone, Debug)]
pub struct Decoded {
    /// Flows and weights.
    pub output: DecoderOutput,
    /// The fitted cross-pose (input frame).
    pub transform: RigidBatch,
    /// `[B, 1, 3]` p_A (the action mean for TAX-Pose).
    pub latent_action: Tensor<3>,
    /// `[B, 1, 3]` p_B (the anchor mean for TAX-Pose).
    pub latent_anchor: Tensor<3>,
    /// `[B, N, 1]` ‖x_i − p_A‖ (None for TAX-Pose).
    pub distance_action: Option<Tensor<3>>,
    /// `[B, M, 1]` ‖y_j − p_B‖ (None for TAX-Pose).
    pub distance_anchor: Option<Tensor<3>>,
}

impl TaxPoseD {
    /// A randomly initialised network for `config` on `device`.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let v = config.variant;
        Self {
            encoder: v.has_latent().then(|| Encoder::new(config, device)),
            prior: matches!(v, Variant::LearnedPrior).then(|| Prior::new(config, device)),
            decoder: Decoder::new(config, device),
            variant: v,
            dual_flow: config.dual_flow(),
        }
    }

    /// Logits of p(z|X): the learned prior's, zeros (uniform) for the uniform prior, `None`
    /// for TAX-Pose. `action` `[B, N, 3]`, `anchor` `[B, M, 3]` → (`[B, N]`, `[B, M]`).
    pub fn prior_logits(
        &self,
        action: Tensor<3>,
        anchor: Tensor<3>,
    ) -> Option<(Tensor<2>, Tensor<2>)> {
        let [b, n, _] = action.dims();
        let m = anchor.dims()[1];
        match (&self.prior, self.variant) {
            (Some(p), _) => Some(p.forward(action, anchor)),
            (None, Variant::UniformPrior) | (None, Variant::LearnedPrior) => {
                let dev = action.device();
                Some((Tensor::zeros([b, n], &dev), Tensor::zeros([b, m], &dev)))
            }
            (None, Variant::TaxPose) => None,
        }
    }

    /// Logits of q(z|Y) over the demo clouds (`None` for TAX-Pose).
    pub fn posterior_logits(
        &self,
        demo_action: Tensor<3>,
        demo_anchor: Tensor<3>,
    ) -> Option<(Tensor<2>, Tensor<2>)> {
        self.encoder
            .as_ref()
            .map(|e| e.forward(demo_action, demo_anchor))
    }

    /// Decode cross-poses for `action` `[B, N, 3]` and `anchor` `[B, M, 3]` (common frame),
    /// conditioned on the latent draws (required with a latent, ignored for TAX-Pose).
    pub fn decode(
        &self,
        action: Tensor<3>,
        anchor: Tensor<3>,
        latent: Option<(&GumbelDraw, &GumbelDraw)>,
    ) -> Decoded {
        self.decode_rows(action, anchor, latent, [false, false])
    }

    /// [`TaxPoseD::decode`], told which objects have the same input in every row
    /// (`[action, anchor]`: the same points and the same latent point, as in a latent sweep):
    /// their embeddings run once and are repeated. The same values as `decode`.
    pub fn decode_rows(
        &self,
        action: Tensor<3>,
        anchor: Tensor<3>,
        latent: Option<(&GumbelDraw, &GumbelDraw)>,
        rows_identical: [bool; 2],
    ) -> Decoded {
        assert!(
            latent.is_some() || !self.variant.has_latent(),
            "TaxPoseD::decode: the {} variant needs latent draws",
            self.variant.as_str()
        );
        let (pa, pb, da, db) = match (latent, self.variant.has_latent()) {
            (Some((za, zb)), true) => {
                let pa = select_point(za.selection.clone(), action.clone());
                let pb = select_point(zb.selection.clone(), anchor.clone());
                let da = distance_feature(action.clone(), pa.clone());
                let db = distance_feature(anchor.clone(), pb.clone());
                (pa, pb, Some(da), Some(db))
            }
            _ => (
                action.clone().mean_dim(1),
                anchor.clone().mean_dim(1),
                None,
                None,
            ),
        };
        let action_in = ObjectInput {
            centred: action.clone() - pa.clone(),
            distance: da.clone(),
            points: action.clone(),
            rows_identical: rows_identical[0],
        };
        let anchor_in = ObjectInput {
            centred: anchor.clone() - pb.clone(),
            distance: db.clone(),
            points: anchor.clone(),
            rows_identical: rows_identical[1],
        };
        let output = self.decoder.forward(&action_in, &anchor_in);
        let transform = if self.dual_flow {
            dual_flow_procrustes(
                action,
                output.flow_action.clone(),
                output.weights_action.clone(),
                anchor,
                output.flow_anchor.clone(),
                output.weights_anchor.clone(),
            )
        } else {
            action_flow_procrustes(
                action,
                output.flow_action.clone(),
                output.weights_action.clone(),
            )
        };
        Decoded {
            output,
            transform,
            latent_action: pa,
            latent_anchor: pb,
            distance_action: da,
            distance_anchor: db,
        }
    }
}
