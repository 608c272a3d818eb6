//! Data-parallel gradients on one machine: a batch split into shards, each shard's loss and
//! backward on its own thread of the rayon pool, the gradients summed.
//!
//! Every loss term is a mean over the batch (`losses`), and the networks that use the shards
//! normalise per point (layer norm, VN layers), not over the batch, so the sum of the shards'
//! gradients, each shard's loss weighted by its share of the batch, is the gradient of the
//! whole batch's loss, up to float rounding. (A network with batch norm, the paper's DGCNN,
//! normalises over each shard instead: as in data-parallel training without synchronised batch
//! norm.) The latents are drawn per shard, from the shard's own seeded generator, so a run is
//! deterministic for its shard count (and `--resume` stays bit-exact), but a 2-shard run draws
//! different latents from a 1-shard run of the same seed.
//!
//! Each shard runs on a fork of the model (`Module::fork`: the same parameters and ids, fresh
//! autodiff leaves), so the shards' graphs share no node and burn's autodiff keeps them apart;
//! on one graph, the two backward passes would take turns on its lock.

use super::config::ModelConfig;
use super::error::ModelError;
use super::network::TaxPoseD;
use super::training::{compute_loss, Batch, LossValues, LossWeights, TrainingExample};
use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::Device;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// One shard: its batch and its latent generator.
pub struct Shard<'a> {
    /// The shard's examples, as a batch on the training device (`[B_s, …]`).
    pub batch: &'a Batch,
    /// The generator of the shard's Gumbel noise.
    pub rng: &'a mut ChaCha8Rng,
}

