//! Test inputs from a local seeded generator, and a host-side comparison.
//!
//! burn's device RNG (`device.seed` + `Tensor::random`) is one global state, and the test
//! harness runs tests on several threads: two draws after `seed(7)` in one test could differ
//! when another test draws in between. Tests that need the same values twice draw them here.

use crate::model::layers::{float_tensor, to_host};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `dims` values from N(mean, std²) (Box–Muller on ChaCha8 seeded with `seed`), row-major.
pub fn normal<const D: usize>(
    dims: [usize; D],
    mean: f32,
    std: f32,
    seed: u64,
    device: &Device,
) -> Tensor<D> {
    draw(dims, seed, device, |rng| {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]: ln stays finite
        let u2: f64 = rng.random();
        let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        mean + std * z as f32
    })
}

/// `dims` values from U[lo, hi) on ChaCha8 seeded with `seed`, row-major.
pub fn uniform<const D: usize>(
    dims: [usize; D],
    lo: f32,
    hi: f32,
    seed: u64,
    device: &Device,
) -> Tensor<D> {
    draw(dims, seed, device, |rng| rng.random_range(lo..hi))
}

/// A `dims` tensor of `value(rng)` drawn in row-major order from ChaCha8 seeded with `seed`.
fn draw<const D: usize>(
    dims: [usize; D],
    seed: u64,
    device: &Device,
    mut value: impl FnMut(&mut ChaCha8Rng) -> f32,
) -> Tensor<D> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = dims.iter().product();
    let vals = (0..n).map(|_| value(&mut rng)).collect();
    float_tensor(vals, dims, device)
}

/// The largest |a − b| over the elements, read on the host.
pub fn max_abs_diff<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    to_host(a)
        .iter()
        .zip(to_host(b))
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_repeat_for_a_seed_and_have_the_asked_moments() {
        let device = Device::flex();
        let a = to_host(normal([4000], 1.0, 2.0, 9, &device));
        assert_eq!(a, to_host(normal([4000], 1.0, 2.0, 9, &device)));
        assert_ne!(a, to_host(normal([4000], 1.0, 2.0, 10, &device)));
        let mean = a.iter().sum::<f32>() / a.len() as f32;
        let var = a.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / a.len() as f32;
        assert!((mean - 1.0).abs() < 0.1, "{mean}");
        assert!((var.sqrt() - 2.0).abs() < 0.1, "{var}");
        let u = to_host(uniform([1000], -0.5, 0.5, 3, &device));
        assert!(u.iter().all(|x| (-0.5..0.5).contains(x)));
        assert!(u.iter().any(|x| *x > 0.4) && u.iter().any(|x| *x < -0.4));
    }
}
