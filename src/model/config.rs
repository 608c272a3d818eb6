//! Model configuration: sizes, the variant, and the two presets (`cpu_default`, `paper`).
//!
//! Saved as JSON next to the weights (`<weights>.json`), so a weights file is always read with
//! the configuration that made it.

use burn::config::Config;
use serde::{Deserialize, Serialize};

/// Which of the three compared methods the configuration builds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Variant {
    /// TAX-PoseD with the learned prior p(z|X) (ours).
    LearnedPrior,
    /// TAX-PoseD with a uniform prior over the points.
    UniformPrior,
    /// TAX-Pose: no latent, each object centred on its mean, 3-D decoder input.
    TaxPose,
}

impl Variant {
    /// Whether the decoder is conditioned on a latent z = (p_A, p_B).
    pub fn has_latent(self) -> bool {
        !matches!(self, Variant::TaxPose)
    }

    /// Lowercase name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Variant::LearnedPrior => "learned_prior",
            Variant::UniformPrior => "uniform_prior",
            Variant::TaxPose => "taxpose",
        }
    }
}

/// How the decoder and the prior weight their Procrustes pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PointWeights {
    /// `softmax(sigmoid(logit))` over the points (the reference code): at most a factor e
    /// between two points.
    SoftmaxSigmoid,
    /// `softplus(logit) + 1e-4`, normalised over the points: free to focus on a few points.
    Softplus,
}

/// Settings of the exactly SE(3) bi-equivariant network (Vector Neurons embeddings, frame
/// read-out, residual in the other object's frame). Present in `cpu-equi*` configurations;
/// the VN edge convolutions have `edge_channels` vector channels each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VectorNeuronsConfig {
    /// Coordinates are multiplied by this inside the network (10: decimetres).
    pub scale_per_m: f64,
    /// How Procrustes pairs are weighted.
    pub weights: PointWeights,
}

/// The form of the pose losses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PoseLossForm {
    /// Sums over points and xyz of squared metres (the reference code).
    SumSquaredM,
    /// Means over points of the distance (not squared), in decimetres (the equivariant
    /// yardstick's recipe): the gradient does not fade as the error shrinks.
    MeanDistanceDm,
}

/// The collision-aware correction after Procrustes: the placed observed mug cloud is pushed
/// out of the observed anchor cloud in small translation steps (observation only; see
/// [`crate::geometry::push_out`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PushOutConfig {
    /// Wanted clearance between the placed action points and the anchor points, metres.
    pub clearance_m: f64,
    /// Largest step, metres.
    pub max_step_m: f64,
    /// Iterations at most.
    pub iterations: usize,
}

impl PushOutConfig {
    /// 14 mm of clearance, steps of at most 2 mm, 60 iterations: the push the `cpu-equi`
    /// preset ships with. Chosen on validation scenes (seed 2000, 40–60 per rack count, not
    /// the table's seed 1000) among 3, 6, 10, 14 and 20 mm: the mean success of all K = 16
    /// samples went from 0.06 / 0.25 / 0.14 (1 / 2 / 3 racks) at the yardstick's 6 mm to
    /// 0.11 / 0.41 / 0.22. The observed clouds are a few mm apart and partial, so a placement
    /// clear of them by 6 mm can still be inside the rack.
    pub fn wide() -> Self {
        Self {
            clearance_m: 0.014,
            max_step_m: 0.002,
            iterations: 60,
        }
    }
}

impl Default for PushOutConfig {
    /// The yardstick's clearance and budget: 6 mm, steps of at most 2 mm, 20 iterations.
    fn default() -> Self {
        Self {
            clearance_m: 0.006,
            max_step_m: 0.002,
            iterations: 20,
        }
    }
}

/// The local refinement stage's crop: what a refiner network (the `cpu-refine` preset, a
/// TAX-Pose) sees and how it is trained. At inference the anchor points within `radius_m` of
/// the placed action cloud ([`crate::geometry::anchor_crop::crop_near`]) are the refiner's
/// anchor; in training the crop is taken around the demo placement moved by a random
/// perturbation of up to `max_offset_m` and `max_angle_deg` (about the mug's centroid), from
/// an anchor cloud of `dense_points` points, so the refiner learns to correct the errors of a
/// first stage from a denser local view.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineCrop {
    /// Anchor points closer than this to some placed action point are kept, metres.
    pub radius_m: f64,
    /// Training: largest translation of the perturbation, metres (uniform in the ball).
    pub max_offset_m: f64,
    /// Training: largest rotation angle of the perturbation, degrees (uniform in angle).
    pub max_angle_deg: f64,
    /// Training: points sampled on the racks before cropping, all racks together (the
    /// density of a generated episode's observed anchor, 2000 points).
    pub dense_points: usize,
    /// The placed action points (the first stage's placement; in training the perturbed demo
    /// mug) join the crop in the refiner's anchor, so that the refiner sees where the first
    /// stage put the mug: a bi-equivariant network ignores the relative pose of its two
    /// inputs, and otherwise learns it only through the crop's shape. `false` in
    /// configurations written before it.
    #[serde(default)]
    pub with_placed_action: bool,
}

