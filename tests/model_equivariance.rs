//! Exact SE(3) bi-equivariance of the Vector Neurons network (`*-equi` presets): move the
//! action by a random rigid T_A and the anchor by T_B (rotations uniform on SO(3), shifts of
//! ±0.5 m), and with the same latent draws
//! - p(z|X) is unchanged, point by point;
//! - every action flow target x + f moves with the anchor (T_B), every anchor flow target
//!   y + g with the action (T_A), and the Procrustes weights are unchanged;
//! - so every cross-pose becomes T_B · T · T_A⁻¹.
//!
//! The flows are compared rather than the fitted poses of an untrained network: its
//! correspondences collapse and its Procrustes is near-degenerate, which magnifies f32 rounding
//! (the yardstick saw 2–3° untrained). The whole `Predictor` is checked on the shipped weights.
//! A mirrored scene must not give the mirrored answer (SO(3), not O(3)).

mod model_support;

use burn::prelude::*;
use model_support::{observation, random_rigid};
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use taxposed::episode::{Cloud, Observation};
use taxposed::infer::{inference_device, Predictor};
use taxposed::model::gumbel::{gumbel_hard, gumbel_noise};
use taxposed::model::layers::{float_tensor, to_host};
use taxposed::model::{ModelConfig, TaxPoseD, Variant};

fn tensor(c: &Cloud) -> Tensor<3> {
    let flat: Vec<f32> = c.points_m.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    float_tensor(flat, [1, c.len(), 3], &inference_device())
}

/// Per-point outputs of one decode with fixed latent draws: prior probabilities, flow
/// targets (x + f, y + g) and weights, host values.
struct Outputs {
    prior_a: Vec<f32>,
    prior_b: Vec<f32>,
    target_a: Vec<Point3<f64>>,
    target_b: Vec<Point3<f64>>,
    weights_a: Vec<f32>,
    weights_b: Vec<f32>,
}

fn points(v: &[f32]) -> Vec<Point3<f64>> {
    v.chunks(3)
        .map(|c| Point3::new(c[0] as f64, c[1] as f64, c[2] as f64))
        .collect()
}

