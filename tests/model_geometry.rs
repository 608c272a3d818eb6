//! Geometric properties: translation equivariance of the predictor, invariance of the distance
//! feature, and the differentiable Procrustes (exact forward, gradient against finite
//! differences, zero weights, reflections).

mod model_support;

use burn::prelude::*;
use model_support::{iso_diff, known_pose, observation};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use taxposed::geometry::procrustes as host;
use taxposed::infer::Predictor;
use taxposed::model::distance::distance_feature;
use taxposed::model::layers::{float_tensor, to_host};
use taxposed::model::procrustes::{dual_flow_procrustes, rotation_from_covariance};
use taxposed::model::{ModelConfig, Variant};

#[test]
fn moving_both_clouds_conjugates_every_cross_pose() {
    let obs = observation(21, 80, 100);
    let v = Vector3::new(0.7, -1.3, 0.4);
    let moved = Isometry3::from_parts(Translation3::from(v), UnitQuaternion::identity());
    let shifted = taxposed::episode::Observation {
        action: obs.action.transformed(&moved),
        anchor: obs.anchor.transformed(&moved),
    };
    for variant in [Variant::LearnedPrior, Variant::TaxPose] {
        let p = Predictor::from_config(&ModelConfig::tiny().with_variant_set(variant), 9);
        let a = p.predict(&obs, 4, 3).unwrap();
        let b = p.predict(&shifted, 4, 3).unwrap();
        for (sa, sb) in a.samples.iter().zip(&b.samples) {
            assert_eq!(
                (sa.action_index, sa.anchor_index),
                (sb.action_index, sb.anchor_index),
                "same latent draws"
            );
            let expect = moved * sa.transform * moved.inverse();
            let d = iso_diff(&expect, &sb.transform);
            assert!(d < 2e-4, "{variant:?}: Tr(v)·T·Tr(−v) differs by {d}");
        }
    }
}

#[test]
fn distance_features_are_unchanged_by_a_rigid_motion() {
    let dev = Device::flex();
    let obs = observation(5, 64, 64);
    let motion = known_pose();
    let pts: Vec<Point3<f32>> = obs.action.points_m.clone();
    let moved: Vec<Point3<f32>> = obs.action.transformed(&motion).points_m;
    let flat = |p: &[Point3<f32>]| p.iter().flat_map(|q| [q.x, q.y, q.z]).collect::<Vec<f32>>();
    for sel in [0usize, 17, 63] {
        let f = |p: &[Point3<f32>]| {
            let t = float_tensor(flat(p), [1, 64, 3], &dev);
            let l = t.clone().narrow(1, sel, 1);
            to_host(distance_feature(t, l))
        };
        let (d0, d1) = (f(&pts), f(&moved));
        assert_eq!(d0[sel], 0.0);
        for (a, b) in d0.iter().zip(&d1) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }
}

#[test]
fn distance_gradient_at_the_selected_point_is_finite() {
    let dev = Device::flex().autodiff();
    let obs = observation(6, 16, 16);
    let flat: Vec<f32> = obs
        .action
        .points_m
        .iter()
        .flat_map(|q| [q.x, q.y, q.z])
        .collect();
    let pts = float_tensor(flat, [1, 16, 3], &dev).require_grad();
    let latent = pts.clone().narrow(1, 4, 1);
    let loss = distance_feature(pts.clone(), latent).sum();
    let grads = loss.backward();
    let g = to_host(pts.grad(&grads).expect("gradient"));
    assert!(g.iter().all(|v| v.is_finite()), "{g:?}");
    assert!(g.iter().any(|v| *v != 0.0));
}

fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Point3<f64>> {
    (0..n)
        .map(|_| {
            Point3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            )
        })
        .collect()
}

fn flat32(p: &[Point3<f64>]) -> Vec<f32> {
    p.iter()
        .flat_map(|q| [q.x as f32, q.y as f32, q.z as f32])
        .collect()
}

struct DualCase {
    action: Vec<Point3<f64>>,
    flow_a: Vec<Point3<f64>>,
    w_a: Vec<f64>,
    anchor: Vec<Point3<f64>>,
    flow_b: Vec<Point3<f64>>,
    w_b: Vec<f64>,
}

