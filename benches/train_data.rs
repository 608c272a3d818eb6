//! Training data and eval costs on this machine: how fast one producer thread makes training
//! batches, and what a test scene and an oracle check cost (the eval's budget).
//!
//! `cargo bench --bench train_data -- [--batches N] [--batch B] [--points P] [--scenes S]
//! [--camera-views PERCENT]` (defaults: 20 batches of 8 examples, 256 points per object, 2-rack
//! training scenes, no camera-view examples (`train --camera-views`; half of those upright when
//! given); 6 test scenes per rack count 1..=3, 16 oracle checks each at random perturbations of
//! a target).

mod common;

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use taxposed::sim::{episode_for, training_sample, Oracle, SampleOptions, Split};
use taxposed::train::pipeline::{step_rng, time_producer, Pipeline, PipelineConfig};

fn main() {
    let flags = common::Flags::from_env();
    let get = |flag: &str, default: u64| flags.get(flag, default);
    let batches = get("--batches", 20);
    let batch = get("--batch", 8) as usize;
    let points = get("--points", 256) as usize;
    let scenes = get("--scenes", 6);
    let camera_view_share = get("--camera-views", 0).min(100) as f64 / 100.0;
    let opts = SampleOptions {
        racks: 2,
        points_action: points,
        points_anchor: points,
        augment: true,
        mug_pose: Default::default(),
        max_tilt_rad: None,
        crop: None,
        camera_view_share,
        camera_upright_share: 0.5,
    };

    let make = move |_step: u64, rng: &mut taxposed::train::pipeline::StepRng| {
        Ok::<_, String>(
            (0..batch)
                .map(|_| training_sample(rng, &opts))
                .collect::<Vec<_>>(),
        )
    };
    let per_batch_s = time_producer(0, batches, make.clone()).expect("infallible");
    println!(
        "one producer: {:.1} ms per batch of {batch} (2 racks, {points}+{points} points, {:.0}% camera views) = {:.2} batches/s",
        per_batch_s * 1e3,
        camera_view_share * 100.0,
        1.0 / per_batch_s
    );
    let _ = step_rng(0, 0);
    for producers in [1usize, 2] {
        let cfg = PipelineConfig {
            producers,
            queue_batches: 2,
        };
        let mut p = Pipeline::start(1, 0, batches, cfg, make.clone()).expect("pipeline");
        let t0 = Instant::now();
        while let Some(b) = p.next_batch() {
            b.expect("batch");
        }
        let s = p.stats();
        println!(
            "pipeline, {producers} producer(s), consumer doing nothing: {:.2} batches/s (consumer waited on {}/{} batches, {:.2} s)",
            batches as f64 / t0.elapsed().as_secs_f64(),
            s.waited_batches,
            s.batches,
            s.wait_s
        );
    }

    for racks in 1..=3usize {
        let mut gen_ms = Vec::new();
        let mut check_ms = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(racks as u64);
        for i in 0..scenes {
            let t0 = Instant::now();
            let ep = episode_for(racks, 10_000 + i, Split::Test).expect("test scene");
            gen_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let oracle = Oracle::new(&ep.meshes.action, &ep.meshes.anchor).expect("oracle");
            for _ in 0..16 {
                let t = &ep.targets[rng.random_range(0..ep.targets.len())].transform;
                let wiggle = Isometry3::from_parts(
                    Translation3::new(
                        rng.random_range(-0.02..0.02),
                        rng.random_range(-0.02..0.02),
                        rng.random_range(-0.02..0.02),
                    ),
                    UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        rng.random_range(-0.2..0.2),
                    ),
                );
                let t0 = Instant::now();
                let _ = oracle.check(&(wiggle * t));
                check_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        println!(
            "{racks} rack(s): test scene {:.0} ms, oracle check {:.1} ms (means over {} scenes, {} checks)",
            mean(&gen_ms),
            mean(&check_ms),
            gen_ms.len(),
            check_ms.len()
        );
    }
}
