//! Fixtures written by other programs (Python's `mcap`, `mcap-ros2-support`,
//! `foxglove-schemas-protobuf`, numpy; see tests/fixtures/make_fixtures.py) read with the
//! expected counts, world-frame centroids and coordinates (tests/fixtures/expected.json, computed
//! by numpy in that script).

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use serde_json::Value;
use taxposed::episode::{read_episode, read_ply_pair, Cloud, Episode, EpisodeKind, ReadOptions};

const TOL_M: f64 = 1e-6;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn expected() -> Value {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn read(name: &str) -> Episode {
    read_episode(&fixture(name), &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn xyz(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [
        a[0].as_f64().unwrap(),
        a[1].as_f64().unwrap(),
        a[2].as_f64().unwrap(),
    ]
}

fn assert_close(got: [f64; 3], want: [f64; 3], what: &str) {
    let d = (0..3).map(|i| (got[i] - want[i]).abs()).fold(0.0, f64::max);
    assert!(
        d < TOL_M,
        "{what}: got {got:?}, want {want:?} (off by {d:e} m)"
    );
}

fn check_cloud(cloud: &Cloud, want: &Value, what: &str) {
    assert_eq!(
        cloud.len() as u64,
        want["points"].as_u64().unwrap(),
        "{what}: point count"
    );
    let c = cloud.centroid_m().unwrap();
    assert_close(
        [c.x, c.y, c.z],
        xyz(&want["centroid"]),
        &format!("{what} centroid"),
    );
    let p = cloud.points_m[0].cast::<f64>();
    assert_close(
        [p.x, p.y, p.z],
        xyz(&want["first"]),
        &format!("{what} first point"),
    );
}

fn check_against_expected(name: &str, ep: &Episode) {
    let all = expected();
    let want = &all[name];
    assert!(want.is_object(), "no expectation for {name}");
    check_cloud(
        &ep.observation.action,
        &want["observation"]["action"],
        &format!("{name} action"),
    );
    check_cloud(
        &ep.observation.anchor,
        &want["observation"]["anchor"],
        &format!("{name} anchor"),
    );
    assert_eq!(
        ep.dropped_points as u64,
        want["dropped_points"].as_u64().unwrap(),
        "{name}: dropped points"
    );
    if let Some(demo) = want.get("demo") {
        match (demo.is_null(), &ep.demo) {
            (true, None) => {}
            (false, Some(d)) => {
                check_cloud(&d.action, &demo["action"], &format!("{name} demo action"));
                check_cloud(&d.anchor, &demo["anchor"], &format!("{name} demo anchor"));
            }
            (want_none, got) => panic!(
                "{name}: demo expected {}, got {:?}",
                !want_none,
                got.is_some()
            ),
        }
    }
    if let Some(targets) = want.get("targets") {
        let names: Vec<&str> = ep.targets.iter().map(|t| t.name.as_str()).collect();
        let want: Vec<&str> = targets
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_str().unwrap())
            .collect();
        assert_eq!(names, want, "{name}: targets");
    }
    if let Some(m) = want.get("meshes") {
        assert_eq!(ep.meshes.action.len() as u64, m["action"].as_u64().unwrap());
        assert_eq!(ep.meshes.anchor.len() as u64, m["anchor"].as_u64().unwrap());
    }
    if let Some(n) = want.get("name") {
        assert_eq!(ep.name, n.as_str().unwrap());
    }
}

#[test]
fn json_foxglove_pointcloud_zstd_with_pose_nan_demo_and_meshes() {
    let ep = read("json_zstd.mcap");
    check_against_expected("json_zstd.mcap", &ep);
    // The local point (0.1, 0, 0) under the pose "90° about z, then +(0.5, -0.25, 0.1)".
    let p = ep.observation.action.points_m[0];
    assert!((p - Point3::new(0.5, -0.15, 0.1)).norm() < 1e-6, "{p:?}");
    assert_eq!(ep.kind, EpisodeKind::Demo);
    assert_eq!(ep.task, "mug_on_rack");
    assert_eq!(ep.seed, Some(11));
    assert!(ep.observation.action.colors.is_some());
    assert!(ep.warnings.is_empty(), "{:?}", ep.warnings);
    // rack1/peg0 is a rotation of -1 rad about z with translation (-0.2, 0, 0.15).
    let t = &ep.targets[1].transform;
    assert!(
        (t.rotation.angle() - 1.0).abs() < 1e-9 && (t.translation.vector.z - 0.15).abs() < 1e-12
    );
    assert_eq!(ep.meshes.anchor[1].part, "rack1");
}

#[test]
fn protobuf_foxglove_pointcloud_lz4_with_pose_and_packed_rgb() {
    let ep = read("proto_lz4.mcap");
    check_against_expected("proto_lz4.mcap", &ep);
    let want = expected()["proto_lz4.mcap"]["first_action_color"].clone();
    let want: Vec<u8> = want
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as u8)
        .collect();
    assert_eq!(
        ep.observation.action.colors.as_ref().unwrap()[0].to_vec(),
        want
    );
    assert!(ep.observation.anchor.colors.is_none());
}

#[test]
fn cdr_pointcloud2_float64_with_field_between_x_and_y_and_row_padding() {
    let ep = read("ros2_none.mcap");
    check_against_expected("ros2_none.mcap", &ep);
    assert_eq!(ep.dropped_points, 2);
}

#[test]
fn scene_points_split_by_class() {
    let ep = read("scene_points.mcap");
    check_against_expected("scene_points.mcap", &ep);
    // Class 2 (gripper) points are ignored: 20 action + 45 anchor of 75 finite points.
    assert_eq!(
        (ep.observation.action.len(), ep.observation.anchor.len()),
        (20, 45)
    );
}

#[test]
fn truncated_recording_is_read_from_its_complete_messages_with_a_warning() {
    let ep = read("truncated.mcap");
    check_against_expected("truncated.mcap", &ep);
    assert_eq!(ep.warnings.len(), 1, "{:?}", ep.warnings);
    assert!(
        ep.warnings[0].contains("truncated.mcap"),
        "{}",
        ep.warnings[0]
    );
    // The same content with its summary equals the full file.
    let full = read("json_zstd.mcap");
    assert_eq!(ep.observation, full.observation);
    assert_eq!(ep.demo, full.demo);
}

#[test]
fn at_seconds_picks_the_last_message_at_or_before() {
    let path = fixture("json_zstd.mcap");
    let at = |s: f64| {
        read_episode(
            &path,
            &ReadOptions {
                at_s: Some(s),
                ..ReadOptions::default()
            },
        )
    };
    let full = read("json_zstd.mcap");
    assert_eq!(at(0.999).unwrap().observation, full.observation);
    assert_eq!(Some(at(1.0).unwrap().observation), full.demo);
    assert_eq!(Some(at(50.0).unwrap().observation), full.demo);
}

#[test]
fn npz_tax_pose_layout() {
    for name in ["ndf_demo.npz", "ndf_compressed.npz"] {
        let ep = read(name);
        check_against_expected(name, &ep);
    }
    let ep = read("ndf_demo.npz");
    let want = expected()["ndf_demo.npz"]["first_action_color"].clone();
    let want: Vec<u8> = want
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as u8)
        .collect();
    assert_eq!(
        ep.observation.action.colors.as_ref().unwrap()[0].to_vec(),
        want
    );
}

