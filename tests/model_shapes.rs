//! Shapes of every module of the network, and of a prediction, for all three variants.

mod model_support;

use burn::prelude::*;
use taxposed::geometry::cloud_parts::parts;
use taxposed::infer::Predictor;
use taxposed::model::config::LatentDraws;
use taxposed::model::decoder::{Decoder, ObjectInput};
use taxposed::model::dgcnn::Dgcnn;
use taxposed::model::encoder::Encoder;
use taxposed::model::prior::Prior;
use taxposed::model::transformer::CrossTransformer;
use taxposed::model::{ModelConfig, Variant};

fn rand3(b: usize, n: usize, d: usize, dev: &Device) -> Tensor<3> {
    Tensor::random(
        [b, n, d],
        burn::tensor::Distribution::Uniform(-0.2, 0.2),
        dev,
    )
}

#[test]
fn every_module_has_the_documented_shapes() {
    let dev = Device::flex();
    let c = ModelConfig::tiny();
    let (b, n, m) = (2, c.points_action, c.points_anchor);

    let dg = Dgcnn::new(4, &c.edge_channels, c.width, c.k, &dev);
    assert_eq!(dg.forward(rand3(b, n, 4, &dev)).dims(), [b, n, c.width]);

    let tf = CrossTransformer::new(c.width, c.heads, c.ff, &dev);
    let (out, att) = tf.forward(rand3(b, n, c.width, &dev), rand3(b, m, c.width, &dev), true);
    assert_eq!(out.dims(), [b, n, c.width]);
    let att = att.expect("weights asked for");
    assert_eq!(att.dims(), [b, n, m]);
    let rows: Vec<f32> = att.sum_dim(2).into_data().iter::<f32>().collect();
    assert!(
        rows.iter().all(|s| (s - 1.0).abs() < 1e-4),
        "attention rows sum to 1: {rows:?}"
    );

    let enc = Encoder::new(&c, &dev);
    let (qa, qb) = enc.forward(rand3(b, n, 3, &dev), rand3(b, m, 3, &dev));
    assert_eq!((qa.dims(), qb.dims()), ([b, n], [b, m]));

    let prior = Prior::new(&c, &dev);
    let (pa, pb) = prior.forward(rand3(b, n, 3, &dev), rand3(b, m, 3, &dev));
    assert_eq!((pa.dims(), pb.dims()), ([b, n], [b, m]));

    let dec = Decoder::new(&c, &dev);
    let object = |len: usize| ObjectInput {
        centred: rand3(b, len, 3, &dev),
        distance: Some(rand3(b, len, 1, &dev).abs()),
        points: rand3(b, len, 3, &dev),
        rows_identical: false,
    };
    let out = dec.forward(&object(n), &object(m));
    assert_eq!(out.flow_action.dims(), [b, n, 3]);
    assert_eq!(out.flow_anchor.dims(), [b, m, 3]);
    assert_eq!(out.weights_action.dims(), [b, n]);
    assert_eq!(out.weights_anchor.dims(), [b, m]);
    let w: Vec<f32> = out
        .weights_action
        .sum_dim(1)
        .into_data()
        .iter::<f32>()
        .collect();
    assert!(w.iter().all(|s| (s - 1.0).abs() < 1e-4), "{w:?}");
}

#[test]
fn predictions_have_the_documented_shapes_for_every_variant() {
    let obs = model_support::observation(3, 70, 90);
    for variant in [
        Variant::LearnedPrior,
        Variant::UniformPrior,
        Variant::TaxPose,
    ] {
        let c = ModelConfig::tiny().with_variant_set(variant);
        let p = Predictor::from_config(&c, 1);
        let k = 3;
        let pred = p.predict(&obs, k, 5).expect("predict");
        let (n, m) = (c.points_action, c.points_anchor);
        assert_eq!(pred.action_points_m.len(), n);
        assert_eq!(pred.anchor_points_m.len(), m);
        assert_eq!(pred.samples.len(), k);
        if variant == Variant::TaxPose {
            assert!(pred.prior_action.is_empty() && pred.prior_anchor.is_empty());
            assert!(pred.samples.iter().all(|s| s.action_index.is_none()));
        } else {
            assert_eq!((pred.prior_action.len(), pred.prior_anchor.len()), (n, m));
            let s: f32 = pred.prior_action.iter().sum();
            assert!((s - 1.0).abs() < 1e-4);
            if variant == Variant::UniformPrior {
                assert!(pred
                    .prior_action
                    .iter()
                    .all(|p| (p - 1.0 / n as f32).abs() < 1e-6));
            }
        }
        for s in &pred.samples {
            assert_eq!((s.flow_action_m.len(), s.flow_anchor_m.len()), (n, m));
            assert_eq!((s.weights_action.len(), s.weights_anchor.len()), (n, m));
            assert_eq!(
                (s.distance_action_m.len(), s.distance_anchor_m.len()),
                (n, m)
            );
            let r = s.transform.rotation.to_rotation_matrix();
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-6);
            if let (Some(i), Some(j)) = (s.action_index, s.anchor_index) {
                assert_eq!(s.distance_action_m[i], 0.0);
                assert_eq!(s.distance_anchor_m[j], 0.0);
                assert!((pred.action_points_m[i] - s.latent_action_m).norm() < 1e-5);
                assert!((pred.anchor_points_m[j] - s.latent_anchor_m).norm() < 1e-5);
            }
        }
        if variant != Variant::TaxPose {
            let post = p.posterior(&obs).expect("posterior");
            assert_eq!((post.action.len(), post.anchor.len()), (n, m));
        } else {
            assert!(p.posterior(&obs).is_err());
        }
    }
}

