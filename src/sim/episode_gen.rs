//! Complete sim episodes: a scene, the demo Y (mug hung on one peg, checked by the oracle), the
//! observation X (the same racks, the mug at a random pose), every peg's target, the meshes in
//! the observation pose, and what 4 depth cameras see.

use std::path::PathBuf;

use nalgebra::{Isometry3, Point3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::augment::{add_noise, downsample, NOISE_SIGMA_M};
use super::clouds::{camera_positions, camera_view};
use super::glam_convert::vec_from_point;
use super::mug::Mug;
use super::oracle::Oracle;
use super::scene::{Scene, MAX_RACKS};
use super::surface_mesh::SurfaceMesh;
use super::training::{action_motion, MugPose, MAX_ACTION_OFFSET_M};
use super::SimError;
use crate::episode::{Cloud, Episode, EpisodeKind, MeshObject, Meshes, Observation, Target};

/// Points kept in an episode's mug cloud.
pub const EPISODE_POINTS_ACTION: usize = 1500;
/// Points kept in an episode's rack cloud (all racks).
pub const EPISODE_POINTS_ANCHOR: usize = 2000;
/// Dense surface samples per object before the camera visibility test.
const CAMERA_SAMPLES_MUG: usize = 5000;
const CAMERA_SAMPLES_RACK: usize = 4000;
/// Scenes tried before giving up on a seed.
const ATTEMPTS: usize = 16;

/// Which random stream draws the mugs and racks: training and test episodes never share
/// draws (separate ChaCha8 streams for the same seed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Split {
    /// For training data.
    Train,
    /// For test episodes.
    Test,
}

impl Split {
    /// `train` | `test`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Test => "test",
        }
    }

    fn stream(self) -> u64 {
        match self {
            Self::Train => 1,
            Self::Test => 2,
        }
    }
}

/// The episode's name, e.g. `3racks-0007` (train) or `3racks-test-0007` (test), with an
/// `-upright` suffix when the mug stands upright (`3racks-test-0007-upright`).
pub fn episode_name(racks: usize, seed: u64, split: Split, pose: MugPose) -> String {
    let noun = if racks == 1 { "rack" } else { "racks" };
    let base = match split {
        Split::Train => format!("{racks}{noun}-{seed:04}"),
        Split::Test => format!("{racks}{noun}-test-{seed:04}"),
    };
    match pose {
        MugPose::Arbitrary => base,
        MugPose::Upright => format!("{base}-{}", pose.as_str()),
    }
}

/// The random generator of one episode: seeded by `seed`, on a stream given by the split and
/// the rack count.
pub fn episode_rng(racks: usize, seed: u64, split: Split) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream((split.stream() << 32) | racks as u64);
    rng
}

/// A random observation pose of the mug (by `pose`: a uniform rotation, or upright at a uniform
/// yaw; up to 0.5 m from the demo pose), above the table and clear of the racks' boxes (best
/// effort).
fn observation_pose(
    rng: &mut impl Rng,
    scene: &Scene,
    world_from_mug_demo: &Isometry3<f64>,
    pose: MugPose,
) -> Isometry3<f64> {
    let rack_boxes: Vec<Aabb> = scene
        .rack_meshes()
        .iter()
        .filter_map(|(_, m)| {
            let (lo, hi) = m.aabb_m()?;
            Some(Aabb::new(vec_from_point(&lo), vec_from_point(&hi)))
        })
        .collect();
    let com = world_from_mug_demo * scene.mug.center_of_mass_m;
    let mut fallback = None;
    for _ in 0..200 {
        let motion = action_motion(
            rng,
            pose,
            None,
            world_from_mug_demo,
            &com,
            MAX_ACTION_OFFSET_M,
        );
        let pose = motion * world_from_mug_demo;
        let Some((lo, hi)) = scene.mug.mesh.transformed(&pose).aabb_m() else {
            break;
        };
        if lo.z < 0.002 {
            continue;
        }
        fallback.get_or_insert(pose);
        let b = Aabb::new(vec_from_point(&lo), vec_from_point(&hi));
        if rack_boxes.iter().all(|r| !r.intersects(&b)) {
            return pose;
        }
    }
    fallback.unwrap_or(*world_from_mug_demo)
}

fn cloud(points: &[Point3<f64>], budget: usize, rng: &mut impl Rng) -> Cloud {
    let mut kept = downsample(points, budget.min(points.len()), 1.0, rng);
    add_noise(&mut kept, NOISE_SIGMA_M, rng);
    Cloud::from_points(kept.iter().map(|p| p.cast::<f32>()).collect())
}