fn dual_case(seed: u64, n: usize, m: usize, zero_half: bool, noise: f64) -> DualCase {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = known_pose();
    let action = random_points(&mut rng, n);
    let anchor = random_points(&mut rng, m);
    let mut w_a: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..1.0)).collect();
    let mut w_b: Vec<f64> = (0..m).map(|_| rng.random_range(0.2..1.0)).collect();
    let flow_a: Vec<Point3<f64>> = action
        .iter()
        .map(|p| {
            Point3::from(
                t * p - p
                    + Vector3::new(
                        rng.random_range(-noise..=noise),
                        0.0,
                        rng.random_range(-noise..=noise),
                    ),
            )
        })
        .collect();
    let flow_b: Vec<Point3<f64>> = anchor
        .iter()
        .map(|q| {
            Point3::from(
                t.inverse() * q - q + Vector3::new(0.0, rng.random_range(-noise..=noise), 0.0),
            )
        })
        .collect();
    let mut flow_a = flow_a;
    let mut flow_b = flow_b;
    if zero_half {
        // Half the pairs at weight 0, and those pairs corrupted: they must not matter.
        for i in (0..n).step_by(2) {
            w_a[i] = 0.0;
            flow_a[i] = Point3::new(3.0, -2.0, 1.0);
        }
        for j in (0..m).step_by(2) {
            w_b[j] = 0.0;
            flow_b[j] = Point3::new(-1.0, 4.0, 2.0);
        }
    }
    let sa: f64 = w_a.iter().sum();
    let sb: f64 = w_b.iter().sum();
    w_a.iter_mut().for_each(|w| *w /= sa);
    w_b.iter_mut().for_each(|w| *w /= sb);
    DualCase {
        action,
        flow_a,
        w_a,
        anchor,
        flow_b,
        w_b,
    }
}

fn burn_fit(c: &DualCase, dev: &Device) -> (Vec<f32>, Vec<f32>) {
    let (n, m) = (c.action.len(), c.anchor.len());
    let t = dual_flow_procrustes(
        float_tensor(flat32(&c.action), [1, n, 3], dev),
        float_tensor(flat32(&c.flow_a), [1, n, 3], dev),
        float_tensor(c.w_a.iter().map(|&w| w as f32).collect(), [1, n], dev),
        float_tensor(flat32(&c.anchor), [1, m, 3], dev),
        float_tensor(flat32(&c.flow_b), [1, m, 3], dev),
        float_tensor(c.w_b.iter().map(|&w| w as f32).collect(), [1, m], dev),
    );
    (to_host(t.rotation), to_host(t.translation))
}

fn host_fit(c: &DualCase) -> Isometry3<f64> {
    let tgt: Vec<Point3<f64>> = c
        .action
        .iter()
        .zip(&c.flow_a)
        .map(|(p, f)| p + f.coords)
        .collect();
    let src_b: Vec<Point3<f64>> = c
        .anchor
        .iter()
        .zip(&c.flow_b)
        .map(|(p, f)| p + f.coords)
        .collect();
    host::dual_flow_procrustes(&c.action, &tgt, &c.w_a, &src_b, &c.anchor, &c.w_b)
}

#[test]
fn procrustes_forward_matches_nalgebra_and_recovers_a_known_transform() {
    let dev = Device::flex();
    for (seed, zero_half, noise) in [
        (1, false, 0.0),
        (2, true, 0.0),
        (3, false, 0.02),
        (4, true, 0.03),
    ] {
        let c = dual_case(seed, 60, 50, zero_half, noise);
        let (r, t) = burn_fit(&c, &dev);
        let h = host_fit(&c).to_homogeneous();
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (r[i * 3 + j] as f64 - h[(i, j)]).abs() < 1e-5,
                    "R[{i}{j}] {} vs {}",
                    r[i * 3 + j],
                    h[(i, j)]
                );
            }
            assert!(
                (t[i] as f64 - h[(i, 3)]).abs() < 1e-5,
                "t[{i}] {} vs {}",
                t[i],
                h[(i, 3)]
            );
        }
        if noise == 0.0 {
            assert!(
                iso_diff(&host_fit(&c), &known_pose()) < 1e-9,
                "exact correspondences recover T"
            );
        }
    }
}

