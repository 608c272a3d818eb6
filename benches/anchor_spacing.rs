//! How dense the network sees the anchor: the farthest-point-sampling radius of the observed
//! anchor cloud at the shipped model's `points_anchor`, per rack count, and how many points the
//! spacing-based sampler (`anchor_spacing_m`) takes per rack count at the 2-rack median.
//!
//! `cargo bench --bench anchor_spacing -- [--scenes N] [--seed S] [--points M]` (defaults: 100
//! scenes per rack count, seed 5000 (apart from the test scenes 1000+ and the validation scenes
//! 2000+), M = the shipped configuration's `points_anchor`). Scenes are `episode_for(racks,
//! seed + i, Split::Test)`, the distribution `eval` draws from. Not a timing.

mod common;

use taxposed::geometry::farthest_point::{farthest_point_indices_spaced, farthest_point_radius_m};
use taxposed::infer::Predictor;
use taxposed::model::ModelConfig;
use taxposed::sim::episode_gen::episode_for;
use taxposed::sim::Split;

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let flags = common::Flags::from_env();
    let scenes = flags.get("--scenes", 100) as usize;
    let seed = flags.get("--seed", 5000);
    // The shipped configuration (the `cpu-equi` preset where no weights are shipped), with
    // `--points` as its `points_anchor`.
    let mut config = Predictor::load(&Predictor::default_weights())
        .map(|p| p.config().clone())
        .unwrap_or_else(|_| ModelConfig::cpu_equi());
    config.points_anchor = flags.get("--points", config.points_anchor as u64) as usize;
    let (points, range) = (config.points_anchor, config.anchor_points_range());
    println!(
        "anchor spacing bench: FPS radius of the observed anchor at {points} points, {scenes} scenes per rack count from seed {seed}"
    );
    let clouds: Vec<Vec<Vec<nalgebra::Point3<f32>>>> = (1..=3)
        .map(|racks| {
            (0..scenes as u64)
                .map(|i| {
                    episode_for(racks, seed + i, Split::Test)
                        .expect("a sim episode")
                        .observation
                        .anchor
                        .points_m
                })
                .collect()
        })
        .collect();
    let mut median_2 = 0.0;
    for (r, per_rack) in clouds.iter().enumerate() {
        let mut radii: Vec<f64> = per_rack
            .iter()
            .map(|c| farthest_point_radius_m(c, points) as f64)
            .collect();
        radii.sort_by(f64::total_cmp);
        let (q1, q2, q3) = (
            quantile(&radii, 0.25),
            quantile(&radii, 0.5),
            quantile(&radii, 0.75),
        );
        if r == 1 {
            median_2 = q2;
        }
        println!(
            "{} racks: radius at {points} points, quartiles {:.4} / {:.4} / {:.4} m",
            r + 1,
            q1,
            q2,
            q3
        );
    }
    println!("2-rack median: {median_2:.4} m (points taken within {range:?} at that spacing:)");
    for (r, per_rack) in clouds.iter().enumerate() {
        let mut counts: Vec<f64> = per_rack
            .iter()
            .map(|c| {
                farthest_point_indices_spaced(c, median_2 as f32, range.0, range.1).len() as f64
            })
            .collect();
        counts.sort_by(f64::total_cmp);
        println!(
            "{} racks: points taken, quartiles {} / {} / {}",
            r + 1,
            quantile(&counts, 0.25),
            quantile(&counts, 0.5),
            quantile(&counts, 0.75)
        );
    }
}
