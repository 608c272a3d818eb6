//! K draws from a categorical p(z|X) spread over the cloud's parts, instead of K independent
//! draws: the same distribution for every single draw, with the K draws shared out over the
//! parts in proportion to their mass (Kitagawa 1996's systematic resampling).
//!
//! The points are ordered by part (each part's points together, in index order) and the K
//! positions `u + j/K` (one uniform `u` in `[0, 1/K)`) are read off the cumulative mass in that
//! order. A part holding mass m then gets ⌊mK⌋ or ⌈mK⌉ of the K draws, where K independent
//! draws miss it with probability (1 − m)^K (0.012 for m = 0.24 and K = 16). Two ways:
//! - [`systematic_draws`] takes the point under each position, so the draws spread within a part
//!   too;
//! - [`per_part_draws`] takes only the part from each position and draws the point within it
//!   independently, so a part's likeliest points repeat as under independent draws (fewer
//!   distinct points, each decoded once).
//!
//! Either way the K draws are then put in a random order, so each one, the first included, is
//! distributed exactly as p(z|X): a random position `u + J/K`, J uniform in 0..K, is uniform in
//! [0, 1).

use rand::seq::SliceRandom;
use rand::Rng;

/// The points in part order (each part's points together, in index order), their unnormalised
/// weights `exp(l - max l)` in that order, and the weights' sum.
fn part_ordered(logits: &[f32], part: &[usize]) -> (Vec<usize>, Vec<f64>, f64) {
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
    let total = weight.iter().sum();
    (order, weight, total)
}

/// For increasing `positions` in `[0, total)`: the index into `weight` whose cumulative
/// interval holds each, never one without weight (a position past the sum, by rounding, takes
/// the last one with weight).
fn read_off(weight: &[f64], positions: impl Iterator<Item = f64>) -> Vec<usize> {
    let last = weight.iter().rposition(|&w| w > 0.0).unwrap_or(0);
    let (mut at, mut cumulative) = (0usize, weight[0]);
    positions
        .map(|position| {
            while cumulative <= position && at < last {
                at += 1;
                cumulative += weight[at];
            }
            at
        })
        .collect()
}

/// `samples_k` point indices drawn from `softmax(logits)` (`[N]` logits, one per point) by
/// systematic sampling over the parts `part` (`[N]`, the part of each point, as
/// [`crate::geometry::cloud_parts::parts`] labels them): the K positions are read off the
/// cumulative mass of the points in part order, so they also spread within a part. In a random
/// order; deterministic for the state of `rng`. Panics if `part` and `logits` differ in length;
/// an empty `logits` gives no draws.
pub fn systematic_draws<R: Rng>(
    logits: &[f32],
    part: &[usize],
    samples_k: usize,
    rng: &mut R,
) -> Vec<usize> {
    over_parts(
        logits,
        part,
        samples_k,
        rng,
        |order, weight, positions, _| {
            read_off(weight, positions.into_iter())
                .into_iter()
                .map(|at| order[at])
                .collect()
        },
    )
}

/// `samples_k` point indices drawn from `softmax(logits)` with the number of draws per part
/// made systematically (a part of mass m gets ⌊mK⌋ or ⌈mK⌉, as [`systematic_draws`]) and
/// each draw independent within its part (from p(z|X) restricted to the part), so a part's
/// draws repeat its likeliest points as independent draws would. Each draw, in the random order
/// returned, is still distributed as `softmax(logits)`. Same arguments as
/// [`systematic_draws`].
pub fn per_part_draws<R: Rng>(
    logits: &[f32],
    part: &[usize],
    samples_k: usize,
    rng: &mut R,
) -> Vec<usize> {
    over_parts(
        logits,
        part,
        samples_k,
        rng,
        |order, weight, positions, rng| {
            // Each part's slice of `order` and its mass, in part order.
            let mut slices: Vec<(usize, usize, f64)> = Vec::new();
            for (at, &i) in order.iter().enumerate() {
                match slices.last_mut() {
                    Some((start, end, mass)) if part[order[*start]] == part[i] => {
                        *end = at + 1;
                        *mass += weight[at];
                    }
                    _ => slices.push((at, at + 1, weight[at])),
                }
            }
            let masses: Vec<f64> = slices.iter().map(|s| s.2).collect();
            read_off(&masses, positions.into_iter())
                .into_iter()
                .map(|p| {
                    let (start, end, mass) = slices[p];
                    let within = rng.random::<f64>() * mass;
                    let at = read_off(&weight[start..end], std::iter::once(within))[0];
                    order[start + at]
                })
                .collect()
        },
    )
}