impl Default for RefineCrop {
    /// 3 cm around the placed mug; perturbations of up to 4 cm and 20° (the first stage's
    /// 2-rack errors: a mean of 1.8 cm at the mug's centroid and 6.3°); 2000 rack points.
    fn default() -> Self {
        Self {
            radius_m: 0.03,
            max_offset_m: 0.04,
            max_angle_deg: 20.0,
            dense_points: 2000,
            with_placed_action: false,
        }
    }
}

/// The `cpu-equi` presets' inference anchor spacing, metres: the median FPS radius of a 2-rack
/// observed anchor at 192 points, the density the network trains at (`cargo bench --bench
/// anchor_spacing`: quartiles 0.0198 / 0.0206 / 0.0212 m on 100 scenes; 1 rack 0.0145, 3 racks
/// 0.0251). At this spacing 1 / 2 / 3-rack anchors get a median of 98 / 193 / 277 points.
pub const CPU_EQUI_ANCHOR_SPACING_M: f64 = 0.0206;

/// All sizes of the network. Point counts are per object; widths are feature channels.
#[derive(Config, Debug, PartialEq)]
pub struct ModelConfig {
    /// Preset name, e.g. `cpu-small` or `paper`.
    pub name: String,
    /// Which method.
    pub variant: Variant,
    /// N_A: action points the model sees (the observation is farthest-point downsampled to it).
    pub points_action: usize,
    /// N_B: anchor points the model sees.
    pub points_anchor: usize,
    /// Embedding width of the DGCNNs and transformers (paper: 512).
    pub width: usize,
    /// Output channels of the DGCNN edge convolutions (paper: 64, 64, 128, 256).
    pub edge_channels: Vec<usize>,
    /// Neighbours per point in the kNN graph, self included (paper: 20).
    pub k: usize,
    /// Attention heads (paper: 4).
    pub heads: usize,
    /// Transformer feed-forward width (paper: 1024).
    pub ff: usize,
    /// Hidden widths of the per-point flow/weight head (paper: 256, 128, 64).
    pub head_hidden: Vec<usize>,
    /// Hidden widths of the prior's per-point MLP (paper: 64, 64, 64, 128, 512).
    pub prior_hidden: Vec<usize>,
    /// Base width of the PointNet++ encoder q(z|Y); the paper's channel lists are scaled by
    /// `encoder_width / 64` (paper: 64).
    pub encoder_width: usize,
    /// PointNet++ SA1: fraction of points kept as centroids (paper 0.2).
    #[config(default = 0.2)]
    pub sa1_ratio: f64,
    /// PointNet++ SA1 ball radius, metres (paper 0.2).
    #[config(default = 0.2)]
    pub sa1_radius_m: f64,
    /// PointNet++ SA2: fraction of SA1 centroids kept (paper 0.25).
    #[config(default = 0.25)]
    pub sa2_ratio: f64,
    /// PointNet++ SA2 ball radius, metres (paper 0.4).
    #[config(default = 0.4)]
    pub sa2_radius_m: f64,
    /// Neighbours per ball (paper 64).
    #[config(default = 64)]
    pub ball_neighbours: usize,
    /// Gumbel-softmax temperature τ (paper 1).
    #[config(default = 1.0)]
    pub gumbel_tau: f64,
    /// Vector Neurons instead of DGCNN (exact SE(3) bi-equivariance); `None`: the paper's
    /// DGCNN on centred xyz. Optional, so configurations written before it load unchanged.
    pub vector_neurons: Option<VectorNeuronsConfig>,
    /// The pose-loss form; `None`: [`PoseLossForm::SumSquaredM`].
    pub pose_loss: Option<PoseLossForm>,
    /// The collision-aware push after Procrustes (inference); `None`: off.
    pub push_out: Option<PushOutConfig>,
    /// Whether the anchor's pairs `y_j + g_j → y_j` enter Procrustes and the losses (the
    /// paper's dual flow); `None`: yes. `Some(false)`: the action pairs only, as in the
    /// equivariant yardstick (most points of a multi-rack anchor correspond to no mug point).
    pub anchor_flow: Option<bool>,
    /// How inference picks p_A; `None`: [`LatentPick::Sample`] (the paper). An inference
    /// setting only: training is unchanged.
    pub action_latent: Option<LatentPick>,
    /// Inference: the observed anchor is farthest-point sampled down to this spacing, metres
    /// (between [`ModelConfig::anchor_points_range`]), instead of to exactly `points_anchor`
    /// points, so that the network sees the anchor at the density it was trained at whatever
    /// the number of racks. The value is the FPS radius at `points_anchor` points of an
    /// observed anchor with as many racks as the training scenes (measured by `cargo bench
    /// --bench anchor_spacing`). `None`: exactly `points_anchor` (the paper). Training is
    /// unchanged.
    pub anchor_spacing_m: Option<f64>,
    /// Inference with [`Self::anchor_spacing_m`]: the fewest anchor points taken, however few
    /// the spacing gives (between `k` and `4 · points_anchor`). `cpu-equi` sets `points_anchor`,
    /// so that an anchor smaller than the training scenes' (one rack) is seen denser than the
    /// spacing while a larger one (three racks) keeps the spacing's density. `None`:
    /// `max(k, points_anchor / 4)`. Training is unchanged.
    pub anchor_points_fewest: Option<usize>,
    /// Inference: the latents are drawn from p(z|X)^(1/τ), renormalised (the logits divided
    /// by τ before the Gumbel argmax), where τ is this value (in (0, 100]). τ > 1 flattens the
    /// prior, so that a rack it gives little mass still gets samples. `None`: τ = 1, the learned
    /// prior as it is (the paper). The reported and logged p(z|X) is always the learned one.
    /// Training is unchanged.
    pub prior_temperature: Option<f64>,
    /// Inference: how the K draws of p_B are made from p(z_B|X); `None`:
    /// [`LatentDraws::Independent`] (the paper). Training is unchanged.
    pub anchor_draws: Option<LatentDraws>,
    /// A refiner network ([`RefineCrop`]): trained on local crops around perturbed demo
    /// placements and applied to a first stage's placements. `None`: a first-stage network.
    pub refine_crop: Option<RefineCrop>,
    /// Inference: the weights (`.bpk`, its `.json` beside it) of a refinement network (a
    /// [`RefineCrop`] configuration) applied to every placement after the push, as a path
    /// relative to this configuration's directory (e.g. `refiner.bpk`). `None`: no
    /// refinement. Training is unchanged.
    pub refiner: Option<String>,
}

