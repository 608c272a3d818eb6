//! Losses, the training step, checkpoints and weights files.

mod model_support;

use burn::module::{ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::prelude::*;
use model_support::{known_pose, observation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use taxposed::infer::Predictor;
use taxposed::model::layers::{float_tensor, to_host};
use taxposed::model::losses::{jsd_probs, kl_to_uniform};
use taxposed::model::training::{
    compute_loss, Batch, LossWeights, OptimSettings, Stage, Trainer, TrainingExample,
};
use taxposed::model::{ModelConfig, ModelError, Variant};

fn example(seed: u64) -> TrainingExample {
    TrainingExample::from_observation(observation(seed, 32, 40), known_pose())
}

#[test]
fn jsd_is_zero_for_equal_distributions_and_positive_otherwise() {
    let dev = Device::flex();
    let p = float_tensor(
        vec![0.1, 0.2, 0.3, 0.4, 0.25, 0.25, 0.25, 0.25],
        [2, 4],
        &dev,
    );
    let q = float_tensor(vec![0.4, 0.3, 0.2, 0.1, 0.0, 0.0, 0.5, 0.5], [2, 4], &dev);
    let same = to_host(jsd_probs(p.clone(), p.clone()));
    assert!(same.iter().all(|v| v.abs() < 1e-6), "{same:?}");
    let diff = to_host(jsd_probs(q.clone(), p.clone()));
    assert!(diff.iter().all(|v| *v > 1e-3 && v.is_finite()), "{diff:?}");
    // Bounded by ln 2, symmetric.
    let back = to_host(jsd_probs(p, q));
    for (a, b) in diff.iter().zip(&back) {
        assert!(*a <= std::f32::consts::LN_2 + 1e-5 && (a - b).abs() < 1e-5);
    }
    let uniform = to_host(kl_to_uniform(Tensor::zeros([2, 8], &dev)));
    assert!(
        uniform[0].abs() < 1e-5,
        "KL(uniform ‖ uniform) = {uniform:?}"
    );
    let peaked = to_host(kl_to_uniform(float_tensor(
        vec![5.0, 0.0, 0.0, 0.0],
        [1, 4],
        &dev,
    )));
    assert!(peaked[0] > 0.5);
}

#[derive(Default)]
struct GroupNorms {
    path: Vec<String>,
    groups: BTreeMap<String, (f64, bool, usize)>,
}

struct Collect<'a> {
    grads: &'a GradientsParams,
    out: &'a mut GroupNorms,
}

impl ModuleVisitor for Collect<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.out.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.out.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let group = self
            .out
            .path
            .iter()
            .take(2)
            .cloned()
            .collect::<Vec<_>>()
            .join(".");
        let entry = self.out.groups.entry(group).or_insert((0.0, true, 0));
        entry.2 += 1;
        if let Some(g) = self.grads.get::<D>(param.id) {
            let v: Vec<f32> = g.into_data().iter::<f32>().collect();
            entry.1 &= v.iter().all(|x| x.is_finite());
            entry.0 += v.iter().map(|x| (*x as f64).powi(2)).sum::<f64>();
        }
    }
}

#[test]
fn one_training_step_gives_finite_nonzero_gradients_to_every_parameter_group() {
    let config = ModelConfig::tiny();
    let trainer = Trainer::new(config.clone(), 3, OptimSettings::default()).unwrap();
    let batch = trainer.batch(&[example(1), example(2)]).unwrap();
    let weights = LossWeights::for_stage(Variant::LearnedPrior, Stage::Prior);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let terms = compute_loss(&trainer.model, &config, &batch, &weights, &mut rng);
    for (name, v) in [
        ("displacement", terms.values.displacement),
        ("direct", terms.values.direct),
        ("consistency", terms.values.consistency),
        ("kl", terms.values.kl_uniform),
        ("jsd", terms.values.jsd),
    ] {
        assert!(v.is_finite() && v > 0.0, "{name} = {v}");
    }
    let grads = GradientsParams::from_grads(terms.total.backward(), &trainer.model);
    let mut norms = GroupNorms::default();
    trainer.model.visit(&mut Collect {
        grads: &grads,
        out: &mut norms,
    });
    let expected = [
        "encoder.sa1",
        "encoder.sa2",
        "encoder.global",
        "encoder.fp1",
        "encoder.head",
        "prior.emb_action",
        "prior.tf_anchor",
        "prior.head",
        "decoder.emb_action",
        "decoder.emb_anchor",
        "decoder.tf_action",
        "decoder.tf_anchor",
        "decoder.head_action",
        "decoder.head_anchor",
    ];
    for e in expected {
        assert!(
            norms.groups.contains_key(e),
            "group {e} missing: {:?}",
            norms.groups.keys()
        );
    }
    for (group, (sq, finite, count)) in &norms.groups {
        assert!(*finite, "{group}: non-finite gradient");
        assert!(*sq > 0.0, "{group}: zero gradient over {count} tensors");
    }
}

