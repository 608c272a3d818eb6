//! The oracle on generated scenes: ground-truth hangs succeed, clearly wrong placements fail
//! with the right reason, and the same input gives the same outcome.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use taxposed::episode::{Mesh, MeshObject};
use taxposed::sim::scene::{rack_from_mug_hanging, Scene};
use taxposed::sim::{Failure, Oracle};

/// A scene, its meshes with the mug observed at `world_from_mug_observed`, and that pose.
fn setup(seed: u64, racks: usize) -> (Scene, Vec<Mesh>, Vec<Mesh>, Isometry3<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let scene = Scene::generate(&mut rng, racks).expect("scene");
    let observed = Isometry3::new(Vector3::new(0.6, -0.4, 0.2), Vector3::new(0.3, 1.2, -0.7));
    let action = vec![scene
        .mug
        .mesh
        .transformed(&observed)
        .to_episode_mesh(MeshObject::Action, "mug")];
    let anchor = scene
        .rack_meshes()
        .iter()
        .map(|(name, m)| m.to_episode_mesh(MeshObject::Anchor, name))
        .collect();
    (scene, action, anchor, observed)
}

#[test]
fn ground_truth_hangs_succeed() {
    for (seed, racks) in [(1, 1), (2, 2), (3, 3)] {
        let (scene, action, anchor, observed) = setup(seed, racks);
        let oracle = Oracle::new(&action, &anchor).expect("oracle");
        for hang in scene.hangs() {
            let outcome = oracle.check(&(hang.world_from_mug * observed.inverse()));
            assert!(outcome.success, "{}: {outcome}", hang.name);
            assert_eq!(outcome.failure, None);
            assert!(outcome.penetration_m <= 0.003);
            assert_eq!(
                outcome.touching.as_deref(),
                Some(&*format!("rack{}", hang.rack))
            );
        }
    }
}

#[test]
fn the_bow_pushed_into_the_peg_is_a_collision() {
    let (scene, action, anchor, observed) = setup(4, 1);
    let oracle = Oracle::new(&action, &anchor).expect("oracle");
    let hang = &scene.hangs()[0];
    // Move the mug 1 cm towards its own centre of mass (down across the peg): the bow, 2 mm
    // above the peg, goes ~8 mm into it.
    let com = hang.world_from_mug * scene.mug.center_of_mass_m;
    let h = hang.world_from_mug * scene.mug.peg_axis_point_m(0.01, 0.002);
    let down = (com - h).normalize();
    let moved = Isometry3::from_parts(Translation3::from(down * 0.01), UnitQuaternion::identity())
        * hang.world_from_mug;
    let outcome = oracle.check(&(moved * observed.inverse()));
    assert!(!outcome.success);
    match outcome.failure {
        Some(Failure::Collision { depth_m }) => assert!(depth_m > 0.005, "{depth_m}"),
        other => panic!("expected a collision, got {other:?}"),
    }
    assert_eq!(outcome.failure.map(|f| f.as_str()), Some("collision"));
    assert_eq!(outcome.touching.as_deref(), Some("rack0"));
    assert!(outcome.to_string().contains("mm into rack0"), "{outcome}");
}

#[test]
fn a_mug_released_in_the_air_falls() {
    let (scene, action, anchor, observed) = setup(5, 2);
    let oracle = Oracle::new(&action, &anchor).expect("oracle");
    let centre = scene.centre_m();
    let far = Isometry3::translation(centre.x + 1.5, centre.y, 0.3);
    let outcome = oracle.check(&(far * observed.inverse()));
    assert_eq!(outcome.failure, Some(Failure::Fell), "{outcome}");
    assert!(!outcome.success);
}