/// How inference picks a latent point from p(z|X).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LatentPick {
    /// A hard Gumbel sample per draw (the paper).
    Sample,
    /// The arg-max of p(z|X), the same for every draw. For p_A with `cpu-equi` (session 10,
    /// `eval --with-action-mode`, 50 test scenes per rack count, K = 16): mean success over
    /// the K samples 0.664 / 0.830 / 0.691 on 1 / 2 / 3 racks, against 0.623 / 0.782 / 0.655
    /// with p_A sampled; chosen first on validation scenes (seed 2000).
    Mode,
}

/// How inference makes its K draws of a latent point from p(z|X).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LatentDraws {
    /// K independent draws (hard Gumbel samples; the paper).
    Independent,
    /// Systematic sampling over the cloud's parts ([`crate::model::systematic`]; on a
    /// multi-rack anchor the parts are the racks, found from the cloud by
    /// [`crate::geometry::cloud_parts::parts`]): each draw, the first included, is still
    /// distributed as p(z|X), but a part holding mass m gets ⌊mK⌋ or ⌈mK⌉ of the K draws, where
    /// independent draws miss it with probability (1 − m)^K. The positions spread within a
    /// part too, so the K draws hit more distinct points than independent ones.
    Systematic,
    /// The number of draws per part made as [`Self::Systematic`] makes it, each draw
    /// independent within its part ([`crate::model::systematic::per_part_draws`]): the same
    /// guarantee per part, and a part's likeliest points repeated as independent draws repeat
    /// them (fewer distinct points to decode and judge).
    PerPart,
}

