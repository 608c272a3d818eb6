//! Training samples with the augmentations of method.md: a fresh scene, a demo Y (the mug
//! hanging on one random peg), the observation X (the mug by a uniform random rotation and a
//! translation of uniform length in [0, 0.5] m; the racks by a random yaw and an xy shift), and
//! every peg's cross-pose.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use super::augment::{
    add_noise, ball_occlusion, downsample, plane_occlusion, random_direction, standard_normal,
    BALL_RADIUS_M, FPS_PROBABILITY, NOISE_SIGMA_M, OCCLUSION_PROBABILITY, PLANE_STANDOFF_M,
};
use super::clouds::{camera_positions, camera_view, sample_surface};
use super::scene::{Scene, MAX_RACKS};
use super::surface_mesh::SurfaceMesh;
use crate::episode::{Cloud, Observation, Target};
use crate::geometry::anchor_crop::crop_near;
use crate::model::config::RefineCrop;

/// Largest translation of the mug from Y to X, metres.
pub const MAX_ACTION_OFFSET_M: f64 = 0.5;
/// Largest xy shift of the racks from Y to X (each axis), metres.
pub const MAX_ANCHOR_SHIFT_M: f64 = 0.3;
/// Surface samples drawn per budgeted point before occlusion and downsampling.
const OVERSAMPLE: usize = 2;

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleOptions {
    /// Racks per scene; clamped to 1 ..= [`MAX_RACKS`].
    pub racks: usize,
    /// Points in each action cloud (X_A and Y_A); at least 1.
    pub points_action: usize,
    /// Points in each anchor cloud (all racks together); at least 1.
    pub points_anchor: usize,
    /// Occlusion (p = 0.8 per object), FPS-or-random downsampling and 1 mm noise when true;
    /// no occlusion, farthest-point downsampling and no noise when false.
    pub augment: bool,
    /// How the mug is posed in X.
    pub mug_pose: MugPose,
    /// With [`MugPose::Arbitrary`] only: the largest tilt of the mug's axis from upright,
    /// radians, as in [`tilted_action_motion`] (a rotation curriculum). `None`, or π and
    /// above: any rotation, drawn by [`random_action_motion`].
    pub max_tilt_rad: Option<f64>,
    /// A refiner's sample: the anchor is the crop of a `dense_points` rack cloud around the
    /// demo placement moved by a random perturbation ([`RefineCrop`]), downsampled to
    /// `points_anchor`; `None`: the whole anchor (a first-stage sample).
    pub crop: Option<RefineCrop>,
    /// Share of examples, in [0, 1], whose mug cloud is what the episodes' depth cameras
    /// ([`camera_positions`] around the scene, [`camera_view`]) see of the mug in its X pose,
    /// in place of whole-surface samples under a random plane occlusion (the paper's). Only
    /// the mug's own surface occludes it (the racks of X are not in the view). 0: the paper's
    /// augmentation only, with no extra random draw, so earlier runs are reproduced.
    pub camera_view_share: f64,
    /// Share of the camera-view examples, in [0, 1], whose mug stands upright in X
    /// ([`MugPose::Upright`]); the others are posed by `mug_pose`.
    pub camera_upright_share: f64,
}

/// Surface samples drawn per budgeted mug point before a camera view keeps the visible ones
/// (about half of a mug's surface faces away from every camera).
const CAMERA_OVERSAMPLE: usize = 4;

impl Default for SampleOptions {
    fn default() -> Self {
        Self {
            racks: 1,
            points_action: 512,
            points_anchor: 512,
            augment: true,
            mug_pose: MugPose::Arbitrary,
            max_tilt_rad: None,
            crop: None,
            camera_view_share: 0.0,
            camera_upright_share: 0.0,
        }
    }
}