#[test]
fn procrustes_returns_a_proper_rotation_for_reflected_correspondences() {
    let dev = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let src = random_points(&mut rng, 40);
    let mut h = [0.0f32; 9];
    for p in &src {
        let q = [-p.x, p.y, p.z];
        let pp = [p.x, p.y, p.z];
        for i in 0..3 {
            for j in 0..3 {
                h[i * 3 + j] += (pp[i] * q[j]) as f32;
            }
        }
    }
    let r = to_host(rotation_from_covariance(float_tensor(
        h.to_vec(),
        [1, 3, 3],
        &dev,
    )));
    let m = nalgebra::Matrix3::from_row_iterator(r.iter().map(|&v| v as f64));
    assert!(
        (m.determinant() - 1.0).abs() < 1e-5,
        "det {}",
        m.determinant()
    );
    assert!((m * m.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-5);
}

#[test]
fn procrustes_gradient_matches_finite_differences() {
    let c = dual_case(5, 12, 10, false, 0.05);
    let (n, m) = (c.action.len(), c.anchor.len());
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let coef_r: Vec<f32> = (0..9).map(|_| rng.random_range(-1.0..1.0)).collect();
    let coef_t: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
    // L(flow_a, w_a) = Σ A ⊙ R + Σ b ⊙ t
    let objective =
        |flow_a: Vec<f32>, w_a: Vec<f32>, dev: &Device| -> (Tensor<1>, Tensor<3>, Tensor<2>) {
            let track = |t: Tensor<3>| {
                if dev.is_autodiff() {
                    t.require_grad()
                } else {
                    t
                }
            };
            let fa = track(float_tensor(flow_a, [1, n, 3], dev));
            let wa = float_tensor(w_a, [1, n], dev);
            let wa = if dev.is_autodiff() {
                wa.require_grad()
            } else {
                wa
            };
            let fit = dual_flow_procrustes(
                float_tensor(flat32(&c.action), [1, n, 3], dev),
                fa.clone(),
                wa.clone(),
                float_tensor(flat32(&c.anchor), [1, m, 3], dev),
                float_tensor(flat32(&c.flow_b), [1, m, 3], dev),
                float_tensor(c.w_b.iter().map(|&w| w as f32).collect(), [1, m], dev),
            );
            let l = (fit.rotation * float_tensor(coef_r.clone(), [1, 3, 3], dev)).sum()
                + (fit.translation * float_tensor(coef_t.clone(), [1, 1, 3], dev)).sum();
            (l, fa, wa)
        };
    let fa0 = flat32(&c.flow_a);
    let wa0: Vec<f32> = c.w_a.iter().map(|&w| w as f32).collect();
    let ad = Device::flex().autodiff();
    let (l, fa, wa) = objective(fa0.clone(), wa0.clone(), &ad);
    let grads = l.backward();
    let g_fa = to_host(fa.grad(&grads).expect("flow gradient"));
    let g_wa = to_host(wa.grad(&grads).expect("weight gradient"));
    let plain = Device::flex();
    let value = |f: Vec<f32>, w: Vec<f32>| to_host(objective(f, w, &plain).0)[0] as f64;
    let eps = 1e-3f32;
    let mut checked = 0;
    for i in (0..n * 3).step_by(5) {
        let (mut p, mut q) = (fa0.clone(), fa0.clone());
        p[i] += eps;
        q[i] -= eps;
        let fd = (value(p, wa0.clone()) - value(q, wa0.clone())) / (2.0 * eps as f64);
        let g = g_fa[i] as f64;
        assert!(
            (fd - g).abs() < 2e-3 + 2e-2 * g.abs(),
            "d/dflow[{i}]: autodiff {g} vs fd {fd}"
        );
        checked += 1;
    }
    for i in (0..n).step_by(3) {
        let (mut p, mut q) = (wa0.clone(), wa0.clone());
        p[i] += eps;
        q[i] -= eps;
        let fd = (value(fa0.clone(), p) - value(fa0.clone(), q)) / (2.0 * eps as f64);
        let g = g_wa[i] as f64;
        assert!(
            (fd - g).abs() < 2e-3 + 2e-2 * g.abs(),
            "d/dw[{i}]: autodiff {g} vs fd {fd}"
        );
        checked += 1;
    }
    assert!(checked > 8);
    assert!(
        g_fa.iter().any(|v| v.abs() > 1e-3),
        "the gradient is not trivially zero"
    );
}