impl ModelConfig {
    /// The fewest and most anchor points inference takes with [`Self::anchor_spacing_m`]:
    /// [`Self::anchor_points_fewest`] (default `max(k, points_anchor / 4)`) and
    /// `4 · points_anchor`.
    pub fn anchor_points_range(&self) -> (usize, usize) {
        let most = 4 * self.points_anchor;
        let fewest = self
            .anchor_points_fewest
            .unwrap_or(self.k.max(self.points_anchor / 4));
        (fewest, most)
    }

    /// The paper's architecture at CPU sizes (`cpu-small`, shipped until session 4, now in
    /// `assets/cpu-small/`), chosen by measurement
    /// on this project's 2-core machine: 160 points per object, width 96, k 12, edge
    /// convolutions 32/32/64/96, ff 192, 4 heads, encoder width 16 with 16 ball neighbours. The
    /// DGCNN edge tensors `[B, N, k, C]` dominate the cost, so points, k and edge channels were
    /// cut. Measured with `taxposed train` (batch 8, data included, 30-step runs on an idle
    /// machine): 2.2 steps/s in stage 1 and 1.15 in stage 2 (the prior adds two DGCNNs and two
    /// transformers), against 1.45 / 0.77 at 192 points and width 128. One thread per run loses
    /// little (2.0 / 1.09 steps/s with two runs side by side), so the model and a baseline
    /// train at once. Over the shipped 100-minute run (one thread, other work beside it) stage 1
    /// averaged 1.75 and stage 2 0.78 steps/s.
    pub fn cpu_default() -> Self {
        Self {
            name: "cpu-small".into(),
            variant: Variant::LearnedPrior,
            points_action: 160,
            points_anchor: 160,
            width: 96,
            edge_channels: vec![32, 32, 64, 96],
            k: 12,
            heads: 4,
            ff: 192,
            head_hidden: vec![128, 64, 32],
            prior_hidden: vec![64, 64, 128, 256],
            encoder_width: 16,
            sa1_ratio: 0.2,
            sa1_radius_m: 0.2,
            sa2_ratio: 0.25,
            sa2_radius_m: 0.4,
            ball_neighbours: 16,
            gumbel_tau: 1.0,
            vector_neurons: None,
            pose_loss: None,
            push_out: None,
            anchor_flow: None,
            action_latent: None,
            anchor_spacing_m: None,
            anchor_points_fewest: None,
            prior_temperature: None,
            anchor_draws: None,
            refine_crop: None,
            refiner: None,
        }
    }

    /// The exactly SE(3) bi-equivariant network (`cpu-equi`): Vector Neurons embeddings with
    /// C = 32 channels (the yardstick's), 128 action and 192 anchor points (two racks share the
    /// anchor budget), width 128, k 16, softplus weights, the mean-distance loss in decimetres,
    /// action-only Procrustes and losses (`anchor_flow: false`) and the collision-aware push at
    /// 14 mm ([`PushOutConfig::wide`]). At inference the anchor is sampled by spacing,
    /// [`CPU_EQUI_ANCHOR_SPACING_M`], with at least 192 points (`anchor_points_fewest`: a
    /// 1-rack anchor at the 2-rack point count; validation scenes, seed 2000, 60 per rack
    /// count, mean success over K = 16: 0.945 → 0.986 on 1 rack, 0.976 → 0.980 on 2, 3 racks
    /// unchanged at 0.952, session 16), p_A is taken at its mode ([`LatentPick::Mode`]; p_B,
    /// the rack, is still sampled), and the K draws of p_B are shared out over the anchor's
    /// parts systematically, independent within a part ([`LatentDraws::PerPart`]; validation
    /// scenes, seed 2000, 200 3-rack scenes: coverage 0.960 → 0.965, within noise, each draw's
    /// distribution unchanged, session 18).
    /// (The first shipped run used the dual flow:
    /// `assets/cpu-equi-dual/taxposed.json`.)
    pub fn cpu_equi() -> Self {
        let points_anchor = 192;
        Self {
            name: "cpu-equi".into(),
            points_action: 128,
            points_anchor,
            width: 128,
            edge_channels: vec![32, 32, 32],
            k: 16,
            ff: 256,
            head_hidden: vec![64],
            prior_hidden: vec![64, 64],
            vector_neurons: Some(VectorNeuronsConfig {
                scale_per_m: 10.0,
                weights: PointWeights::Softplus,
            }),
            pose_loss: Some(PoseLossForm::MeanDistanceDm),
            push_out: Some(PushOutConfig::wide()),
            anchor_flow: Some(false),
            anchor_spacing_m: Some(CPU_EQUI_ANCHOR_SPACING_M),
            anchor_points_fewest: Some(points_anchor),
            prior_temperature: None,
            anchor_draws: Some(LatentDraws::PerPart),
            action_latent: Some(LatentPick::Mode),
            ..Self::cpu_default()
        }
    }