/// One training example.
///
/// X and Y share points: `observation.action.points_m[i] = T0 · demo.action.points_m[i]` and
/// `observation.anchor.points_m[i] = T1 · demo.anchor.points_m[i]`, where T0 moves the mug and T1
/// the racks; `placed_from_observed = T1 · T0⁻¹`.
#[derive(Clone, Debug)]
pub struct TrainingSample {
    /// Y: `[points_action, 3]` mug hanging on a peg and `[points_anchor, 3]` racks, world frame.
    pub demo: Observation,
    /// X: the same points moved (mug by T0, racks by T1), world frame.
    pub observation: Observation,
    /// Ground truth for this demo: maps X_A onto the demo placement in X's frame (T1 · T0⁻¹).
    pub placed_from_observed: Isometry3<f64>,
    /// Every peg of every rack (`rack{i}/peg{k}`), as cross-poses from X_A, in X's frame; the
    /// demo's peg is among them.
    pub targets: Vec<Target>,
}

/// A uniformly random rotation (normalised Gaussian quaternion).
pub fn random_rotation(rng: &mut impl Rng) -> UnitQuaternion<f64> {
    loop {
        let q = nalgebra::Quaternion::new(
            standard_normal(rng),
            standard_normal(rng),
            standard_normal(rng),
            standard_normal(rng),
        );
        if q.norm() > 1e-9 {
            return UnitQuaternion::from_quaternion(q);
        }
    }
}

/// The pose change of the mug from Y to X: a uniform rotation about `centre` and a translation
/// of uniform length in [0, `max_offset_m`] in a uniform direction.
pub fn random_action_motion(
    rng: &mut impl Rng,
    centre: &Point3<f64>,
    max_offset_m: f64,
) -> Isometry3<f64> {
    let rotation = random_rotation(rng);
    let offset = random_direction(rng) * rng.random_range(0.0..=max_offset_m);
    Isometry3::from_parts(Translation3::from(centre.coords + offset), rotation)
        * Isometry3::translation(-centre.x, -centre.y, -centre.z)
}

/// How the mug is posed in the observation X (NDF's two evaluation settings).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MugPose {
    /// A uniform random rotation (SO(3)) and an offset of up to 0.5 m in any direction: the
    /// paper's augmentation and test setting.
    #[default]
    Arbitrary,
    /// Standing upright (mug +z up) on the table, 5 mm above it, at a uniform random yaw, up to
    /// 0.5 m from the demo in the horizontal plane: the relative rotation to the racks is a yaw.
    Upright,
}

impl MugPose {
    /// Every pose, in the order `--mug-pose` lists them.
    pub const ALL: [Self; 2] = [Self::Arbitrary, Self::Upright];

    /// `arbitrary` | `upright` (as on the command line and in reports).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Arbitrary => "arbitrary",
            Self::Upright => "upright",
        }
    }
}

impl std::str::FromStr for MugPose {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|p| p.as_str() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|p| p.as_str()).collect();
                format!("unknown mug pose {s:?} ({})", names.join(", "))
            })
    }
}

/// Height of the upright mug's bottom above the table, metres.
pub const UPRIGHT_LIFT_M: f64 = 0.005;