#[test]
fn a_mug_resting_beside_the_peg_missed_it() {
    let (scene, action, anchor, observed) = setup(6, 1);
    let oracle = Oracle::new(&action, &anchor).expect("oracle");
    let placed = &scene.racks[0];
    let peg = &placed.rack.pegs[0];
    // The handle 3 cm beside the peg (along the mug's z, horizontal, across the peg's plane).
    let rack_from_mug = rack_from_mug_hanging(&scene.mug, peg, placed.hang_along_m[0]);
    let side = rack_from_mug * Vector3::z();
    let beside = placed.world_from_rack
        * Isometry3::from_parts(
            Translation3::from(side * (scene.mug.max_peg_radius_m(0.0) + 0.045)),
            UnitQuaternion::identity(),
        )
        * rack_from_mug;
    let outcome = oracle.check(&(beside * observed.inverse()));
    assert!(!outcome.success, "{outcome}");
    assert!(
        matches!(
            outcome.failure,
            Some(Failure::MissedPeg | Failure::Collision { .. })
        ),
        "{outcome}"
    );
}

#[test]
fn a_mug_standing_on_the_post_is_the_wrong_orientation() {
    // Find a scene whose rack has a single peg (nothing near the post's top).
    let (scene, action, anchor, observed) = (10..40)
        .map(|seed| setup(seed, 1))
        .find(|(scene, ..)| scene.racks[0].rack.pegs.len() == 1)
        .expect("a one-peg rack");
    let oracle = Oracle::new(&action, &anchor).expect("oracle");
    let placed = &scene.racks[0];
    let top = placed.rack.params.post_height_m + 0.001;
    // Standing upright, the handle turned away from the peg (which leans out along +x).
    let on_top = placed.world_from_rack
        * Isometry3::new(
            Vector3::new(0.0, 0.0, top),
            Vector3::z() * std::f64::consts::PI,
        );
    let outcome = oracle.check(&(on_top * observed.inverse()));
    assert_eq!(
        outcome.failure,
        Some(Failure::WrongOrientation),
        "{outcome}"
    );
    assert_eq!(outcome.touching.as_deref(), Some("rack0"));
}

#[test]
fn checks_are_deterministic() {
    let (scene, action, anchor, observed) = setup(7, 2);
    let oracle = Oracle::new(&action, &anchor).expect("oracle");
    let again = Oracle::new(&action, &anchor).expect("oracle");
    for hang in scene.hangs() {
        let turned = hang.world_from_mug * Isometry3::rotation(Vector3::x() * 0.3);
        for pose in [hang.world_from_mug, turned] {
            let t = pose * observed.inverse();
            assert_eq!(
                oracle.check_with_end_pose(&t),
                again.check_with_end_pose(&t)
            );
        }
    }
}

#[test]
fn bad_meshes_are_errors() {
    let (_, action, anchor, _) = setup(8, 1);
    assert!(Oracle::new(&[], &anchor).is_err());
    assert!(Oracle::new(&action, &[]).is_err());
    let mut broken = action.clone();
    broken[0].triangles.push([0, 1, 1_000_000]);
    let err = Oracle::new(&broken, &anchor).expect_err("bad index");
    assert!(err.to_string().contains("indexes past"), "{err}");
}

#[test]
fn judging_repeated_placements_once_gives_each_placement_its_own_verdict() {
    use taxposed::viz::judge::{judge_all, verdict};
    let (scene, action, anchor, observed) = setup(8, 2);
    let oracle = Oracle::new(&action, &anchor).expect("oracle");
    let hang = scene.hangs()[0].world_from_mug * observed.inverse();
    let turned = scene.hangs()[0].world_from_mug
        * Isometry3::rotation(Vector3::x() * 0.6)
        * observed.inverse();
    let centre = scene.centre_m();
    let far = Isometry3::translation(centre.x + 1.5, centre.y, 0.3) * observed.inverse();
    let placements = [hang, turned, hang, far, turned, hang];
    let judged = judge_all(&oracle, &placements);
    let each: Vec<_> = placements
        .iter()
        .map(|t| Some(verdict(&oracle.check(t))))
        .collect();
    assert_eq!(judged, each);
    assert!(each[0].as_ref().is_some_and(|v| v.success));
    assert!(each[3].as_ref().is_some_and(|v| !v.success));
}