/// Overfits one sample for `steps` Adam steps (lr 1e-3, global clip `clip_norm`), asserting
/// finite losses and gradients; returns the pose loss of the first step and the mean of the
/// last 10, so one lucky draw does not pass a test.
fn overfit(config: ModelConfig, clip_norm: f64, steps: usize) -> (f64, f64) {
    let settings = OptimSettings {
        learning_rate: 1e-3,
        clip_norm,
        epsilon: 1e-8,
    };
    let mut trainer = Trainer::new(config, 5, settings).unwrap();
    let batch = trainer.batch(&[example(7)]).unwrap();
    let weights = LossWeights::for_stage(Variant::LearnedPrior, Stage::Posterior);
    let pose =
        |l: &taxposed::model::training::LossValues| l.displacement + l.direct + 0.1 * l.consistency;
    let start = pose(&trainer.step(&batch, &weights).losses);
    let mut last = Vec::new();
    for _ in 0..steps {
        let r = trainer.step(&batch, &weights);
        assert!(r.losses.total.is_finite() && r.grad_norm.is_finite());
        last.push(pose(&r.losses));
    }
    let tail: f64 = last[last.len() - 10..].iter().sum::<f64>() / 10.0;
    (start, tail)
}

#[test]
fn tiny_overfit_loss_falls_tenfold() {
    // One sample, 200 steps: the pose loss must fall by 100× (the issue asks for 10×).
    let (start, tail) = overfit(ModelConfig::tiny(), 1e3, 200);
    eprintln!("tiny overfit: pose loss {start:.4} → {tail:.5} (mean of the last 10 of 200 steps)");
    assert!(tail < start / 100.0, "pose loss {start} → {tail}");
}