/// The pose change of the mug from Y (hanging at `world_from_mug_demo`) to an upright X: the mug
/// frame's +z up, its bottom [`UPRIGHT_LIFT_M`] above the table, a uniform yaw, and its origin
/// a uniform distance in [0, `max_offset_m`] from `centre` (metres, world frame) along a
/// uniform horizontal direction.
pub fn upright_action_motion(
    rng: &mut impl Rng,
    world_from_mug_demo: &Isometry3<f64>,
    centre: &Point3<f64>,
    max_offset_m: f64,
) -> Isometry3<f64> {
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let heading = rng.random_range(0.0..std::f64::consts::TAU);
    let offset_m = rng.random_range(0.0..=max_offset_m);
    let world_from_mug_observed = Isometry3::from_parts(
        Translation3::new(
            centre.x + offset_m * heading.cos(),
            centre.y + offset_m * heading.sin(),
            UPRIGHT_LIFT_M,
        ),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    world_from_mug_observed * world_from_mug_demo.inverse()
}

/// The pose change of the mug from Y (hanging at `world_from_mug_demo`) to an X whose mug axis
/// (+z of the mug frame) is tilted at most `max_tilt_rad` from world +z.
///
/// The observed orientation is `Rz(ψ) · Rx(α) · Rz(φ)` with ψ, φ uniform in [0, 2π) and cos α
/// uniform in [cos `max_tilt_rad`, 1]; at `max_tilt_rad` = π these are Euler angles under the
/// Haar measure, i.e. a uniform rotation. The mug's point `centre` (metres, world frame) moves
/// a uniform distance in [0, `max_offset_m`] along a uniform direction, as in
/// [`random_action_motion`].
pub fn tilted_action_motion(
    rng: &mut impl Rng,
    world_from_mug_demo: &Isometry3<f64>,
    centre: &Point3<f64>,
    max_offset_m: f64,
    max_tilt_rad: f64,
) -> Isometry3<f64> {
    let psi = rng.random_range(0.0..std::f64::consts::TAU);
    let phi = rng.random_range(0.0..std::f64::consts::TAU);
    let cos_min = max_tilt_rad.clamp(0.0, std::f64::consts::PI).cos();
    let tilt_rad = rng.random_range(cos_min..=1.0).clamp(-1.0, 1.0).acos();
    let world_from_mug_observed_rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), phi);
    let offset = random_direction(rng) * rng.random_range(0.0..=max_offset_m);
    let centre_in_mug = world_from_mug_demo.inverse() * centre;
    let world_from_mug_observed = Isometry3::from_parts(
        Translation3::from(
            centre.coords + offset - world_from_mug_observed_rotation * centre_in_mug.coords,
        ),
        world_from_mug_observed_rotation,
    );
    world_from_mug_observed * world_from_mug_demo.inverse()
}

/// The mug's pose change from Y to X for `pose`: [`random_action_motion`] about `centre` or
/// [`upright_action_motion`] from `world_from_mug_demo`. With [`MugPose::Arbitrary`] and a
/// `max_tilt_rad` below π (a rotation curriculum), [`tilted_action_motion`] instead.
pub fn action_motion(
    rng: &mut impl Rng,
    pose: MugPose,
    max_tilt_rad: Option<f64>,
    world_from_mug_demo: &Isometry3<f64>,
    centre: &Point3<f64>,
    max_offset_m: f64,
) -> Isometry3<f64> {
    match (pose, max_tilt_rad) {
        (MugPose::Arbitrary, Some(max_tilt_rad)) if max_tilt_rad < std::f64::consts::PI => {
            tilted_action_motion(rng, world_from_mug_demo, centre, max_offset_m, max_tilt_rad)
        }
        (MugPose::Arbitrary, _) => random_action_motion(rng, centre, max_offset_m),
        (MugPose::Upright, _) => {
            upright_action_motion(rng, world_from_mug_demo, centre, max_offset_m)
        }
    }
}

/// The pose change of the racks from Y to X: a uniform yaw about the vertical axis through
/// `centre` (metres, world frame), then an xy shift of up to [`MAX_ANCHOR_SHIFT_M`] per axis.
pub fn random_anchor_motion(rng: &mut impl Rng, centre: &Point3<f64>) -> Isometry3<f64> {
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let shift_x = rng.random_range(-MAX_ANCHOR_SHIFT_M..=MAX_ANCHOR_SHIFT_M);
    let shift_y = rng.random_range(-MAX_ANCHOR_SHIFT_M..=MAX_ANCHOR_SHIFT_M);
    Isometry3::translation(centre.x + shift_x, centre.y + shift_y, 0.0)
        * Isometry3::rotation(Vector3::z() * yaw)
        * Isometry3::translation(-centre.x, -centre.y, 0.0)
}

/// Y and X of one example from the demo clouds (metres, world frame): Y is `mug` and `racks`
/// as given, X is `t0 · mug` and `t1 · racks` (point for point).
pub fn demo_and_observation(
    mug: &[Point3<f64>],
    racks: &[Point3<f64>],
    t0: &Isometry3<f64>,
    t1: &Isometry3<f64>,
) -> (Observation, Observation) {
    let moved = |points: &[Point3<f64>], t: &Isometry3<f64>| -> Vec<Point3<f64>> {
        points.iter().map(|p| t * p).collect()
    };
    (
        Observation {
            action: to_cloud(mug),
            anchor: to_cloud(racks),
        },
        Observation {
            action: to_cloud(&moved(mug, t0)),
            anchor: to_cloud(&moved(racks, t1)),
        },
    )
}

