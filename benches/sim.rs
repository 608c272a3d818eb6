//! Sim numbers: the oracle's confusion table on generated scenes, and timings on one core.
//!
//! `cargo bench --bench sim -- [--scenes N] [--racks R] [--seed S]` (defaults: 200 scenes, racks
//! cycling 1..=3, seed 0). Scenes come straight from the generator (not filtered by the oracle),
//! so the ground-truth row is an honest check of the geometry.

mod common;

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use taxposed::episode::MeshObject;
use taxposed::sim::augment::random_direction;
use taxposed::sim::episode_gen::episode_rng;
use taxposed::sim::scene::Scene;
use taxposed::sim::training::{random_action_motion, random_rotation};
use taxposed::sim::{training_sample, Oracle, SampleOptions, Split};

struct Row {
    total: usize,
    success: usize,
    reasons: BTreeMap<&'static str, usize>,
}

impl Row {
    fn new() -> Self {
        Self {
            total: 0,
            success: 0,
            reasons: BTreeMap::new(),
        }
    }
}

fn main() {
    let flags = common::Flags::from_env();
    let get = |flag: &str, default: u64| flags.get(flag, default);
    let scenes = get("--scenes", 200) as usize;
    println!("sim bench, built from {}", env!("CARGO_MANIFEST_DIR"));
    let fixed_racks = get("--racks", 0) as usize;
    let seed = get("--seed", 0);

    let kinds = [
        "ground truth",
        "moved 5 cm",
        "turned 30° (horizontal axis)",
        "uniform random pose",
    ];
    let mut rows: Vec<Row> = kinds.iter().map(|_| Row::new()).collect();
    let mut check_ms: Vec<f64> = Vec::new();
    let mut kind_ms: Vec<Vec<f64>> = kinds.iter().map(|_| Vec::new()).collect();
    let mut gt_moved_m: Vec<f64> = Vec::new();
    let mut build_ms: Vec<f64> = Vec::new();
    for s in 0..scenes {
        let racks = if fixed_racks > 0 {
            fixed_racks
        } else {
            1 + s % 3
        };
        let mut rng = episode_rng(racks, seed + s as u64, Split::Test);
        let scene = match Scene::generate(&mut rng, racks) {
            Ok(scene) => scene,
            Err(e) => {
                eprintln!("scene {s}: {e}");
                continue;
            }
        };
        let hangs = scene.hangs();
        // The observation pose: any pose works for the oracle; use a random one.
        let com = hangs[0].world_from_mug * scene.mug.center_of_mass_m;
        let observed = random_action_motion(&mut rng, &com, 0.5) * hangs[0].world_from_mug;
        let action = vec![scene
            .mug
            .mesh
            .transformed(&observed)
            .to_episode_mesh(MeshObject::Action, "mug")];
        let anchor: Vec<_> = scene
            .rack_meshes()
            .iter()
            .map(|(n, m)| m.to_episode_mesh(MeshObject::Anchor, n))
            .collect();
        let t = Instant::now();
        let oracle = Oracle::new(&action, &anchor).expect("oracle");
        build_ms.push(t.elapsed().as_secs_f64() * 1e3);
        for hang in &hangs {
            let placed = hang.world_from_mug;
            let com_placed = placed * scene.mug.center_of_mass_m;
            let moved = Isometry3::from_parts(
                Translation3::from(random_direction(&mut rng) * 0.05),
                UnitQuaternion::identity(),
            ) * placed;
            let axis_angle = rng.random_range(0.0..std::f64::consts::TAU);
            let axis = Vector3::new(axis_angle.cos(), axis_angle.sin(), 0.0);
            let turned = Isometry3::translation(com_placed.x, com_placed.y, com_placed.z)
                * Isometry3::rotation(axis * 30f64.to_radians())
                * Isometry3::translation(-com_placed.x, -com_placed.y, -com_placed.z)
                * placed;
            let centre = scene.centre_m();
            let random_pose = Isometry3::from_parts(
                Translation3::new(
                    centre.x + rng.random_range(-0.4..0.4),
                    centre.y + rng.random_range(-0.4..0.4),
                    rng.random_range(0.05..0.45),
                ),
                random_rotation(&mut rng),
            );
            for (k, world_from_mug) in [placed, moved, turned, random_pose].iter().enumerate() {
                let t = Instant::now();
                let (outcome, end) =
                    oracle.check_with_end_pose(&(world_from_mug * observed.inverse()));
                let ms = t.elapsed().as_secs_f64() * 1e3;
                check_ms.push(ms);
                kind_ms[k].push(ms);
                if k == 0 {
                    if let Some(end) = end {
                        let start = world_from_mug * scene.mug.center_of_mass_m;
                        let stop = end * observed * scene.mug.center_of_mass_m;
                        gt_moved_m.push((stop - start).norm());
                    }
                }
                let row = &mut rows[k];
                row.total += 1;
                if outcome.success {
                    row.success += 1;
                } else if let Some(f) = outcome.failure {
                    *row.reasons.entry(f.as_str()).or_default() += 1;
                }
            }
        }
    }
    println!("oracle confusion table ({scenes} scenes, every peg of every rack):");
    println!(
        "{:<30} {:>6} {:>9} {:>9} {:>6} {:>11} {:>18}",
        "placement", "n", "success", "collision", "fell", "missed_peg", "wrong_orientation"
    );
    for (kind, row) in kinds.iter().zip(&rows) {
        let r = |k: &str| row.reasons.get(k).copied().unwrap_or(0);
        println!(
            "{:<30} {:>6} {:>8.1}% {:>9} {:>6} {:>11} {:>18}",
            kind,
            row.total,
            100.0 * row.success as f64 / row.total.max(1) as f64,
            r("collision"),
            r("fell"),
            r("missed_peg"),
            r("wrong_orientation")
        );
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        let n = v.len().max(1);
        (
            v.iter().sum::<f64>() / n as f64,
            v[n / 2],
            v[(n * 95 / 100).min(n - 1)],
            v[n - 1],
        )
    };
    let (mean, median, p95, max) = stats(&mut check_ms);
    println!("oracle check: mean {mean:.1} ms, median {median:.1} ms, p95 {p95:.1} ms, max {max:.1} ms (one core)");
    for (kind, v) in kinds.iter().zip(kind_ms.iter_mut()) {
        let (mean, median, p95, max) = stats(v);
        println!("  {kind:<30} mean {mean:.1} ms, median {median:.1} ms, p95 {p95:.1} ms, max {max:.1} ms");
    }
    let (mean, median, p95, max) = stats(&mut gt_moved_m);
    println!(
        "ground truth: the mug's centre of mass moved mean {:.1} mm, median {:.1} mm, p95 {:.1} mm, max {:.1} mm while settling",
        mean * 1e3, median * 1e3, p95 * 1e3, max * 1e3
    );
    let (mean, median, p95, max) = stats(&mut build_ms);
    println!(
        "oracle build: mean {mean:.1} ms, median {median:.1} ms, p95 {p95:.1} ms, max {max:.1} ms"
    );

    // Training samples, one core.
    for racks in [1usize, 2, 3] {
        let opts = SampleOptions {
            racks,
            points_action: 1024,
            points_anchor: 1024,
            augment: true,
            mug_pose: Default::default(),
            max_tilt_rad: None,
            crop: None,
            camera_view_share: 0.0,
            camera_upright_share: 0.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut times = Vec::new();
        for _ in 0..50 {
            let t = Instant::now();
            let sample = training_sample(&mut rng, &opts);
            times.push(t.elapsed().as_secs_f64() * 1e3);
            assert_eq!(sample.observation.action.len(), 1024);
        }
        let (mean, median, p95, max) = stats(&mut times);
        println!(
            "training_sample ({racks} racks, 1024+1024 points, augment): mean {mean:.1} ms, median {median:.1} ms, p95 {p95:.1} ms, max {max:.1} ms"
        );
    }
}