fn run(model: &TaxPoseD, config: &ModelConfig, obs: &Observation, seed: u64) -> Outputs {
    let (a, b) = (tensor(&obs.action), tensor(&obs.anchor));
    let (n, m) = (obs.action.len(), obs.anchor.len());
    let (la, lb) = model.prior_logits(a.clone(), b.clone()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let za = gumbel_hard(la.clone(), gumbel_noise(&mut rng, n), config.gumbel_tau);
    let zb = gumbel_hard(lb.clone(), gumbel_noise(&mut rng, m), config.gumbel_tau);
    let d = model.decode(a.clone(), b.clone(), Some((&za, &zb)));
    let soft = |l: Tensor<2>| to_host(burn::tensor::activation::softmax(l, 1));
    Outputs {
        prior_a: soft(la),
        prior_b: soft(lb),
        target_a: points(&to_host(a + d.output.flow_action)),
        target_b: points(&to_host(b + d.output.flow_anchor)),
        weights_a: to_host(d.output.weights_action),
        weights_b: to_host(d.output.weights_anchor),
    }
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn max_moved(a: &[Point3<f64>], t: &Isometry3<f64>, b: &[Point3<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (t * p - q).norm())
        .fold(0.0, f64::max)
}

fn moved(obs: &Observation, ta: &Isometry3<f64>, tb: &Isometry3<f64>) -> Observation {
    Observation {
        action: obs.action.transformed(ta),
        anchor: obs.anchor.transformed(tb),
    }
}

#[test]
fn prior_and_decoder_are_exactly_bi_equivariant_under_random_rigid_motions() {
    let config = ModelConfig::tiny_equi();
    let p = Predictor::from_config(&config, 5);
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for trial in 0..4 {
        let obs = observation(100 + trial, 32, 40);
        let (ta, tb) = (random_rigid(&mut rng), random_rigid(&mut rng));
        let x = run(p.network(), &config, &obs, trial);
        let y = run(p.network(), &config, &moved(&obs, &ta, &tb), trial);
        let dp = max_abs(&x.prior_a, &y.prior_a).max(max_abs(&x.prior_b, &y.prior_b));
        assert!(dp <= 1e-5, "trial {trial}: prior moved by {dp}");
        let dw = max_abs(&x.weights_a, &y.weights_a).max(max_abs(&x.weights_b, &y.weights_b));
        assert!(dw <= 1e-5, "trial {trial}: weights moved by {dw}");
        let da = max_moved(&x.target_a, &tb, &y.target_a);
        let db = max_moved(&x.target_b, &ta, &y.target_b);
        assert!(
            da <= 1e-4 && db <= 1e-4,
            "trial {trial}: flow targets off by {da} m (action, should follow T_B), {db} m (anchor, should follow T_A)"
        );
        // A rigid motion that is not a symmetry of the model: the anchor flow targets must
        // follow T_A, not T_B (the check above can fail).
        assert!(max_moved(&x.target_b, &tb, &y.target_b) > 1e-3);
    }
}

#[test]
fn the_taxpose_variant_is_bi_equivariant_too() {
    let config = ModelConfig::tiny_equi().with_variant_set(Variant::TaxPose);
    let p = Predictor::from_config(&config, 6);
    let mut rng = ChaCha8Rng::seed_from_u64(78);
    let obs = observation(7, 32, 40);
    let (ta, tb) = (random_rigid(&mut rng), random_rigid(&mut rng));
    let go = |o: &Observation| {
        let d = p
            .network()
            .decode(tensor(&o.action), tensor(&o.anchor), None);
        (
            points(&to_host(tensor(&o.action) + d.output.flow_action)),
            to_host(d.output.weights_action),
        )
    };
    let (tx, wx) = go(&obs);
    let (ty, wy) = go(&moved(&obs, &ta, &tb));
    assert!(max_abs(&wx, &wy) <= 1e-5);
    let d = max_moved(&tx, &tb, &ty);
    assert!(d <= 1e-4, "flow targets off by {d} m");
}

#[test]
fn a_mirrored_scene_is_not_answered_with_the_mirrored_answer() {
    let config = ModelConfig::tiny_equi();
    let p = Predictor::from_config(&config, 5);
    let obs = observation(11, 32, 40);
    let mirror = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
    let reflect = |c: &Cloud| {
        Cloud::from_points(
            c.points_m
                .iter()
                .map(|q| Point3::from((mirror * q.coords.cast::<f64>()).cast::<f32>()))
                .collect(),
        )
    };
    let mirrored = Observation {
        action: reflect(&obs.action),
        anchor: reflect(&obs.anchor),
    };
    let x = run(p.network(), &config, &obs, 1);
    let y = run(p.network(), &config, &mirrored, 1);
    let off = x
        .target_a
        .iter()
        .zip(&y.target_a)
        .map(|(a, b)| (mirror * a.coords - b.coords).norm())
        .fold(0.0, f64::max);
    let dp = max_abs(&x.prior_a, &y.prior_a).max(max_abs(&x.prior_b, &y.prior_b));
    // The same two numbers for a proper rigid motion of the whole scene: float rounding only.
    let mut rng = ChaCha8Rng::seed_from_u64(80);
    let t = random_rigid(&mut rng);
    let z = run(p.network(), &config, &moved(&obs, &t, &t), 1);
    let off_rigid = max_moved(&x.target_a, &t, &z.target_a);
    let dp_rigid = max_abs(&x.prior_a, &z.prior_a).max(max_abs(&x.prior_b, &z.prior_b));
    eprintln!(
        "mirror: flow targets off the mirrored ones by {off:.2e} m, prior by {dp:.2e}; \
         a rigid motion: {off_rigid:.2e} m, {dp_rigid:.2e}"
    );
    assert!(
        off > 20.0 * off_rigid && dp > 20.0 * dp_rigid,
        "the mirrored scene gave the mirrored answer (flows off by {off} m, prior by {dp}; \
         rounding alone {off_rigid} m, {dp_rigid}): the network is O(3)-, not SO(3)-equivariant"
    );
}

#[test]
fn the_dgcnn_presets_are_not_rotation_equivariant() {
    // The control: the paper's network on centred xyz turns with the world, so the same check
    // fails for it (the test above measures something).
    let config = ModelConfig::tiny();
    let p = Predictor::from_config(&config, 5);
    let mut rng = ChaCha8Rng::seed_from_u64(79);
    let obs = observation(12, 32, 40);
    let (ta, tb) = (random_rigid(&mut rng), random_rigid(&mut rng));
    let x = run(p.network(), &config, &obs, 2);
    let y = run(p.network(), &config, &moved(&obs, &ta, &tb), 2);
    assert!(max_abs(&x.prior_a, &y.prior_a) > 1e-4);
}

/// Rotation angle (degrees) and translation (metres) between two poses.
fn pose_gap(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (
        d.rotation.angle().to_degrees(),
        (a.translation.vector - b.translation.vector).norm(),
    )
}

#[test]
fn the_shipped_predictor_conjugates_every_cross_pose_from_raw_clouds() {
    // The whole pipeline on the shipped weights, from the raw episode clouds: farthest-point
    // downsampling, centring, p(z|X), K draws, the decoder, Procrustes and the push.
    let predictor = Predictor::load(&Predictor::default_weights()).expect("shipped weights");
    if predictor.config().vector_neurons.is_none() {
        panic!(
            "the shipped configuration `{}` is not the equivariant network",
            predictor.config().name
        );
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/2racks.mcap");
    let episode = taxposed::episode::read_episode(&path, &Default::default()).unwrap();
    let obs = episode.observation;
    let mut rng = ChaCha8Rng::seed_from_u64(81);
    let k = 8;
    let x = predictor.predict(&obs, k, 4).unwrap();
    for trial in 0..3 {
        let (ta, tb) = (random_rigid(&mut rng), random_rigid(&mut rng));
        let y = predictor.predict(&moved(&obs, &ta, &tb), k, 4).unwrap();
        assert_eq!(
            x.anchor_points_m.len(),
            y.anchor_points_m.len(),
            "trial {trial}: the anchor was downsampled to another number of points"
        );
        let dp = max_abs(&x.prior_action, &y.prior_action)
            .max(max_abs(&x.prior_anchor, &y.prior_anchor));
        assert!(dp <= 1e-5, "trial {trial}: prior moved by {dp}");
        for (i, (sx, sy)) in x.samples.iter().zip(&y.samples).enumerate() {
            assert_eq!(
                (sx.action_index, sx.anchor_index),
                (sy.action_index, sy.anchor_index),
                "trial {trial} sample {i}: the same seed draws the same latent points"
            );
            if let (Some(px), Some(py)) = (&sx.push, &sy.push) {
                let (deg, m) = pose_gap(&(tb * px.before * ta.inverse()), &py.before);
                eprintln!(
                    "trial {trial} sample {i}: before the push {deg:.4}° {:.4} mm; pushed {:.2} / {:.2} mm in {} / {} iterations",
                    m * 1e3,
                    px.moved_m.norm() * 1e3,
                    py.moved_m.norm() * 1e3,
                    px.iterations,
                    py.iterations
                );
            }
            let expect = tb * sx.transform * ta.inverse();
            let (deg, m) = pose_gap(&expect, &sy.transform);
            assert!(
                deg <= 0.05 && m <= 1e-4,
                "trial {trial} sample {i}: T_B·T·T_A⁻¹ differs by {deg:.4}° and {:.4} mm",
                m * 1e3
            );
        }
    }
}
