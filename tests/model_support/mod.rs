//! Synthetic clouds for the model tests: a small "mug" (points on a box surface) and a
//! larger "rack".

#![allow(dead_code)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use taxposed::episode::{Cloud, Observation};

/// `n` points on the surface of a box with half extents `h` centred at `c`.
pub fn box_cloud(rng: &mut ChaCha8Rng, n: usize, h: [f32; 3], c: [f32; 3]) -> Cloud {
    let pts = (0..n)
        .map(|_| {
            let mut p = [0.0f32; 3];
            for (i, v) in p.iter_mut().enumerate() {
                *v = rng.random_range(-h[i]..h[i]);
            }
            let face = rng.random_range(0..3usize);
            p[face] = if rng.random::<bool>() {
                h[face]
            } else {
                -h[face]
            };
            Point3::new(p[0] + c[0], p[1] + c[1], p[2] + c[2])
        })
        .collect();
    Cloud::from_points(pts)
}

/// A random observation: a mug-sized action box and a rack-sized anchor box, 0.5 m apart.
pub fn observation(seed: u64, n_action: usize, n_anchor: usize) -> Observation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Observation {
        action: box_cloud(&mut rng, n_action, [0.04, 0.05, 0.06], [0.5, 0.1, 0.05]),
        anchor: box_cloud(&mut rng, n_anchor, [0.05, 0.05, 0.2], [0.0, 0.0, 0.2]),
    }
}

/// A fixed cross-pose (rotation and translation of a few decimetres).
pub fn known_pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(-0.45, -0.05, 0.2),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 0.9),
    )
}

/// Max absolute difference of two isometries' homogeneous matrices.
pub fn iso_diff(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}

/// A random rigid motion: a uniform rotation and a shift of up to ±0.5 m per axis.
pub fn random_rigid(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let q = nalgebra::Vector4::from_fn(|_, _| {
        // Box–Muller: a normal 4-vector gives a uniform rotation.
        let u1: f64 = rng.random_range(1e-12..1.0);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    });
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
    let t = nalgebra::Vector3::from_fn(|_, _| rng.random_range(-0.5..0.5));
    Isometry3::from_parts(Translation3::from(t), rot)
}