#[test]
fn prediction_is_deterministic_for_a_seed_and_varies_with_it() {
    let obs = model_support::observation(4, 50, 60);
    let p = Predictor::from_config(&ModelConfig::tiny(), 2);
    let a = p.predict(&obs, 4, 11).unwrap();
    let b = p.predict(&obs, 4, 11).unwrap();
    let c = p.predict(&obs, 4, 12).unwrap();
    let idx = |x: &taxposed::infer::Prediction| {
        x.samples
            .iter()
            .map(|s| (s.action_index, s.anchor_index))
            .collect::<Vec<_>>()
    };
    assert_eq!(idx(&a), idx(&b));
    for (s, t) in a.samples.iter().zip(&b.samples) {
        assert_eq!(s.transform, t.transform);
    }
    assert_ne!(idx(&a), idx(&c), "another seed draws other latents");
    // Same seed for the network init gives the same network.
    let q = Predictor::from_config(&ModelConfig::tiny(), 2);
    let d = q.predict(&obs, 4, 11).unwrap();
    assert_eq!(a.samples[0].transform, d.samples[0].transform);
}

#[test]
fn action_latent_mode_fixes_p_a_at_the_argmax_and_keeps_the_p_b_draws() {
    let obs = model_support::observation(4, 50, 60);
    let sampled = Predictor::from_config(&ModelConfig::tiny(), 2);
    let config = ModelConfig {
        action_latent: Some(taxposed::model::config::LatentPick::Mode),
        ..ModelConfig::tiny()
    };
    let moded = Predictor::from_network(sampled.network().clone(), config);
    let a = sampled.predict(&obs, 6, 11).unwrap();
    let b = moded.predict(&obs, 6, 11).unwrap();
    let argmax = (0..b.prior_action.len())
        .max_by(|&i, &j| b.prior_action[i].total_cmp(&b.prior_action[j]))
        .unwrap();
    assert_eq!(a.prior_action, b.prior_action);
    for (s, t) in a.samples.iter().zip(&b.samples) {
        assert_eq!(t.action_index, Some(argmax));
        assert_eq!(s.anchor_index, t.anchor_index, "p_B draws are the same");
        // The shared action embedding gives what decoding the latent alone gives.
        let alone = moded
            .decode_latents(&obs, &[(argmax, t.anchor_index.unwrap())], 1)
            .unwrap()[0];
        let d = alone.inverse() * t.transform;
        assert!(d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-4);
    }
    assert!(
        a.samples.iter().any(|s| s.action_index != Some(argmax)),
        "sampling p_A does not always pick the mode"
    );
}

#[test]
fn equal_draws_are_decoded_once_and_give_what_decoding_each_alone_gives() {
    let obs = model_support::observation(4, 50, 60);
    let config = ModelConfig {
        action_latent: Some(taxposed::model::config::LatentPick::Mode),
        ..ModelConfig::tiny()
    };
    let p = Predictor::from_config(&config, 2);
    // 40 draws of p_B over 60 anchor points: some repeat.
    let pred = p.predict(&obs, 40, 3).unwrap();
    let pairs: Vec<(usize, usize)> = pred
        .samples
        .iter()
        .map(|s| (s.action_index.unwrap(), s.anchor_index.unwrap()))
        .collect();
    let mut distinct = pairs.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert!(distinct.len() < pairs.len(), "no draw repeats: {pairs:?}");
    for (k, s) in pred.samples.iter().enumerate() {
        let first = pairs.iter().position(|q| *q == pairs[k]).unwrap();
        let f = &pred.samples[first];
        assert_eq!(
            s.transform, f.transform,
            "sample {k} vs its first equal {first}"
        );
        assert_eq!(s.flow_action_m, f.flow_action_m);
        assert_eq!(s.weights_anchor, f.weights_anchor);
        let alone = p.decode_latents(&obs, &[pairs[k]], 1).unwrap()[0];
        let d = alone.inverse() * s.transform;
        assert!(
            d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-4,
            "sample {k}: {d:?}"
        );
    }
}