/// Mean of `points` (the origin for none).
pub fn centroid(points: &[Point3<f64>]) -> Point3<f64> {
    let n = points.len().max(1) as f64;
    Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n)
}

fn to_cloud(points: &[Point3<f64>]) -> Cloud {
    Cloud::from_points(points.iter().map(|p| p.cast::<f32>()).collect())
}

/// A rigid motion about `centre` (world frame, metres): a rotation by a uniform angle in
/// `[0, max_angle_deg]` about a uniform axis, then a translation uniform in the ball of
/// radius `max_offset_m`.
pub fn small_perturbation(
    rng: &mut impl Rng,
    centre: &Point3<f64>,
    max_offset_m: f64,
    max_angle_deg: f64,
) -> Isometry3<f64> {
    let angle = rng.random_range(0.0..=max_angle_deg.max(0.0)).to_radians();
    let rotation = UnitQuaternion::from_scaled_axis(random_direction(rng) * angle);
    let length = max_offset_m.max(0.0) * rng.random_range(0.0..=1.0f64).cbrt();
    let offset = random_direction(rng) * length;
    Isometry3::from_parts(Translation3::from(centre.coords + offset), rotation)
        * Isometry3::translation(-centre.x, -centre.y, -centre.z)
}

/// The anchor points of a refiner's sample (demo frame): those within `crop.radius_m` of the
/// demo mug moved by a [`small_perturbation`] (where a first stage might have put it), all of
/// `racks` if none is that near (an occlusion took the peg); followed by that moved mug's
/// points where `crop.with_placed_action`.
fn crop_around_perturbed(
    racks: &[Point3<f64>],
    mug: &[Point3<f64>],
    crop: &RefineCrop,
    rng: &mut impl Rng,
) -> Vec<Point3<f64>> {
    let delta = small_perturbation(rng, &centroid(mug), crop.max_offset_m, crop.max_angle_deg);
    let placed: Vec<Point3<f64>> = mug.iter().map(|p| delta * p).collect();
    let kept = crop_near(racks, &placed, crop.radius_m);
    let mut out: Vec<Point3<f64>> = if kept.is_empty() {
        racks.to_vec()
    } else {
        kept.into_iter().map(|i| racks[i]).collect()
    };
    if crop.with_placed_action {
        out.extend(placed);
    }
    out
}

/// The X pose kind of a camera-view example, drawn with `opts.camera_view_share`; `None`: the
/// paper's cloud (and no draw at all when the share is 0).
fn camera_view_pose(rng: &mut impl Rng, opts: &SampleOptions) -> Option<MugPose> {
    if opts.camera_view_share <= 0.0 || !rng.random_bool(opts.camera_view_share.min(1.0)) {
        return None;
    }
    let upright =
        opts.camera_upright_share > 0.0 && rng.random_bool(opts.camera_upright_share.min(1.0));
    Some(if upright {
        MugPose::Upright
    } else {
        opts.mug_pose
    })
}