#[test]
fn ply_ascii_double_colour_and_binary_float() {
    let ep = read_ply_pair(&fixture("action_ascii.ply"), &fixture("anchor_binary.ply")).unwrap();
    let all = expected();
    let want = &all["action_ascii.ply+anchor_binary.ply"];
    check_cloud(
        &ep.observation.action,
        &want["observation"]["action"],
        "ply action",
    );
    check_cloud(
        &ep.observation.anchor,
        &want["observation"]["anchor"],
        "ply anchor",
    );
    assert_eq!(ep.dropped_points, 1);
    assert_eq!(
        ep.observation.action.colors.as_ref().unwrap()[0],
        [0, 255, 7]
    );
    assert!(ep.observation.anchor.colors.is_none());
}

#[test]
fn renamed_topics() {
    let opts = ReadOptions {
        at_s: None,
        action_topic: "/anchor/points".into(),
        anchor_topic: "/action/points".into(),
    };
    let ep = read_episode(&fixture("proto_lz4.mcap"), &opts).unwrap();
    let normal = read("proto_lz4.mcap");
    assert_eq!(ep.observation.action, normal.observation.anchor);
}

#[test]
fn cut_and_corrupted_ply_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let anchor = fixture("anchor_binary.ply");
    for name in ["action_ascii.ply", "anchor_binary.ply"] {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let path = dir.path().join(name);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for i in 0..(bytes.len() + 300) {
            let data = if i < bytes.len() {
                bytes[..i].to_vec()
            } else {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let mut d = bytes.clone();
                let at = (state as usize) % d.len();
                d[at] ^= (state >> 32) as u8 | 1;
                d
            };
            std::fs::write(&path, &data).unwrap();
            if let Err(e) = read_ply_pair(&path, &anchor) {
                assert!(e.to_string().contains(name), "case {i}: {e}");
            }
        }
    }
}

/// Every prefix and many single-byte corruptions of the good fixtures: an episode or an error
/// naming the file, never a panic.
#[test]
fn cut_and_corrupted_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "json_zstd.mcap",
        "proto_lz4.mcap",
        "ros2_none.mcap",
        "scene_points.mcap",
        "ndf_demo.npz",
    ] {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let path = dir.path().join(name);
        let check = |data: &[u8], what: &str| {
            std::fs::write(&path, data).unwrap();
            match read_episode(&path, &ReadOptions::default()) {
                Ok(_) => {}
                Err(e) => {
                    let msg = e.to_string();
                    assert!(
                        msg.contains(name),
                        "{what}: error does not name the file: {msg}"
                    );
                    assert!(
                        !msg.contains("parser failed"),
                        "{what}: the parser panicked: {msg}"
                    );
                }
            }
        };
        let step = (bytes.len() / 300).max(1);
        for cut in (0..bytes.len()).step_by(step) {
            check(&bytes[..cut], &format!("{name} cut at {cut}"));
        }
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for i in 0..300 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let mut data = bytes.clone();
            let at = (state as usize) % data.len();
            data[at] ^= (state >> 32) as u8 | 1;
            check(&data, &format!("{name} flip {i} at {at}"));
        }
    }
}