/// A complete sim episode with `racks` racks (1 ..= 8), deterministic for
/// (`racks`, `seed`, `split`): X (first frame), demo Y (last frame), every peg's target
/// (`rack{i}/peg{k}`, cross-poses from X_A), meshes of the mug (`mug`) and racks (`rack{i}`) in
/// the observation pose. The demo passes the oracle; scenes whose demo does not are redrawn.
pub fn episode_for(racks: usize, seed: u64, split: Split) -> Result<Episode, SimError> {
    episode_with_pose(racks, seed, split, MugPose::Arbitrary)
}

/// [`episode_for`] with the mug posed in X by `pose`. The scenes (mug and racks) are the same
/// for both poses of one (`racks`, `seed`, `split`); see [`episode_name`] for the name.
pub fn episode_with_pose(
    racks: usize,
    seed: u64,
    split: Split,
    pose: MugPose,
) -> Result<Episode, SimError> {
    episode_with_mug(racks, seed, split, pose, None)
}

/// [`episode_with_pose`] with `mug` in every scene when given (a mesh mug,
/// [`super::mug::Mug::from_mesh`]) in place of a procedural one; the racks and poses are drawn
/// as for a procedural mug. The name gains the mug's (`2racks-test-0000-pybullet_mug`).
pub fn episode_with_mug(
    racks: usize,
    seed: u64,
    split: Split,
    pose: MugPose,
    mug: Option<&Mug>,
) -> Result<Episode, SimError> {
    if racks == 0 || racks > MAX_RACKS {
        return Err(SimError::InvalidParameter(format!(
            "racks must be 1..={MAX_RACKS}, got {racks}"
        )));
    }
    let mut rng = episode_rng(racks, seed, split);
    for _ in 0..ATTEMPTS {
        let scene = Scene::generate_with_mug(&mut rng, racks, mug)?;
        let hangs = scene.hangs();
        let demo = &hangs[rng.random_range(0..hangs.len())];
        let world_from_mug_observed =
            observation_pose(&mut rng, &scene, &demo.world_from_mug, pose);
        let rack_meshes = scene.rack_meshes();
        let mug_observed = scene.mug.mesh.transformed(&world_from_mug_observed);
        let meshes = Meshes {
            action: vec![mug_observed.to_episode_mesh(MeshObject::Action, "mug")],
            anchor: rack_meshes
                .iter()
                .map(|(name, m)| m.to_episode_mesh(MeshObject::Anchor, name))
                .collect(),
        };
        let targets: Vec<Target> = hangs
            .iter()
            .map(|h| Target {
                name: h.name.clone(),
                transform: h.world_from_mug * world_from_mug_observed.inverse(),
            })
            .collect();
        let oracle = Oracle::new(&meshes.action, &meshes.anchor)?;
        let demo_transform = demo.world_from_mug * world_from_mug_observed.inverse();
        if !oracle.check(&demo_transform).success {
            continue;
        }
        let cameras = camera_positions(&scene.centre_m());
        let view = |rng: &mut ChaCha8Rng, mug: SurfaceMesh| {
            let mut objects = vec![mug];
            let mut samples = vec![CAMERA_SAMPLES_MUG];
            for (_, m) in &rack_meshes {
                objects.push(m.clone());
                samples.push(CAMERA_SAMPLES_RACK);
            }
            let seen = camera_view(&objects, &samples, &cameras, rng);
            let racks: Vec<Point3<f64>> = seen[1..].iter().flatten().copied().collect();
            (seen[0].clone(), racks)
        };
        let (demo_mug, demo_racks) =
            view(&mut rng, scene.mug.mesh.transformed(&demo.world_from_mug));
        let (obs_mug, obs_racks) = view(&mut rng, mug_observed.clone());
        if demo_mug.is_empty()
            || obs_mug.is_empty()
            || demo_racks.is_empty()
            || obs_racks.is_empty()
        {
            continue;
        }
        let observation = Observation {
            action: cloud(&obs_mug, EPISODE_POINTS_ACTION, &mut rng),
            anchor: cloud(&obs_racks, EPISODE_POINTS_ANCHOR, &mut rng),
        };
        let demo_observation = Observation {
            action: cloud(&demo_mug, EPISODE_POINTS_ACTION, &mut rng),
            anchor: cloud(&demo_racks, EPISODE_POINTS_ANCHOR, &mut rng),
        };
        let mut name = episode_name(racks, seed, split, pose);
        if let Some(mug_name) = mug.and_then(Mug::mesh_name) {
            name = format!("{name}-{mug_name}");
        }
        return Ok(Episode {
            source: PathBuf::from(format!("{name}.mcap")),
            name,
            task: "mug_on_rack".to_string(),
            kind: EpisodeKind::Sim,
            seed: Some(seed),
            observation,
            demo: Some(demo_observation),
            targets,
            meshes,
            dropped_points: 0,
            warnings: Vec::new(),
        });
    }
    Err(SimError::NoValidDemo {
        racks,
        seed,
        attempts: ATTEMPTS,
    })
}