#[test]
fn bad_observations_are_errors_not_panics() {
    let p = Predictor::from_config(&ModelConfig::tiny(), 0);
    let mut obs = model_support::observation(5, 40, 40);
    assert!(p.predict(&obs, 0, 0).is_err());
    obs.anchor.points_m.clear();
    let e = p.predict(&obs, 1, 0).unwrap_err().to_string();
    assert!(e.contains("anchor") && e.contains("empty"), "{e}");
    let mut obs = model_support::observation(5, 40, 40);
    obs.action.points_m[3].y = f32::NAN;
    let e = p.predict(&obs, 1, 0).unwrap_err().to_string();
    assert!(e.contains("non-finite"), "{e}");
}

#[test]
fn presets_validate_and_round_trip_through_json() {
    for c in [
        ModelConfig::cpu_default(),
        ModelConfig::paper(),
        ModelConfig::tiny(),
    ] {
        c.validate().unwrap();
        let back: ModelConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
    let paper = ModelConfig::paper();
    assert_eq!(
        (paper.points_action, paper.width, paper.k, paper.ff),
        (1024, 512, 20, 1024)
    );
    let mut bad = ModelConfig::tiny();
    bad.heads = 5;
    assert!(bad.validate().unwrap_err().contains("heads"));
    for fewest in [
        ModelConfig::tiny().k - 1,
        4 * ModelConfig::tiny().points_anchor + 1,
    ] {
        let bad = ModelConfig {
            anchor_points_fewest: Some(fewest),
            ..ModelConfig::tiny()
        };
        let e = bad.validate().unwrap_err();
        assert!(e.contains("anchor_points_fewest"), "{fewest}: {e}");
    }
    let floor = ModelConfig {
        anchor_points_fewest: Some(30),
        ..ModelConfig::tiny()
    };
    floor.validate().unwrap();
    assert_eq!(floor.anchor_points_range(), (30, 4 * floor.points_anchor));
}

#[test]
fn shipped_weights_are_the_cpu_equi_preset_and_the_paper_architecture_rows_still_load() {
    // `--config cpu-equi` must rebuild the network the default Predictor loads, so the
    // README's training command makes what is shipped.
    let weights = Predictor::default_weights();
    let shipped = taxposed::model::training::load_config(&weights).unwrap();
    assert_eq!(shipped, ModelConfig::cpu_equi());
    let predictor = Predictor::load(&weights).unwrap();
    assert_eq!(predictor.config(), &ModelConfig::cpu_equi());
    // The paper's architecture (DGCNN, cpu-small) keeps its weights and its table rows.
    let paper_arch = weights.with_file_name("cpu-small").join("taxposed.bpk");
    assert_eq!(
        taxposed::model::training::load_config(&paper_arch).unwrap(),
        ModelConfig::cpu_default()
    );
    Predictor::load(&paper_arch).unwrap();
    let taxpose = weights.with_file_name("baselines").join("taxpose.bpk");
    let baseline = taxposed::model::training::load_config(&taxpose).unwrap();
    let expected = ModelConfig {
        name: "cpu-small-taxpose".into(),
        ..ModelConfig::cpu_default().with_variant_set(Variant::TaxPose)
    };
    assert_eq!(baseline, expected);
}

#[test]
fn fine_tuning_may_change_the_recipe_but_not_the_network() {
    let shipped = ModelConfig::cpu_equi();
    let mut recipe = shipped.clone();
    recipe.name = "cpu-equi-action".into();
    recipe.anchor_flow = Some(false);
    recipe.push_out = None;
    recipe.pose_loss = None;
    assert!(recipe.same_network_as(&shipped));
    assert!(shipped.same_network_as(&recipe));
    let mut wider = shipped.clone();
    wider.width += 8;
    assert!(!wider.same_network_as(&shipped));
    let other_variant = shipped.clone().with_variant_set(Variant::TaxPose);
    assert!(!other_variant.same_network_as(&shipped));
    let dgcnn = ModelConfig {
        vector_neurons: None,
        ..shipped.clone()
    };
    assert!(!dgcnn.same_network_as(&shipped));
}

#[test]
fn the_anchor_is_seen_at_one_density_whatever_the_number_of_racks() {
    // The shipped configuration samples the anchor by spacing with a floor: by the spacing
    // alone a 1-rack anchor gets about half the points of a 2-rack one and a 3-rack anchor
    // about 1.5 times, within the configured range; the floor lifts the 1-rack anchor to
    // `anchor_points_fewest` and leaves the 3-rack one as the spacing gives it; with the
    // spacing off (the paper) every anchor gets exactly `points_anchor`.
    let shipped = Predictor::load(&Predictor::default_weights()).unwrap();
    let config = shipped.config().clone();
    let floor = config
        .anchor_points_fewest
        .expect("the shipped anchor has a floor");
    let (fewest, most) = config.anchor_points_range();
    assert_eq!(fewest, floor);
    let with = |edit: &dyn Fn(&mut ModelConfig)| {
        let mut c = config.clone();
        edit(&mut c);
        Predictor::from_network(shipped.network().clone(), c)
    };
    let fixed = with(&|c| c.anchor_spacing_m = None);
    let spacing_only = with(&|c| c.anchor_points_fewest = None);
    let (default_fewest, _) = spacing_only.config().anchor_points_range();
    let mut counts = Vec::new();
    for racks in 1..=3 {
        let mut per_scene = Vec::new();
        for seed in 0..4 {
            let episode =
                taxposed::sim::episode_for(racks, 7000 + seed, taxposed::sim::Split::Test).unwrap();
            let p = shipped.predict(&episode.observation, 1, 0).unwrap();
            let n = p.anchor_points_m.len();
            assert!((fewest..=most).contains(&n), "{n} anchor points");
            assert_eq!(p.prior_anchor.len(), n);
            assert_eq!(p.samples[0].weights_anchor.len(), n);
            let q = fixed.predict(&episode.observation, 1, 0).unwrap();
            assert_eq!(q.anchor_points_m.len(), config.points_anchor);
            let s = spacing_only.predict(&episode.observation, 1, 0).unwrap();
            let spaced = s.anchor_points_m.len();
            assert!((default_fewest..=most).contains(&spaced), "{spaced}");
            // The floor only adds points, and farthest-point sampling keeps the spacing's
            // points as the first ones.
            assert_eq!(n, spaced.max(floor), "{racks} racks");
            assert_eq!(p.anchor_points_m[..spaced], s.anchor_points_m[..]);
            per_scene.push(spaced as f64);
        }
        counts.push(per_scene.iter().sum::<f64>() / per_scene.len() as f64);
    }
    let (one, two, three) = (counts[0], counts[1], counts[2]);
    assert!((0.35..0.65).contains(&(one / two)), "{counts:?}");
    assert!((1.2..1.8).contains(&(three / two)), "{counts:?}");
    assert!((150.0..240.0).contains(&two), "{counts:?}");
    assert!(one < floor as f64 && three > floor as f64, "{counts:?}");
}

#[test]
fn decoding_split_over_threads_gives_one_batchs_samples_bit_for_bit() {
    // The decoder's rows are decoded in one part per pool thread; each row is computed on its
    // own, so 1, 2 or 3 threads give the same samples exactly (K = 16 over 9+ distinct draws).
    let obs = model_support::observation(7, 300, 400);
    for config in [
        ModelConfig::tiny(),
        ModelConfig::tiny_equi(),
        ModelConfig::cpu_equi(),
    ] {
        let p = Predictor::from_config(&config, 5);
        let in_pool = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| p.predict(&obs, 16, 21).unwrap())
        };
        let one = in_pool(1);
        let rows = {
            let mut d: Vec<_> = one.samples.iter().map(|s| s.anchor_index).collect();
            d.sort_unstable();
            d.dedup();
            d.len()
        };
        assert!(rows >= 3, "{}: only {rows} distinct draws", config.name);
        for threads in [2, 3] {
            let split = in_pool(threads);
            for (k, (a, b)) in one.samples.iter().zip(&split.samples).enumerate() {
                let what = format!("{}, {threads} threads, sample {k}", config.name);
                assert_eq!(a.transform, b.transform, "{what}");
                assert_eq!(a.flow_action_m, b.flow_action_m, "{what}");
                assert_eq!(a.flow_anchor_m, b.flow_anchor_m, "{what}");
                assert_eq!(a.weights_anchor, b.weights_anchor, "{what}");
                assert_eq!(a.latent_anchor_m, b.latent_anchor_m, "{what}");
            }
        }
    }
}