/// The loss over all shards (each shard's values weighted by its share of the examples) and
/// the gradient of the whole batch's loss with respect to `model`'s parameters.
///
/// One shard runs on the calling thread on `model` itself, exactly as an unsharded step;
/// several run in parallel on the rayon pool (one core each with `RAYON_NUM_THREADS` = the
/// shard count).
pub fn sharded_loss_and_grads(
    model: &TaxPoseD,
    config: &ModelConfig,
    shards: &mut [Shard<'_>],
    weights: &LossWeights,
) -> (LossValues, GradientsParams) {
    let total: usize = shards.iter().map(|s| s.batch.size()).sum();
    if let [only] = shards {
        let terms = compute_loss(model, config, only.batch, weights, only.rng);
        let grads = GradientsParams::from_grads(terms.total.backward(), model);
        return (terms.values, grads);
    }
    let device = model.devices().into_iter().next();
    let parts: Vec<(f64, LossValues, GradientsParams)> = shards
        .par_iter_mut()
        .map(|shard| {
            let share = shard.batch.size() as f64 / total.max(1) as f64;
            let fork = match &device {
                Some(d) => model.clone().fork(d),
                None => model.clone(),
            };
            let terms = compute_loss(&fork, config, shard.batch, weights, shard.rng);
            let loss = terms.total.mul_scalar(share);
            let grads = GradientsParams::from_grads(loss.backward(), &fork);
            (share, terms.values, grads)
        })
        .collect();
    let mut values = LossValues::default();
    let mut acc = GradientsAccumulator::<TaxPoseD>::new();
    for (share, v, grads) in parts {
        values.total += share * v.total;
        values.displacement += share * v.displacement;
        values.direct += share * v.direct;
        values.consistency += share * v.consistency;
        values.kl_uniform += share * v.kl_uniform;
        values.jsd += share * v.jsd;
        acc.accumulate(model, grads);
    }
    (values, acc.grads())
}

/// `examples` as `count` shard batches on `device` ([`shard_sizes`]), in order.
pub fn shard_batches(
    examples: &[TrainingExample],
    config: &ModelConfig,
    device: &Device,
    count: usize,
) -> Result<Vec<Batch>, ModelError> {
    let mut start = 0;
    shard_sizes(examples.len(), count)
        .into_iter()
        .map(|size| {
            let part = &examples[start..start + size];
            start += size;
            Batch::new(part, config, device)
        })
        .collect()
}

/// `count` shard sizes for a batch of `batch_size` examples, as even as possible, the larger
/// first (e.g. 9 in 2 → 5, 4); never an empty shard, so fewer shards where the batch is small.
pub fn shard_sizes(batch_size: usize, count: usize) -> Vec<usize> {
    let count = count.clamp(1, batch_size.max(1));
    let (base, extra) = (batch_size / count, batch_size % count);
    (0..count).map(|i| base + usize::from(i < extra)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::Variant;
    use crate::model::training::{init_network, Stage, Trainer};
    use crate::train::data::sim_only_maker;
    use crate::train::pipeline::step_rng;
    use burn::module::{ModuleVisitor, Param};
    use burn::prelude::*;
    use rand::SeedableRng;

    fn examples(count: usize, seed: u64) -> Vec<crate::model::training::TrainingExample> {
        sim_only_maker(32, 40).batch(count, &mut step_rng(seed, 0))
    }

    /// Every parameter's gradient, flattened, in visiting order.
    struct Flat<'a> {
        grads: &'a GradientsParams,
        out: Vec<Vec<f32>>,
    }

    impl ModuleVisitor for Flat<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = self
                .grads
                .get::<D>(param.id)
                .map(|g| g.into_data().try_to_vec::<f32>().expect("f32 gradient"));
            self.out.push(g.unwrap_or_default());
        }
    }

    fn flat(model: &TaxPoseD, grads: &GradientsParams) -> Vec<Vec<f32>> {
        let mut v = Flat {
            grads,
            out: Vec::new(),
        };
        model.visit(&mut v);
        v.out
    }

    #[test]
    fn two_shards_on_two_threads_give_the_whole_batch_gradient() {
        // The TAX-Pose variant draws no latents, so the shards see exactly the whole batch's
        // inputs and the gradients must agree to rounding.
        let config = ModelConfig::tiny_equi().with_variant_set(Variant::TaxPose);
        let device = Device::flex().autodiff();
        let model = init_network(&config, 5, &device);
        let ex = examples(5, 3);
        let whole = Batch::new(&ex, &config, &device).expect("batch");
        let first = Batch::new(&ex[..3], &config, &device).expect("batch");
        let second = Batch::new(&ex[3..], &config, &device).expect("batch");
        let weights = LossWeights::for_stage(config.variant, Stage::Prior);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (v1, g1) = sharded_loss_and_grads(
            &model,
            &config,
            &mut [Shard {
                batch: &whole,
                rng: &mut rng,
            }],
            &weights,
        );
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("pool");
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2));
        let (v2, g2) = pool.install(|| {
            sharded_loss_and_grads(
                &model,
                &config,
                &mut [
                    Shard {
                        batch: &first,
                        rng: &mut ra,
                    },
                    Shard {
                        batch: &second,
                        rng: &mut rb,
                    },
                ],
                &weights,
            )
        });
        assert!(v1.total > 0.0 && v1.total.is_finite(), "{v1:?}");
        assert!(
            (v1.total - v2.total).abs() <= 1e-5 * v1.total,
            "{} vs {}",
            v1.total,
            v2.total
        );
        assert!((v1.displacement - v2.displacement).abs() <= 1e-5 * v1.displacement);
        let (f1, f2) = (flat(&model, &g1), flat(&model, &g2));
        assert_eq!(f1.len(), f2.len());
        // f32 rounding differs with the batch size (the gemm's blocking) and the untrained
        // network amplifies it (near-degenerate Procrustes): measured 6e-5 of the largest
        // gradient at most, and 6e-4 of its own size for every parameter whose gradient is not
        // near zero. A shard that saw the wrong examples, or a kernel that mixed the batch's
        // rows, is off by its whole size.
        let global = f1.iter().flatten().fold(0f32, |m, x| m.max(x.abs()));
        let mut nonzero = 0;
        for (a, b) in f1.iter().zip(&f2) {
            assert_eq!(a.len(), b.len());
            let scale = a.iter().fold(0f32, |m, x| m.max(x.abs()));
            nonzero += usize::from(scale > 1e-2 * global);
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 2e-3 * scale + 2e-4 * global,
                    "{x} vs {y} (parameter scale {scale}, largest gradient {global})"
                );
            }
        }
        assert!(
            nonzero >= 20,
            "{nonzero} of {} gradients non-zero",
            f1.len()
        );
    }

    #[test]
    fn sharded_training_is_deterministic() {
        let config = ModelConfig::tiny_equi();
        let ex = examples(4, 7);
        let weights = LossWeights::for_stage(config.variant, Stage::Prior);
        let run = |shards: usize| {
            let mut t = Trainer::new(config.clone(), 11, Default::default()).expect("trainer");
            let batches = shard_batches(&ex, &config, t.device(), shards).expect("batches");
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .expect("pool");
            let losses: Vec<f64> = (0..2)
                .map(|_| pool.install(|| t.step_shards(&batches, &weights).losses.total))
                .collect();
            let grads_probe = t.batch(&ex).expect("batch");
            (losses, t.loss(&grads_probe, &weights).total)
        };
        let a = run(2);
        assert_eq!(a, run(2), "two-shard runs differ");
        assert!(a.0.iter().all(|l| l.is_finite() && *l > 0.0), "{a:?}");
        // The weights moved: the second step's loss is not the first's.
        assert_ne!(a.0[0], a.0[1]);
    }

    #[test]
    fn shard_sizes_cover_the_batch_evenly() {
        assert_eq!(shard_sizes(8, 2), vec![4, 4]);
        assert_eq!(shard_sizes(9, 2), vec![5, 4]);
        assert_eq!(shard_sizes(3, 4), vec![1, 1, 1]);
        assert_eq!(shard_sizes(8, 1), vec![8]);
        assert_eq!(shard_sizes(8, 0), vec![8]);
    }
}