    /// The local refinement network (`cpu-refine`): the `cpu-equi` TAX-Pose (no latent: the
    /// crop around a placement holds one peg) with 128 action and 192 anchor points, the
    /// anchor being the crop of [`RefineCrop::default`] farthest-point sampled to exactly 192
    /// points, and the same push after it.
    pub fn cpu_refine() -> Self {
        Self {
            name: "cpu-refine".into(),
            variant: Variant::TaxPose,
            anchor_spacing_m: None,
            action_latent: None,
            refine_crop: Some(RefineCrop::default()),
            ..Self::cpu_equi()
        }
    }

    /// [`ModelConfig::cpu_refine`] with the placed mug in the refiner's anchor
    /// ([`RefineCrop::with_placed_action`]; `cpu-refine-placed`).
    pub fn cpu_refine_placed() -> Self {
        let mut c = Self::cpu_refine();
        c.name = "cpu-refine-placed".into();
        c.refine_crop = Some(RefineCrop {
            with_placed_action: true,
            ..RefineCrop::default()
        });
        c
    }

    /// The paper's sizes: 1024 points per object, width 512, k 20, ff 1024, 4 heads.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            variant: Variant::LearnedPrior,
            points_action: 1024,
            points_anchor: 1024,
            width: 512,
            edge_channels: vec![64, 64, 128, 256],
            k: 20,
            heads: 4,
            ff: 1024,
            head_hidden: vec![256, 128, 64],
            prior_hidden: vec![64, 64, 64, 128, 512],
            encoder_width: 64,
            sa1_ratio: 0.2,
            sa1_radius_m: 0.2,
            sa2_ratio: 0.25,
            sa2_radius_m: 0.4,
            ball_neighbours: 64,
            gumbel_tau: 1.0,
            vector_neurons: None,
            pose_loss: None,
            push_out: None,
            anchor_flow: None,
            action_latent: None,
            anchor_spacing_m: None,
            anchor_points_fewest: None,
            prior_temperature: None,
            anchor_draws: None,
            refine_crop: None,
            refiner: None,
        }
    }

    /// A very small configuration for fast tests (32 points per object, width 32).
    pub fn tiny() -> Self {
        Self {
            name: "tiny".into(),
            variant: Variant::LearnedPrior,
            points_action: 32,
            points_anchor: 40,
            width: 32,
            edge_channels: vec![16, 16, 32],
            k: 8,
            heads: 4,
            ff: 64,
            head_hidden: vec![32, 16],
            prior_hidden: vec![32, 32],
            encoder_width: 16,
            sa1_ratio: 0.25,
            sa1_radius_m: 0.2,
            sa2_ratio: 0.5,
            sa2_radius_m: 0.4,
            ball_neighbours: 8,
            gumbel_tau: 1.0,
            vector_neurons: None,
            pose_loss: None,
            push_out: None,
            anchor_flow: None,
            action_latent: None,
            anchor_spacing_m: None,
            anchor_points_fewest: None,
            prior_temperature: None,
            anchor_draws: None,
            refine_crop: None,
            refiner: None,
        }
    }

    /// [`ModelConfig::tiny`] with Vector Neurons (C = 8), for fast tests of the equivariant
    /// network.
    pub fn tiny_equi() -> Self {
        let mut c = Self::tiny();
        c.name = "tiny-equi".into();
        c.vector_neurons = Some(VectorNeuronsConfig {
            scale_per_m: 10.0,
            weights: PointWeights::Softplus,
        });
        c.pose_loss = Some(PoseLossForm::MeanDistanceDm);
        c.push_out = Some(PushOutConfig::default());
        c
    }

    /// Whether the anchor pairs enter Procrustes and the losses (the dual flow).
    pub fn dual_flow(&self) -> bool {
        self.anchor_flow.unwrap_or(true)
    }

    /// Whether weights trained with `other` load into this configuration and mean the same
    /// network: every field but the name and the recipe-only ones (`pose_loss`, `push_out`,
    /// `anchor_flow`, `action_latent`, `anchor_spacing_m`, `anchor_points_fewest`,
    /// `prior_temperature`, `anchor_draws`, `refiner`), which change the loss, the Procrustes
    /// pairs or the inference pre- and post-processing and no tensor's shape or role. Used by
    /// `train --init` to fine-tune with another recipe.
    pub fn same_network_as(&self, other: &ModelConfig) -> bool {
        let mut recipe_free = other.clone();
        recipe_free.name.clone_from(&self.name);
        recipe_free.pose_loss = self.pose_loss;
        recipe_free.push_out = self.push_out;
        recipe_free.anchor_flow = self.anchor_flow;
        recipe_free.action_latent = self.action_latent;
        recipe_free.anchor_spacing_m = self.anchor_spacing_m;
        recipe_free.anchor_points_fewest = self.anchor_points_fewest;
        recipe_free.prior_temperature = self.prior_temperature;
        recipe_free.anchor_draws = self.anchor_draws;
        recipe_free.refiner.clone_from(&self.refiner);
        &recipe_free == self
    }

    /// The pose-loss form in effect.
    pub fn pose_loss_form(&self) -> PoseLossForm {
        self.pose_loss.unwrap_or(PoseLossForm::SumSquaredM)
    }

    /// The same configuration with another variant.
    pub fn with_variant_set(mut self, variant: Variant) -> Self {
        self.variant = variant;
        self
    }

    /// Decoder input channels: 4 (xyz + distance feature) with a latent, 3 for TAX-Pose.
    pub fn decoder_in_dims(&self) -> usize {
        if self.variant.has_latent() {
            4
        } else {
            3
        }
    }

    /// Checks that the sizes make a network; the first problem as a sentence.
    pub fn validate(&self) -> Result<(), String> {
        let vn_ok = self
            .vector_neurons
            .as_ref()
            .is_none_or(|v| v.scale_per_m.is_finite() && v.scale_per_m > 0.0);
        let push_ok = self.push_out.is_none_or(|p| {
            p.clearance_m.is_finite()
                && p.clearance_m > 0.0
                && p.clearance_m <= 0.05
                && p.max_step_m > 0.0
                && p.max_step_m <= 0.05
                && p.iterations <= 1000
        });
        let crop_ok = self.refine_crop.is_none_or(|c| {
            c.radius_m.is_finite()
                && c.radius_m > 0.0
                && c.max_offset_m.is_finite()
                && c.max_offset_m >= 0.0
                && c.max_angle_deg.is_finite()
                && (0.0..=180.0).contains(&c.max_angle_deg)
                && c.dense_points >= 1
        });
        let fewest_ok = self
            .anchor_points_fewest
            .is_none_or(|n| n >= self.k && n <= self.anchor_points_range().1);
        let temperature_ok = self
            .prior_temperature
            .is_none_or(|t| t.is_finite() && t > 0.0 && t <= 100.0);
        let checks: [(bool, &str); 14] = [
            (
                temperature_ok,
                "prior_temperature must be a number in (0, 100]",
            ),
            (self.points_action >= 2, "points_action must be at least 2"),
            (self.points_anchor >= 2, "points_anchor must be at least 2"),
            (self.width > 0, "width must be positive"),
            (
                self.heads > 0 && self.width.is_multiple_of(self.heads),
                "width must be a multiple of heads",
            ),
            (
                !self.edge_channels.is_empty(),
                "edge_channels must not be empty",
            ),
            (
                self.k >= 1 && self.k <= self.points_action.min(self.points_anchor),
                "k must be between 1 and the smaller point count",
            ),
            (self.ff > 0, "ff must be positive"),
            (self.encoder_width >= 4, "encoder_width must be at least 4"),
            (self.gumbel_tau > 0.0, "gumbel_tau must be positive"),
            (vn_ok, "vector_neurons needs a positive finite scale"),
            (
                push_ok,
                "push_out needs 0 < clearance ≤ 5 cm, 0 < max step ≤ 5 cm, ≤ 1000 iterations",
            ),
            (
                crop_ok,
                "refine_crop needs a positive radius, a finite offset ≥ 0, an angle in [0°, 180°] and dense_points ≥ 1",
            ),
            (
                fewest_ok,
                "anchor_points_fewest must be between k and 4 · points_anchor",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, why)) => Err(format!("model config `{}`: {why}", self.name)),
            None => Ok(()),
        }
    }
}