#[test]
fn a_prior_temperature_changes_the_draws_and_not_the_reported_prior() {
    // The shipped weights on a 3-rack scene: a peaked prior, so the temperature matters.
    let shipped = Predictor::load(&Predictor::default_weights()).unwrap();
    let episode = taxposed::sim::episode_for(3, 7100, taxposed::sim::Split::Test).unwrap();
    let at = |t: Option<f64>| {
        let config = ModelConfig {
            prior_temperature: t,
            ..shipped.config().clone()
        };
        Predictor::from_network(shipped.network().clone(), config)
            .predict(&episode.observation, 40, 3)
            .unwrap()
    };
    let draws = |p: &taxposed::infer::Prediction| -> Vec<_> {
        p.samples
            .iter()
            .map(|s| (s.action_index, s.anchor_index))
            .collect()
    };
    let (none, one, warm) = (at(None), at(Some(1.0)), at(Some(50.0)));
    // τ = 1 is the learned prior as it is: the same draws as no temperature.
    assert_eq!(draws(&none), draws(&one));
    // A high temperature draws nearly uniformly with the same noise: other latents, and more
    // distinct ones.
    assert_ne!(draws(&none), draws(&warm));
    let distinct = |p: &taxposed::infer::Prediction| {
        let mut d: Vec<_> = p.samples.iter().map(|s| s.anchor_index).collect();
        d.sort_unstable();
        d.dedup();
        d.len()
    };
    assert!(
        distinct(&warm) > distinct(&none),
        "{} vs {}",
        distinct(&warm),
        distinct(&none)
    );
    // The reported p(z|X) is the learned one either way.
    assert_eq!(none.prior_anchor, warm.prior_anchor);
    assert_eq!(none.prior_action, warm.prior_action);
    // Out of range, by name.
    for bad in [0.0, -1.0, f64::NAN, 101.0] {
        let config = ModelConfig {
            prior_temperature: Some(bad),
            ..shipped.config().clone()
        };
        let e = config.validate().unwrap_err();
        assert!(e.contains("prior_temperature"), "{bad}: {e}");
    }
}

