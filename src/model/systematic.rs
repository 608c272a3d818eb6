//! K draws from a categorical p(z|X) by systematic sampling over the cloud's parts, instead of K
//! independent draws: the same distribution for every single draw, with the K draws spread over
//! the parts in proportion to their mass (Kitagawa 1996's systematic resampling, run over the
//! points ordered part by part).
//!
//! The points are ordered by part (each part's points together, in index order) and the K
//! positions `u + j/K` (one uniform `u` in `[0, 1/K)`) are read off the cumulative mass in that
//! order. A part holding mass m then gets ⌊mK⌋ or ⌈mK⌉ of the K draws, where K independent
//! draws miss it with probability (1 − m)^K (0.012 for m = 0.24 and K = 16). The K draws are
//! then put in a random order, so each one, the first included, is distributed exactly as
//! p(z|X): a random position `u + J/K`, J uniform in 0..K, is uniform in [0, 1).

use rand::seq::SliceRandom;
use rand::Rng;

/// `samples_k` point indices drawn from `softmax(logits)` (`[N]` logits, one per point) by
/// systematic sampling over the parts `part` (`[N]`, the part of each point, as
/// [`crate::geometry::cloud_parts::parts`] labels them), in a random order. Deterministic for
/// the state of `rng`. Panics if `part` and `logits` differ in length; an empty `logits` gives
/// no draws.
pub fn systematic_draws(
    logits: &[f32],
    part: &[usize],
    samples_k: usize,
    rng: &mut impl Rng,
) -> Vec<usize> {
    assert_eq!(logits.len(), part.len(), "one part per logit");
    if logits.is_empty() || samples_k == 0 {
        return Vec::new();
    }
    let mut order: Vec<usize> = (0..logits.len()).collect();
    // Stable: within a part, the points stay in index order.
    order.sort_by_key(|&i| part[i]);
    let top = logits
        .iter()
        .map(|&l| l as f64)
        .fold(f64::NEG_INFINITY, f64::max);
    let weight: Vec<f64> = order
        .iter()
        .map(|&i| (logits[i] as f64 - top).exp())
        .collect();
    let total: f64 = weight.iter().sum();
    // The last point with mass: where rounding leaves a position past the cumulative sum.
    let last = weight.iter().rposition(|&w| w > 0.0).unwrap_or(0);
    let u = rng.random::<f64>() / samples_k as f64;
    let mut draws = Vec::with_capacity(samples_k);
    let (mut at, mut cumulative) = (0usize, weight[0] / total);
    for j in 0..samples_k {
        let position = u + j as f64 / samples_k as f64;
        while cumulative <= position && at < last {
            at += 1;
            cumulative += weight[at] / total;
        }
        draws.push(order[at]);
    }
    draws.shuffle(rng);
    draws
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn logits_of(probs: &[f64]) -> Vec<f32> {
        probs.iter().map(|p| p.ln() as f32).collect()
    }

    #[test]
    fn every_part_gets_the_floor_or_ceiling_of_its_share() {
        // Three parts of mass 0.5 / 0.26 / 0.24, their points interleaved in index order.
        let probs = [0.25, 0.13, 0.12, 0.25, 0.13, 0.12];
        let part = [0, 1, 2, 0, 1, 2];
        let logits = logits_of(&probs);
        for seed in 0..200 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let draws = systematic_draws(&logits, &part, 16, &mut rng);
            assert_eq!(draws.len(), 16);
            let per_part = |p: usize| draws.iter().filter(|&&i| part[i] == p).count();
            assert_eq!(per_part(0), 8, "seed {seed}");
            assert!((4..=5).contains(&per_part(1)), "seed {seed}: {draws:?}");
            assert!((3..=4).contains(&per_part(2)), "seed {seed}: {draws:?}");
        }
    }

    #[test]
    fn each_draw_follows_the_distribution() {
        // The first draw (what place@1 executes) and the draws pooled, over 20000 seeds: the
        // frequencies match the probabilities to within 4 standard errors.
        let probs = [0.5, 0.3, 0.15, 0.05];
        let part = [0, 1, 0, 2];
        let logits = logits_of(&probs);
        let seeds = 20_000;
        let mut first = [0usize; 4];
        let mut pooled = [0usize; 4];
        for seed in 0..seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let draws = systematic_draws(&logits, &part, 3, &mut rng);
            first[draws[0]] += 1;
            draws.iter().for_each(|&i| pooled[i] += 1);
        }
        for (i, &p) in probs.iter().enumerate() {
            let se = (p * (1.0 - p) / seeds as f64).sqrt();
            let f = first[i] as f64 / seeds as f64;
            assert!(
                (f - p).abs() < 4.0 * se,
                "first draw, point {i}: {f} against {p}"
            );
            let f = pooled[i] as f64 / (3 * seeds) as f64;
            assert!(
                (f - p).abs() < 4.0 * se,
                "pooled, point {i}: {f} against {p}"
            );
        }
    }

    #[test]
    fn points_without_mass_are_never_drawn() {
        let logits = [
            f32::NEG_INFINITY,
            0.0,
            f32::NEG_INFINITY,
            0.0,
            f32::NEG_INFINITY,
        ];
        let part = [0, 0, 1, 1, 2];
        for seed in 0..100 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let draws = systematic_draws(&logits, &part, 7, &mut rng);
            assert!(draws.iter().all(|&i| i == 1 || i == 3), "{draws:?}");
        }
    }

    #[test]
    fn one_draw_and_none() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(systematic_draws(&[0.5], &[0], 1, &mut rng), vec![0]);
        assert!(systematic_draws(&[], &[], 4, &mut rng).is_empty());
        assert!(systematic_draws(&[0.0, 1.0], &[0, 1], 0, &mut rng).is_empty());
    }
}
