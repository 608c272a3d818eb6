//! Writer round trips: what `write_mcap` writes, `read_episode` reads back identically.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use taxposed::episode::{
    read_episode, write_mcap, Cloud, Episode, EpisodeKind, Mesh, MeshObject, Meshes, Observation,
    ReadOptions, Target,
};

fn cloud(n: usize, offset: f32, colors: bool) -> Cloud {
    let points_m: Vec<Point3<f32>> = (0..n)
        .map(|i| {
            let t = i as f32 * 0.37;
            Point3::new(
                offset + t.sin() * 0.05,
                t.cos() * 0.031,
                0.001 * i as f32 - 0.2,
            )
        })
        .collect();
    Cloud {
        colors: colors.then(|| (0..n).map(|i| [i as u8, (3 * i) as u8, 200]).collect()),
        points_m,
    }
}

fn episode(source: &Path, demo: bool) -> Episode {
    Episode {
        source: source.to_path_buf(),
        name: "3racks-0007".into(),
        task: "mug_on_rack".into(),
        kind: EpisodeKind::Sim,
        seed: Some(7),
        observation: Observation {
            action: cloud(100, 0.3, true),
            anchor: cloud(257, -0.1, false),
        },
        demo: demo.then(|| Observation {
            action: cloud(90, 0.0, false),
            anchor: cloud(257, -0.1, true),
        }),
        targets: vec![
            Target {
                name: "rack0/peg0".into(),
                transform: Isometry3::new(
                    Vector3::new(0.1, 0.2, -0.3),
                    Vector3::new(0.0, 0.0, 1.2),
                ),
            },
            Target {
                name: "rack1/peg0".into(),
                transform: Isometry3::new(
                    Vector3::new(-0.4, 0.02, 0.3),
                    Vector3::new(0.3, -0.5, 2.9),
                ),
            },
        ],
        meshes: Meshes {
            action: vec![Mesh {
                object: MeshObject::Action,
                part: "mug".into(),
                vertices_m: vec![
                    Point3::new(0.0, 0.0, 0.0),
                    Point3::new(0.1, 0.0, 0.0),
                    Point3::new(0.0, 0.1, 0.013),
                ],
                triangles: vec![[0, 1, 2]],
            }],
            anchor: vec![
                Mesh {
                    object: MeshObject::Anchor,
                    part: "rack0".into(),
                    vertices_m: vec![
                        Point3::new(1.0, 0.0, 0.0),
                        Point3::new(1.1, 0.0, 0.0),
                        Point3::new(1.0, 0.1, 0.5),
                    ],
                    triangles: vec![[0, 2, 1]],
                },
                Mesh {
                    object: MeshObject::Anchor,
                    part: "rack1".into(),
                    vertices_m: vec![
                        Point3::new(-1.0, 0.0, 0.0),
                        Point3::new(-1.1, 0.0, 0.0),
                        Point3::new(-1.0, 0.1, 0.5),
                    ],
                    triangles: vec![[0, 1, 2]],
                },
            ],
        },
        dropped_points: 0,
        warnings: Vec::new(),
    }
}

fn assert_same(read: &Episode, written: &Episode) {
    assert_eq!(read.name, written.name);
    assert_eq!(read.task, written.task);
    assert_eq!(read.kind, written.kind);
    assert_eq!(read.seed, written.seed);
    assert_eq!(
        read.observation, written.observation,
        "observation clouds differ"
    );
    assert_eq!(read.demo, written.demo, "demo clouds differ");
    assert_eq!(read.meshes, written.meshes);
    assert_eq!(read.targets.len(), written.targets.len());
    for (a, b) in read.targets.iter().zip(&written.targets) {
        assert_eq!(a.name, b.name);
        let diff = (a.transform.to_homogeneous() - b.transform.to_homogeneous())
            .abs()
            .max();
        assert!(
            diff < 1e-12,
            "target {} transform differs by {diff}",
            a.name
        );
    }
    assert_eq!(read.dropped_points, 0);
    assert!(read.warnings.is_empty(), "{:?}", read.warnings);
}

#[test]
fn round_trip_with_demo() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    let ep = episode(&path, true);
    write_mcap(&path, &ep).unwrap();
    let back = read_episode(&path, &ReadOptions::default()).unwrap();
    assert_same(&back, &ep);
    // --at before the demo's log time (1 s) picks the observation; at 1 s it picks the demo.
    let at = |s| {
        read_episode(
            &path,
            &ReadOptions {
                at_s: Some(s),
                ..ReadOptions::default()
            },
        )
        .unwrap()
    };
    assert_eq!(at(0.5).observation, ep.observation);
    assert_eq!(Some(at(1.0).observation), ep.demo);
    let err = read_episode(
        &path,
        &ReadOptions {
            at_s: Some(-1.0),
            ..ReadOptions::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("ep.mcap"), "{err}");
}

#[test]
fn round_trip_without_demo_and_leaves_no_temp_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("obs.mcap");
    let ep = episode(&path, false);
    write_mcap(&path, &ep).unwrap();
    let back = read_episode(&path, &ReadOptions::default()).unwrap();
    assert_same(&back, &ep);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("obs.mcap")]);
}

#[test]
fn refuses_empty_cloud_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let mut ep = episode(&path, false);
    ep.observation.anchor = Cloud::default();
    let err = write_mcap(&path, &ep).unwrap_err();
    assert!(
        err.to_string().contains("bad.mcap") && err.to_string().contains("anchor"),
        "{err}"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