#[test]
fn draws_over_the_anchor_parts_give_every_rack_its_share_of_the_k_draws() {
    // The shipped weights on a 3-rack scene: each rack is one part of the anchor, and gets
    // ⌊mK⌋ or ⌈mK⌉ of the K draws of p_B, m being the prior's mass on it, with either way of
    // drawing over the parts.
    let shipped = Predictor::load(&Predictor::default_weights()).unwrap();
    let episode = taxposed::sim::episode_for(3, 7100, taxposed::sim::Split::Test).unwrap();
    let with = |draws: Option<LatentDraws>| {
        let config = ModelConfig {
            anchor_draws: draws,
            ..shipped.config().clone()
        };
        Predictor::from_network(shipped.network().clone(), config)
    };
    let anchor_draws = |p: &taxposed::infer::Prediction| -> Vec<usize> {
        p.samples.iter().map(|s| s.anchor_index.unwrap()).collect()
    };
    let k = 16;
    // `Independent` is the paper's draws, the same as no setting.
    assert_eq!(
        anchor_draws(&with(None).predict(&episode.observation, k, 3).unwrap()),
        anchor_draws(
            &with(Some(LatentDraws::Independent))
                .predict(&episode.observation, k, 3)
                .unwrap()
        )
    );
    for kind in [LatentDraws::Systematic, LatentDraws::PerPart] {
        let predictor = with(Some(kind));
        for seed in 0..6 {
            let pred = predictor.predict(&episode.observation, k, seed).unwrap();
            let part = parts(&pred.anchor_points_m);
            let count = part.iter().max().unwrap() + 1;
            assert_eq!(count, 3, "the anchor's parts are its 3 racks");
            let draws = anchor_draws(&pred);
            for rack in 0..count {
                let mass: f64 = (0..part.len())
                    .filter(|&i| part[i] == rack)
                    .map(|i| pred.prior_anchor[i] as f64)
                    .sum();
                let got = draws.iter().filter(|&&j| part[j] == rack).count() as f64;
                let share = mass * k as f64;
                assert!(
                    got >= (share - 1e-3).floor() && got <= (share + 1e-3).ceil(),
                    "{kind:?}, seed {seed}, part {rack}: {got} draws for mass {mass:.4}"
                );
            }
        }
        // The K draws come in a random order: the first one is not always on the same rack.
        let first_parts: std::collections::BTreeSet<usize> = (0..12)
            .map(|seed| {
                let pred = predictor.predict(&episode.observation, k, seed).unwrap();
                parts(&pred.anchor_points_m)[pred.samples[0].anchor_index.unwrap()]
            })
            .collect();
        assert!(
            first_parts.len() >= 2,
            "{kind:?}: the first draw always on part {first_parts:?}"
        );
    }
}