/// The frame both ways share: the points in part order with their weights, the K systematic
/// positions (scaled to the weights' sum), `pick` turning them into K point indices, and the
/// shuffle.
fn over_parts<R: Rng>(
    logits: &[f32],
    part: &[usize],
    samples_k: usize,
    rng: &mut R,
    pick: impl FnOnce(&[usize], &[f64], Vec<f64>, &mut R) -> Vec<usize>,
) -> Vec<usize> {
    assert_eq!(logits.len(), part.len(), "one part per logit");
    if logits.is_empty() || samples_k == 0 {
        return Vec::new();
    }
    let (order, weight, total) = part_ordered(logits, part);
    let u = rng.random::<f64>() / samples_k as f64;
    let positions = (0..samples_k)
        .map(|j| (u + j as f64 / samples_k as f64) * total)
        .collect();
    let mut draws = pick(&order, &weight, positions, rng);
    draws.shuffle(rng);
    draws
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    type Draws = fn(&[f32], &[usize], usize, &mut ChaCha8Rng) -> Vec<usize>;

    /// Both ways of drawing, by name.
    const BOTH: [(&str, Draws); 2] = [
        ("systematic", |l, p, k, r| systematic_draws(l, p, k, r)),
        ("per part", |l, p, k, r| per_part_draws(l, p, k, r)),
    ];

    fn logits_of(probs: &[f64]) -> Vec<f32> {
        probs.iter().map(|p| p.ln() as f32).collect()
    }

    #[test]
    fn every_part_gets_the_floor_or_ceiling_of_its_share() {
        // Three parts of mass 0.5 / 0.26 / 0.24, their points interleaved in index order.
        let probs = [0.25, 0.13, 0.12, 0.25, 0.13, 0.12];
        let part = [0, 1, 2, 0, 1, 2];
        let logits = logits_of(&probs);
        for (name, draw) in BOTH {
            for seed in 0..200 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let draws = draw(&logits, &part, 16, &mut rng);
                assert_eq!(draws.len(), 16);
                let per_part = |p: usize| draws.iter().filter(|&&i| part[i] == p).count();
                assert_eq!(per_part(0), 8, "{name}, seed {seed}");
                assert!(
                    (4..=5).contains(&per_part(1)),
                    "{name}, seed {seed}: {draws:?}"
                );
                assert!(
                    (3..=4).contains(&per_part(2)),
                    "{name}, seed {seed}: {draws:?}"
                );
            }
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
        for (name, draw) in BOTH {
            let mut first = [0usize; 4];
            let mut pooled = [0usize; 4];
            for seed in 0..seeds {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let draws = draw(&logits, &part, 3, &mut rng);
                first[draws[0]] += 1;
                draws.iter().for_each(|&i| pooled[i] += 1);
            }
            for (i, &p) in probs.iter().enumerate() {
                let se = (p * (1.0 - p) / seeds as f64).sqrt();
                let f = first[i] as f64 / seeds as f64;
                assert!(
                    (f - p).abs() < 4.0 * se,
                    "{name}, first draw, point {i}: {f} against {p}"
                );
                let f = pooled[i] as f64 / (3 * seeds) as f64;
                assert!(
                    (f - p).abs() < 4.0 * se,
                    "{name}, pooled, point {i}: {f} against {p}"
                );
            }
        }
    }

    #[test]
    fn per_part_draws_repeat_a_parts_likeliest_points() {
        // One part: a point of mass 1/2 and eight of 1/16. Systematic positions put exactly one
        // draw on each small point (9 distinct points of 16); draws independent within the
        // part repeat as independent draws do: 1 + 8 (1 - (15/16)^16) = 6.15 distinct points
        // on average.
        let mut probs = vec![0.5];
        probs.extend([0.0625; 8]);
        let part = vec![0; 9];
        let logits = logits_of(&probs);
        let distinct = |draw: Draws| -> f64 {
            (0..500u64)
                .map(|seed| {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    let mut d = draw(&logits, &part, 16, &mut rng);
                    d.sort_unstable();
                    d.dedup();
                    d.len() as f64
                })
                .sum::<f64>()
                / 500.0
        };
        let (systematic, per_part) = (distinct(BOTH[0].1), distinct(BOTH[1].1));
        assert!(systematic > 8.9, "{systematic}");
        assert!((per_part - 6.15).abs() < 0.2, "{per_part}");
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
        for (name, draw) in BOTH {
            for seed in 0..100 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let draws = draw(&logits, &part, 7, &mut rng);
                assert!(draws.iter().all(|&i| i == 1 || i == 3), "{name}: {draws:?}");
            }
        }
    }

    #[test]
    fn one_draw_and_none() {
        for (name, draw) in BOTH {
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            assert_eq!(draw(&[0.5], &[0], 1, &mut rng), vec![0], "{name}");
            assert!(draw(&[], &[], 4, &mut rng).is_empty(), "{name}");
            assert!(draw(&[0.0, 1.0], &[0, 1], 0, &mut rng).is_empty(), "{name}");
        }
    }
}