/// Draws one training sample (see [`TrainingSample`] for the frames). Out-of-range options are
/// clamped (racks to 1 ..= 8, point counts to at least 1).
pub fn training_sample(rng: &mut impl Rng, opts: &SampleOptions) -> TrainingSample {
    let racks = opts.racks.clamp(1, MAX_RACKS);
    let n_action = opts.points_action.max(1);
    let n_anchor = opts.points_anchor.max(1);
    // Layout with ≤ 8 racks succeeds within its growing area; a rare failure just redraws.
    let scene = (0..1000)
        .find_map(|_| Scene::generate(rng, racks).ok())
        .unwrap_or_else(|| panic!("no {racks}-rack scene in 1000 draws (a sim bug)"));
    let hangs = scene.hangs();
    let demo = &hangs[rng.random_range(0..hangs.len())];

    let mut mug_points: Vec<Point3<f64>> =
        sample_surface(&scene.mug.mesh, OVERSAMPLE * n_action, rng)
            .into_iter()
            .map(|s| demo.world_from_mug * s.point_m)
            .collect();
    let mut racks_mesh = SurfaceMesh::default();
    for (_, m) in scene.rack_meshes() {
        racks_mesh.append(&m);
    }
    // A refiner's crop is taken from a cloud as dense as a generated episode's.
    let rack_samples = opts
        .crop
        .map_or(OVERSAMPLE * n_anchor, |c| c.dense_points.max(1));
    let mut rack_points: Vec<Point3<f64>> = sample_surface(&racks_mesh, rack_samples, rng)
        .into_iter()
        .map(|s| s.point_m)
        .collect();
    // A camera-view example draws its X pose first and keeps what the cameras see of the
    // mug there, mapped back to the demo pose (Y and X share points).
    let camera_t0 = camera_view_pose(rng, opts).and_then(|pose| {
        let t0 = action_motion(
            rng,
            pose,
            opts.max_tilt_rad,
            &demo.world_from_mug,
            &centroid(&mug_points),
            MAX_ACTION_OFFSET_M,
        );
        let observed = scene.mug.mesh.transformed(&(t0 * demo.world_from_mug));
        let cameras = camera_positions(&scene.centre_m());
        let seen = camera_view(&[observed], &[CAMERA_OVERSAMPLE * n_action], &cameras, rng);
        let seen = seen.into_iter().next().unwrap_or_default();
        // Fewer points in view than the budget: this example takes the paper's cloud instead.
        if seen.len() < n_action {
            return None;
        }
        let y_from_x = t0.inverse();
        mug_points = seen.iter().map(|p| y_from_x * p).collect();
        Some(t0)
    });
    let fps_probability = if opts.augment { FPS_PROBABILITY } else { 1.0 };
    if camera_t0.is_none() && opts.augment && rng.random_bool(OCCLUSION_PROBABILITY) {
        mug_points = plane_occlusion(&mug_points, PLANE_STANDOFF_M, n_action, rng);
    }
    if opts.augment && rng.random_bool(OCCLUSION_PROBABILITY) {
        let radius = rng.random_range(BALL_RADIUS_M.0..BALL_RADIUS_M.1);
        rack_points = ball_occlusion(&rack_points, radius, n_anchor, rng);
    }
    let mut mug_points = downsample(&mug_points, n_action, fps_probability, rng);
    if let Some(crop) = opts.crop {
        rack_points = crop_around_perturbed(&rack_points, &mug_points, &crop, rng);
    }
    let mut rack_points = downsample(&rack_points, n_anchor, fps_probability, rng);
    if opts.augment {
        add_noise(&mut mug_points, NOISE_SIGMA_M, rng);
        add_noise(&mut rack_points, NOISE_SIGMA_M, rng);
    }

    // X from Y.
    let world_from_mug_x_from_y = match camera_t0 {
        Some(t0) => t0,
        None => action_motion(
            rng,
            opts.mug_pose,
            opts.max_tilt_rad,
            &demo.world_from_mug,
            &centroid(&mug_points),
            MAX_ACTION_OFFSET_M,
        ),
    };
    let anchor_x_from_y = random_anchor_motion(rng, &centroid(&rack_points));
    let t0 = world_from_mug_x_from_y;
    let t1 = anchor_x_from_y;
    let world_from_mug_observed = t0 * demo.world_from_mug;
    let targets = hangs
        .iter()
        .map(|h| Target {
            name: h.name.clone(),
            transform: t1 * h.world_from_mug * world_from_mug_observed.inverse(),
        })
        .collect();
    let (demo, observation) = demo_and_observation(&mug_points, &rack_points, &t0, &t1);
    TrainingSample {
        demo,
        observation,
        placed_from_observed: t1 * t0.inverse(),
        targets,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn a_refiner_sample_sees_only_the_racks_near_the_demo_placement() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let crop = RefineCrop::default();
        let nearest_mug = |s: &TrainingSample, q: &Point3<f32>| {
            s.demo
                .action
                .points_m
                .iter()
                .map(|p| (p - q).norm() as f64)
                .fold(f64::INFINITY, f64::min)
        };
        let (mut worst_crop, mut worst_full) = (0.0f64, 0.0f64);
        for _ in 0..6 {
            let opts = SampleOptions {
                racks: 2,
                points_action: 128,
                points_anchor: 192,
                augment: false,
                mug_pose: Default::default(),
                max_tilt_rad: None,
                crop: Some(crop),
                camera_view_share: 0.0,
                camera_upright_share: 0.0,
            };
            let s = training_sample(&mut rng, &opts);
            assert_eq!(s.demo.anchor.len(), 192);
            assert_eq!(s.observation.anchor.len(), 192);
            // Every cropped rack point is within the radius of the perturbed mug, which is at
            // most the offset plus the rotation's sweep (a mug is under 0.15 m across) from
            // the demo mug.
            let reach = crop.radius_m + crop.max_offset_m + crop.max_angle_deg.to_radians() * 0.15;
            for q in &s.demo.anchor.points_m {
                worst_crop = worst_crop.max(nearest_mug(&s, q));
            }
            let full = training_sample(&mut rng, &SampleOptions { crop: None, ..opts });
            for q in &full.demo.anchor.points_m {
                worst_full = worst_full.max(nearest_mug(&full, q));
            }
            assert!(worst_crop < reach, "{worst_crop} m from the mug");
        }
        // The whole anchor reaches well past the mug (the racks' bases, the other rack).
        assert!(worst_full > 0.2, "{worst_full}");
    }

    #[test]
    fn with_the_placed_action_the_moved_mug_joins_the_crop() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mug: Vec<Point3<f64>> = (0..30)
            .map(|i| Point3::new(0.002 * i as f64, 0.03 * ((i % 5) as f64), 0.1))
            .collect();
        let racks: Vec<Point3<f64>> = (0..400)
            .map(|i| Point3::new(0.001 * i as f64 - 0.2, 0.02, 0.1 + 0.0005 * (i % 7) as f64))
            .collect();
        let plain = RefineCrop::default();
        let placed = RefineCrop {
            with_placed_action: true,
            ..plain
        };
        let a = crop_around_perturbed(&racks, &mug, &plain, &mut ChaCha8Rng::seed_from_u64(3));
        let b = crop_around_perturbed(&racks, &mug, &placed, &mut rng);
        assert!(!a.is_empty() && a.len() < racks.len());
        assert_eq!(b.len(), a.len() + mug.len());
        assert_eq!(&b[..a.len()], &a[..]);
        // The tail is the mug moved rigidly (its distances kept), and moved.
        let tail = &b[a.len()..];
        for i in 0..mug.len() {
            let j = (i * 7 + 3) % mug.len();
            let d = (mug[i] - mug[j]).norm() - (tail[i] - tail[j]).norm();
            assert!(d.abs() < 1e-12);
        }
        assert!(mug.iter().zip(tail).any(|(p, q)| (p - q).norm() > 1e-6));
    }

    #[test]
    fn a_small_perturbation_stays_within_its_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let c = Point3::new(0.3, -0.2, 0.5);
        for _ in 0..200 {
            let d = small_perturbation(&mut rng, &c, 0.04, 20.0);
            assert!((d * c - c).norm() <= 0.04 + 1e-12);
            assert!(d.rotation.angle() <= 20f64.to_radians() + 1e-12);
        }
    }

    #[test]
    fn ground_truth_maps_x_onto_the_demo_placement() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for racks in [1, 2, 3] {
            let opts = SampleOptions {
                racks,
                points_action: 256,
                points_anchor: 384,
                augment: true,
                mug_pose: Default::default(),
                max_tilt_rad: None,
                crop: None,
                camera_view_share: 0.0,
                camera_upright_share: 0.0,
            };
            let s = training_sample(&mut rng, &opts);
            assert_eq!(s.observation.action.len(), 256);
            assert_eq!(s.demo.anchor.len(), 384);
            assert!(s.targets.len() >= racks);
            // T · X_A equals the demo placement moved by T1 (= Y_A in X's rack frame): the
            // anchor transform T1 is recovered from the anchor clouds' first points.
            let t = s.placed_from_observed;
            let placed: Vec<Point3<f64>> = s
                .observation
                .action
                .points_m
                .iter()
                .map(|p| t * p.cast::<f64>())
                .collect();
            // T · X_A is Y_A moved by the racks' motion T1: distances to the anchor are kept.
            for i in (0..256).step_by(37) {
                for j in (0..384).step_by(41) {
                    let x_b = s.observation.anchor.points_m[j].cast::<f64>();
                    let y_a = s.demo.action.points_m[i].cast::<f64>();
                    let y_b = s.demo.anchor.points_m[j].cast::<f64>();
                    let d_x = (placed[i] - x_b).norm();
                    let d_y = (y_a - y_b).norm();
                    assert!((d_x - d_y).abs() < 1e-4, "{d_x} vs {d_y}");
                }
            }
            // One target equals the ground truth.
            assert!(s
                .targets
                .iter()
                .any(
                    |target| (target.transform.to_homogeneous() - t.to_homogeneous()).norm() < 1e-6
                ));
        }
    }

    #[test]
    fn mug_pose_names_parse_back_and_match_serde() {
        for pose in MugPose::ALL {
            assert_eq!(pose.as_str().parse::<MugPose>(), Ok(pose));
            let json = serde_json::to_string(&pose).expect("serialise");
            assert_eq!(json, format!("\"{}\"", pose.as_str()));
        }
        let err = "sideways".parse::<MugPose>().unwrap_err();
        assert!(err.contains("arbitrary, upright"), "{err}");
    }

    #[test]
    fn tilted_motion_bounds_the_tilt_and_is_uniform_at_pi() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let centre = Point3::new(0.3, -0.2, 0.2);
        let world_from_mug_demo = Isometry3::from_parts(
            Translation3::new(0.25, -0.15, 0.3),
            random_rotation(&mut rng),
        );
        for max_tilt_deg in [0.0_f64, 20.0, 90.0] {
            let max_tilt_rad = max_tilt_deg.to_radians();
            let mut largest_rad: f64 = 0.0;
            for _ in 0..400 {
                let t0 = tilted_action_motion(
                    &mut rng,
                    &world_from_mug_demo,
                    &centre,
                    0.5,
                    max_tilt_rad,
                );
                let up = (t0 * world_from_mug_demo).rotation * Vector3::z();
                let tilt_rad = up.z.clamp(-1.0, 1.0).acos();
                assert!(
                    tilt_rad <= max_tilt_rad + 1e-9,
                    "tilt {tilt_rad} > {max_tilt_rad}"
                );
                largest_rad = largest_rad.max(tilt_rad);
                assert!((t0 * centre - centre).norm() <= 0.5 + 1e-9);
            }
            // The bound is reached, not just respected.
            assert!(
                largest_rad >= 0.9 * max_tilt_rad,
                "{max_tilt_deg}°: at most {largest_rad}"
            );
        }
        // At π the mug axis is uniform on the sphere: each component has mean 0 and variance
        // 1/3 (4000 draws: standard error ≈ 0.009).
        let n = 4000;
        let ups: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                let t0 = tilted_action_motion(
                    &mut rng,
                    &world_from_mug_demo,
                    &centre,
                    0.5,
                    std::f64::consts::PI,
                );
                (t0 * world_from_mug_demo).rotation * Vector3::z()
            })
            .collect();
        for axis in 0..3 {
            let mean = ups.iter().map(|u| u[axis]).sum::<f64>() / n as f64;
            let var = ups.iter().map(|u| u[axis] * u[axis]).sum::<f64>() / n as f64;
            assert!(mean.abs() < 0.04, "axis {axis}: mean {mean}");
            assert!(
                (var - 1.0 / 3.0).abs() < 0.03,
                "axis {axis}: second moment {var}"
            );
        }
    }

    #[test]
    fn upright_motion_stands_the_mug_up_within_reach() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let centre = Point3::new(0.3, -0.2, 0.2);
        for _ in 0..50 {
            let world_from_mug_demo =
                Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.15), random_rotation(&mut rng));
            let t0 = upright_action_motion(&mut rng, &world_from_mug_demo, &centre, 0.5);
            let world_from_mug = t0 * world_from_mug_demo;
            let up = world_from_mug.rotation * Vector3::z();
            assert!((up - Vector3::z()).norm() < 1e-9, "mug axis {up:?}");
            let t = world_from_mug.translation.vector;
            assert!((t.z - UPRIGHT_LIFT_M).abs() < 1e-12);
            assert!(((t.x - centre.x).powi(2) + (t.y - centre.y).powi(2)).sqrt() <= 0.5 + 1e-12);
        }
        // Training samples with upright mugs keep the point-for-point ground truth.
        let opts = SampleOptions {
            racks: 2,
            points_action: 64,
            points_anchor: 64,
            augment: true,
            mug_pose: MugPose::Upright,
            max_tilt_rad: None,
            crop: None,
            camera_view_share: 0.0,
            camera_upright_share: 0.0,
        };
        let s = training_sample(&mut rng, &opts);
        let t = s.placed_from_observed;
        assert!(s
            .targets
            .iter()
            .any(|target| (target.transform.to_homogeneous() - t.to_homogeneous()).norm() < 1e-6));
    }

    #[test]
    fn same_seed_same_sample() {
        let opts = SampleOptions::default();
        let a = training_sample(&mut ChaCha8Rng::seed_from_u64(3), &opts);
        let b = training_sample(&mut ChaCha8Rng::seed_from_u64(3), &opts);
        assert_eq!(a.observation, b.observation);
        assert_eq!(a.placed_from_observed, b.placed_from_observed);
    }

    /// Points of X's mug cloud on the outside of a standing mug's bottom, which faces the
    /// table (the plane z = [`UPRIGHT_LIFT_M`], to 1 µm: the inside floor lies higher by the
    /// bottom's thickness, and the wall crosses that band with a vanishing share of its area),
    /// over `seeds` examples of `opts` (no noise); and every example's mug point count.
    fn bottom_points(opts: &SampleOptions, seeds: std::ops::Range<u64>) -> (usize, Vec<usize>) {
        let mut bottom = 0;
        let mut counts = Vec::new();
        for seed in seeds {
            let s = training_sample(&mut ChaCha8Rng::seed_from_u64(seed), opts);
            let x = &s.observation.action.points_m;
            bottom += x
                .iter()
                .filter(|p| (f64::from(p.z) - UPRIGHT_LIFT_M).abs() < 1e-6)
                .count();
            counts.push(x.len());
            // Y and X still share points (X_A = T0 · Y_A): a rigid motion keeps distances.
            let y = &s.demo.action.points_m;
            assert_eq!(x.len(), y.len());
            for i in 1..x.len() {
                let (dx, dy) = ((x[i] - x[0]).norm(), (y[i] - y[0]).norm());
                assert!((dx - dy).abs() < 1e-5, "X_A and Y_A part at point {i}");
            }
        }
        (bottom, counts)
    }

    #[test]
    fn camera_views_of_a_standing_mug_show_no_bottom_and_keep_the_point_budget() {
        let opts = SampleOptions {
            racks: 1,
            points_action: 128,
            points_anchor: 64,
            augment: false,
            mug_pose: MugPose::Upright,
            camera_view_share: 1.0,
            camera_upright_share: 1.0,
            ..SampleOptions::default()
        };
        // The cameras stand 0.8 m above the table: none sees the bottom of a standing mug.
        let (camera_bottom, counts) = bottom_points(&opts, 0..6);
        assert_eq!(camera_bottom, 0);
        assert!(counts.iter().all(|&n| n == 128), "{counts:?}");
        // The paper's whole-surface cloud of the same standing mugs has points there (the
        // control: the check can see a bottom).
        let surface = SampleOptions {
            camera_view_share: 0.0,
            ..opts
        };
        let (surface_bottom, _) = bottom_points(&surface, 0..6);
        assert!(surface_bottom >= 6, "{surface_bottom} bottom points");
    }
}