#[test]
fn checkpoints_and_weights_round_trip_and_mismatches_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let config = ModelConfig::tiny();
    let mut trainer = Trainer::new(config.clone(), 4, OptimSettings::default()).unwrap();
    let batch = trainer.batch(&[example(3)]).unwrap();
    let weights = LossWeights::for_stage(Variant::LearnedPrior, Stage::Prior);
    trainer.step(&batch, &weights);
    let ckpt = dir.path().join("ckpt");
    trainer.save_checkpoint(&ckpt).unwrap();
    let mut resumed = Trainer::load_checkpoint(&ckpt).unwrap();
    assert_eq!(resumed.step, 1);
    assert!(resumed.step(&batch, &weights).losses.total.is_finite());

    // The Predictor reads the same files; same weights → same prediction.
    let w = dir.path().join("model.bpk");
    trainer.save_weights(&w).unwrap();
    let a = Predictor::load(&w).unwrap();
    let b = Predictor::from_network(trainer.model.clone(), config.clone());
    let obs = observation(9, 50, 50);
    let (pa, pb) = (
        a.predict(&obs, 2, 1).unwrap(),
        b.predict(&obs, 2, 1).unwrap(),
    );
    assert!(model_support::iso_diff(&pa.samples[1].transform, &pb.samples[1].transform) < 1e-6);
    assert_eq!(a.weights_sha256().map(|s| s.len()), Some(64));

    // A config that does not fit the weights: the error names the file and a tensor.
    let mut other = config.clone();
    other.width = 48;
    std::fs::write(
        dir.path().join("model.json"),
        serde_json::to_string(&other).unwrap(),
    )
    .unwrap();
    let e = Predictor::load(&w).unwrap_err();
    assert!(matches!(e, ModelError::WeightsMismatch { .. }), "{e}");
    let msg = e.to_string();
    eprintln!("mismatch error: {msg}");
    assert!(
        msg.contains("model.bpk") && msg.contains("shape mismatch") && msg.contains("more)"),
        "{msg}"
    );

    // Missing and corrupt files.
    let e = Predictor::load(&dir.path().join("nothing.bpk"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nothing.json"), "{e}");
    std::fs::write(dir.path().join("model.json"), "{ not json").unwrap();
    let e = Predictor::load(&w).unwrap_err().to_string();
    assert!(
        e.contains("model.json") && e.contains("not a model configuration"),
        "{e}"
    );
    std::fs::write(
        dir.path().join("model.json"),
        serde_json::to_string(&config).unwrap(),
    )
    .unwrap();
    std::fs::write(&w, b"garbage").unwrap();
    let e = Predictor::load(&w).unwrap_err().to_string();
    assert!(e.contains("model.bpk"), "{e}");
}

#[test]
fn batches_reject_bad_examples() {
    let config = ModelConfig::tiny();
    let dev = Device::flex();
    assert!(Batch::new(&[], &config, &dev).is_err());
    let mut ex = example(1);
    ex.demo.action.points_m.pop();
    let e = Batch::new(&[ex], &config, &dev).unwrap_err().to_string();
    assert!(e.contains("point for point"), "{e}");
}

#[test]
fn one_training_step_of_the_equivariant_network_gives_finite_nonzero_gradients() {
    // The Vector Neurons layers (the leaky ReLU's division by ‖d‖², the frame read-out, the
    // residual in the other object's frame) must pass finite gradients to every group.
    let config = ModelConfig::tiny_equi();
    let trainer = Trainer::new(config.clone(), 3, OptimSettings::default()).unwrap();
    let batch = trainer.batch(&[example(1), example(2)]).unwrap();
    let weights = LossWeights::for_stage(Variant::LearnedPrior, Stage::Prior);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let terms = compute_loss(&trainer.model, &config, &batch, &weights, &mut rng);
    assert!(terms.values.total.is_finite() && terms.values.displacement > 0.0);
    let grads = GradientsParams::from_grads(terms.total.backward(), &trainer.model);
    let mut norms = GroupNorms::default();
    trainer.model.visit(&mut Collect {
        grads: &grads,
        out: &mut norms,
    });
    for e in [
        "prior.vn_action",
        "prior.vn_anchor",
        "prior.head",
        "decoder.vn_action",
        "decoder.vn_anchor",
        "decoder.tf_action",
        "decoder.head_action",
        "decoder.head_anchor",
    ] {
        assert!(
            norms.groups.contains_key(e),
            "group {e} missing: {:?}",
            norms.groups.keys()
        );
    }
    assert!(!norms.groups.contains_key("decoder.emb_action"));
    for (group, (sq, finite, count)) in &norms.groups {
        assert!(*finite, "{group}: non-finite gradient");
        assert!(*sq > 0.0, "{group}: zero gradient over {count} tensors");
    }
}

#[test]
fn tiny_equi_overfit_loss_falls_tenfold() {
    // The equivariant preset on one sample: its pose loss (mean distances in dm, which fall
    // linearly, not quadratically) must fall 10× over 300 steps, mean of the last 10. Its
    // TAX-Pose variant: with a latent, every step draws a new p_A, p_B from q(z|Y) and so a new
    // centring of both clouds, which is not one sample to overfit.
    let (start, tail) = overfit(
        ModelConfig::tiny_equi().with_variant_set(Variant::TaxPose),
        1.0,
        300,
    );
    eprintln!(
        "tiny-equi overfit: pose loss {start:.4} → {tail:.5} (mean of the last 10 of 300 steps)"
    );
    assert!(tail < start / 10.0, "pose loss {start} → {tail}");
}
