//! Does the network hang a mug turned over because of what its cameras see? For each test scene,
//! the shipped weights predict K = 16 placements from the episode's observed mug cloud (the
//! cameras' view) and again from a cloud of the same size sampled uniformly from the mug's whole
//! surface in the same pose (as training clouds are sampled, without their occlusion), with the
//! same anchor cloud and seed. Printed per mug pose: the share of samples more than 90° from
//! every target (turned over), for each of the two clouds.
//!
//! `cargo run --release --example turned_views -- RACKS EPISODES [SEED]` (test split, shipped
//! weights; the `arbitrary` rows are the control).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use taxposed::episode::{Cloud, Observation};
use taxposed::geometry::pose_error::pose_error;
use taxposed::infer::Predictor;
use taxposed::sim::clouds::sample_surface;
use taxposed::sim::episode_gen::episode_rng;
use taxposed::sim::scene::Scene;
use taxposed::sim::{episode_with_mug, MugPose, Split};

/// Of `observation`'s K = 16 predictions, how many are more than 90° from every target.
fn turned(
    predictor: &Predictor,
    observation: &Observation,
    targets: &[taxposed::episode::Target],
    seed: u64,
) -> anyhow::Result<usize> {
    let p = predictor.predict(observation, 16, seed)?;
    Ok(p.samples
        .iter()
        .filter(|s| {
            targets
                .iter()
                .all(|t| pose_error(&s.transform, &t.transform).rotation_deg > 90.0)
        })
        .count())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let racks: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(2);
    let episodes: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let seed0: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1000);
    let predictor = Predictor::load(&Predictor::default_weights())?;
    for pose in [MugPose::Upright, MugPose::Arbitrary] {
        let (mut views, mut surfaces, mut total, mut scenes) = (0, 0, 0, 0);
        for i in 0..episodes {
            let seed = seed0 + i;
            let ep = episode_with_mug(racks, seed, Split::Test, pose, None)?;
            let mut rng = episode_rng(racks, seed, Split::Test);
            let scene = Scene::generate_with_mug(&mut rng, racks, None)?;
            let hangs = scene.hangs();
            // The observed pose of the mug, from the first target; it must agree with the
            // second (a redrawn scene would not).
            let world_from_observed = ep.targets[0].transform.inverse() * hangs[0].world_from_mug;
            let check = hangs[hangs.len() - 1].world_from_mug * world_from_observed.inverse();
            let last = &ep.targets[ep.targets.len() - 1].transform;
            if (check.translation.vector - last.translation.vector).norm() > 1e-6 {
                continue;
            }
            let mesh = scene.mug.mesh.transformed(&world_from_observed);
            let mut sample_rng = ChaCha8Rng::seed_from_u64(seed);
            let whole = sample_surface(&mesh, ep.observation.action.len(), &mut sample_rng);
            let surface = Observation {
                action: Cloud::from_points(whole.iter().map(|s| s.point_m.cast::<f32>()).collect()),
                anchor: ep.observation.anchor.clone(),
            };
            views += turned(&predictor, &ep.observation, &ep.targets, seed)?;
            surfaces += turned(&predictor, &surface, &ep.targets, seed)?;
            total += 16;
            scenes += 1;
        }
        println!(
            "{} mug, {racks} racks, {scenes} scenes, {total} samples: turned over from the \
             cameras' cloud {:.3}, from the whole-surface cloud {:.3}",
            pose.as_str(),
            views as f64 / total as f64,
            surfaces as f64 / total as f64
        );
    }
    Ok(())
}
