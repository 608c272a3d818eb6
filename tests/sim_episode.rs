//! `episode_for` and `training_sample`: determinism, separate train/test draws, what an episode
//! holds, and bad input.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use taxposed::episode::EpisodeKind;
use taxposed::sim::{
    episode_for, episode_with_pose, training_sample, MugPose, SampleOptions, SimError, Split,
};

#[test]
fn episodes_are_deterministic_and_splits_differ() {
    let a = episode_for(2, 9, Split::Test).expect("episode");
    let b = episode_for(2, 9, Split::Test).expect("episode");
    assert!(
        a == b,
        "same (racks, seed, split) must give the same episode"
    );
    let train = episode_for(2, 9, Split::Train).expect("episode");
    assert_ne!(
        a.meshes.action[0].vertices_m, train.meshes.action[0].vertices_m,
        "train and test draw different mugs for the same seed"
    );
    assert_eq!(a.name, "2racks-test-0009");
    assert_eq!(train.name, "2racks-0009");
}

#[test]
fn an_episode_holds_x_y_targets_and_meshes() {
    for racks in [1, 3, 4] {
        let e = episode_for(racks, 1, Split::Test).expect("episode");
        assert_eq!(e.kind, EpisodeKind::Sim);
        assert_eq!(e.task, "mug_on_rack");
        assert_eq!(e.meshes.anchor.len(), racks);
        assert_eq!(e.meshes.action.len(), 1);
        assert!(e.meshes.action[0].triangles.len() <= 2200);
        // One target per peg, every rack has one or two.
        assert!(e.targets.len() >= racks && e.targets.len() <= 2 * racks);
        for i in 0..racks {
            assert!(e.targets.iter().any(|t| t.name == format!("rack{i}/peg0")));
        }
        let demo = e.demo.as_ref().expect("demo");
        assert_eq!(e.observation.action.len(), 1500);
        assert_eq!(demo.anchor.len(), 2000);
        // The observed mug is above the table (1 mm noise).
        assert!(e.observation.action.points_m.iter().all(|p| p.z > -0.004));
        // Nothing seen below the table.
        assert!(e.observation.anchor.points_m.iter().all(|p| p.z > -0.004));
        // Anchor points lie within the racks' meshes' bounds.
        let (lo, hi) = e.meshes.anchor.iter().flat_map(|m| &m.vertices_m).fold(
            ([f32::MAX; 3], [f32::MIN; 3]),
            |(mut lo, mut hi), p| {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
                (lo, hi)
            },
        );
        assert!(e
            .observation
            .anchor
            .points_m
            .iter()
            .all(|p| { (0..3).all(|k| p[k] > lo[k] - 0.005 && p[k] < hi[k] + 0.005) }));
    }
}

#[test]
fn bad_rack_counts_are_errors() {
    assert!(matches!(
        episode_for(0, 1, Split::Test),
        Err(SimError::InvalidParameter(_))
    ));
    let err = episode_for(99, 1, Split::Train).expect_err("too many racks");
    assert!(err.to_string().contains("racks must be"), "{err}");
}

#[test]
fn training_samples_clamp_out_of_range_options() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let opts = SampleOptions {
        racks: 0,
        points_action: 0,
        points_anchor: 64,
        augment: false,
        mug_pose: Default::default(),
        max_tilt_rad: None,
        crop: None,
        camera_view_share: 0.0,
        camera_upright_share: 0.0,
    };
    let s = training_sample(&mut rng, &opts);
    assert_eq!(s.observation.action.len(), 1);
    assert_eq!(s.observation.anchor.len(), 64);
    assert!(!s.targets.is_empty() && s.targets.len() <= 2);
}

#[test]
fn upright_episodes_stand_the_mug_on_the_table_in_the_same_scene() {
    for seed in [2, 5] {
        let arbitrary = episode_for(2, seed, Split::Test).expect("episode");
        let upright = episode_with_pose(2, seed, Split::Test, MugPose::Upright).expect("episode");
        assert_eq!(upright.name, format!("{}-upright", arbitrary.name));
        // The same scene: the racks do not move, the mug shape is the same.
        assert_eq!(upright.meshes.anchor, arbitrary.meshes.anchor);
        let mug = &upright.meshes.action[0].vertices_m;
        assert_eq!(mug.len(), arbitrary.meshes.action[0].vertices_m.len());
        // Standing: its bottom 5 mm above the table, and the bottom is a horizontal disk
        // (several vertices at the lowest height, spread over centimetres). A tilted mug has
        // a single lowest rim point.
        let low_z = mug.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
        assert!((low_z - 0.005).abs() < 1e-4, "lowest point at {low_z} m");
        let bottom: Vec<_> = mug.iter().filter(|p| p.z < low_z + 1e-4).collect();
        let spread = bottom
            .iter()
            .flat_map(|a| {
                bottom
                    .iter()
                    .map(move |b| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt())
            })
            .fold(0.0f32, f32::max);
        assert!(
            bottom.len() >= 8 && spread > 0.03,
            "{} bottom vertices over {spread} m",
            bottom.len()
        );
        let arb = &arbitrary.meshes.action[0].vertices_m;
        let arb_low = arb.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
        assert!(arb.iter().filter(|p| p.z < arb_low + 1e-4).count() < bottom.len());
        // Still a complete episode: X, Y and every peg's target.
        assert!(!upright.observation.action.is_empty() && upright.demo.is_some());
        assert_eq!(upright.targets.len(), arbitrary.targets.len());
    }
}
