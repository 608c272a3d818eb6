//! Why a model trained on upright mugs is trained on the same thing as one trained on mugs in
//! any pose: a sim training example's mug cloud is sampled and occluded in the demo pose and
//! only then moved by the observation's rigid motion T0 (`sim::training::training_sample`), so
//! the mug pose of `--mug-pose` enters an example only through T0. With an exactly
//! bi-equivariant network and a loss of distances, the loss of a training step and the gradient
//! of every parameter must then not depend on T0, nor on the racks' motion T1: moving X_A by a
//! random rigid g_A and X_B by g_B (the ground truth becoming g_B · T · g_A⁻¹) changes neither,
//! up to f32 rounding. The control: the paper's DGCNN network, whose gradients do change.

mod model_support;

use burn::module::{ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use model_support::random_rigid;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use taxposed::episode::Observation;
use taxposed::infer::Predictor;
use taxposed::model::training::{
    compute_loss, load_config, load_network, Batch, LossWeights, OptimSettings, Stage, Trainer,
    TrainingExample,
};
use taxposed::model::{ModelConfig, TaxPoseD, Variant};
use taxposed::sim::training::{training_sample, MugPose, SampleOptions};

/// Two augmented 2-rack sim examples at `config`'s point budgets.
fn examples(config: &ModelConfig, seed: u64) -> Vec<TrainingExample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let opts = SampleOptions {
        racks: 2,
        points_action: config.points_action,
        points_anchor: config.points_anchor,
        augment: true,
        mug_pose: MugPose::Arbitrary,
        ..SampleOptions::default()
    };
    (0..2)
        .map(|_| {
            let s = training_sample(&mut rng, &opts);
            TrainingExample {
                demo: s.demo,
                observation: s.observation,
                placed_from_observed: s.placed_from_observed,
            }
        })
        .collect()
}

/// The example with X_A moved by `g_a` and X_B by `g_b` (Y unchanged).
fn moved(e: &TrainingExample, g_a: &Isometry3<f64>, g_b: &Isometry3<f64>) -> TrainingExample {
    TrainingExample {
        demo: e.demo.clone(),
        observation: Observation {
            action: e.observation.action.transformed(g_a),
            anchor: e.observation.anchor.transformed(g_b),
        },
        placed_from_observed: g_b * e.placed_from_observed * g_a.inverse(),
    }
}

/// Every parameter's gradient, flattened, in the model's visiting order.
struct Collect<'a> {
    grads: &'a GradientsParams,
    out: Vec<Vec<f32>>,
}

impl ModuleVisitor for Collect<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.out.push(g.into_data().iter::<f32>().collect());
        }
    }
}

/// The stage-2 loss (all terms, latents from q(z|Y) with Gumbel noise of seed 11) and every
/// parameter's gradient.
fn loss_and_gradients(
    model: &TaxPoseD,
    config: &ModelConfig,
    examples: &[TrainingExample],
) -> (f64, Vec<Vec<f32>>) {
    let device = Device::flex().autodiff();
    let batch = Batch::new(examples, config, &device).expect("batch");
    let weights = LossWeights::for_stage(Variant::LearnedPrior, Stage::Prior);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let terms = compute_loss(model, config, &batch, &weights, &mut rng);
    let grads = GradientsParams::from_grads(terms.total.backward(), model);
    let mut collect = Collect {
        grads: &grads,
        out: Vec::new(),
    };
    model.visit(&mut collect);
    (terms.values.total, collect.out)
}

/// The largest gradient difference of any parameter tensor, relative to that tensor's largest
/// gradient, over the tensors whose gradient is not negligible.
fn worst_relative_gap(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    assert_eq!(a.len(), b.len());
    let overall = a.iter().flatten().fold(0.0f32, |m, g| m.max(g.abs()));
    a.iter()
        .zip(b)
        .filter_map(|(ga, gb)| {
            let scale = ga.iter().fold(0.0f32, |m, g| m.max(g.abs()));
            (scale > 1e-3 * overall).then(|| {
                let gap = ga
                    .iter()
                    .zip(gb)
                    .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
                gap / scale
            })
        })
        .fold(0.0, f32::max)
}

#[test]
fn a_training_step_of_the_shipped_network_does_not_depend_on_the_observed_poses() {
    let weights = Predictor::default_weights();
    let config = load_config(&weights).expect("shipped config");
    assert!(config.vector_neurons.is_some(), "{}", config.name);
    let model = load_network(&config, &weights, &Device::flex().autodiff()).expect("weights");
    let base = examples(&config, 3);
    let (loss, grads) = loss_and_gradients(&model, &config, &base);
    assert!(loss.is_finite() && loss > 0.0, "{loss}");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..2 {
        let posed: Vec<TrainingExample> = base
            .iter()
            .map(|e| moved(e, &random_rigid(&mut rng), &random_rigid(&mut rng)))
            .collect();
        let (loss_posed, grads_posed) = loss_and_gradients(&model, &config, &posed);
        let loss_gap = (loss - loss_posed).abs() / loss;
        let grad_gap = worst_relative_gap(&grads, &grads_posed);
        eprintln!("loss {loss:.6} → {loss_posed:.6} (relative {loss_gap:.1e}); worst gradient gap {grad_gap:.1e}");
        assert!(loss_gap < 1e-5, "loss {loss} → {loss_posed}");
        assert!(grad_gap < 5e-3, "gradient gap {grad_gap}");
    }
}

#[test]
fn a_training_step_of_the_dgcnn_network_does_depend_on_the_observed_poses() {
    // The control: the same check fails for the paper's network on centred xyz.
    let config = ModelConfig::tiny();
    let model = Trainer::new(config.clone(), 7, OptimSettings::default())
        .expect("tiny config")
        .model;
    let base = examples(&config, 3);
    let (loss, grads) = loss_and_gradients(&model, &config, &base);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let posed: Vec<TrainingExample> = base
        .iter()
        .map(|e| moved(e, &random_rigid(&mut rng), &random_rigid(&mut rng)))
        .collect();
    let (loss_posed, grads_posed) = loss_and_gradients(&model, &config, &posed);
    let grad_gap = worst_relative_gap(&grads, &grads_posed);
    eprintln!("dgcnn: loss {loss:.6} → {loss_posed:.6}; worst gradient gap {grad_gap:.1e}");
    assert!(grad_gap > 0.1, "gradient gap {grad_gap}");
}
