//! `taxposed gen` end to end: files that read back as sim episodes whose targets pass the
//! oracle, deterministic output, and one clear line for bad input.

use std::path::Path;
use std::process::Command;

use taxposed::episode::{read_episode, EpisodeKind, ReadOptions};
use taxposed::sim::Oracle;

fn gen(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_taxposed"))
        .arg("gen")
        .args(args)
        .output()
        .expect("run taxposed")
}

/// `gen ARGS` fails with one line on stderr that contains `needle`.
fn fails_in_one_line(args: &[&str], needle: &str) {
    let o = gen(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: {stderr}");
}

#[test]
fn writes_sim_episodes_whose_targets_hang() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("eps");
    let o = gen(&[
        "--racks",
        "2",
        "--episodes",
        "2",
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in ["2racks-test-0005.mcap", "2racks-test-0006.mcap"] {
        let path = out.join(name);
        let episode = read_episode(&path, &ReadOptions::default()).expect("reads back");
        assert_eq!(episode.kind, EpisodeKind::Sim);
        assert_eq!(
            episode.seed,
            Some(if name.contains("0005") { 5 } else { 6 })
        );
        let demo = episode.demo.as_ref().expect("a demo Y");
        assert_eq!(episode.observation.action.len(), 1500);
        assert_eq!(demo.anchor.len(), 2000);
        assert_eq!(episode.meshes.action.len(), 1);
        assert_eq!(episode.meshes.anchor.len(), 2);
        assert!(episode.targets.len() >= 2 && episode.targets.len() <= 4);
        assert!(episode.targets.iter().all(|t| t.name.starts_with("rack")));
        // Every target (the demo's among them) hangs, judged from the file's own meshes.
        let oracle = Oracle::new(&episode.meshes.action, &episode.meshes.anchor).expect("oracle");
        for target in &episode.targets {
            let outcome = oracle.check(&target.transform);
            assert!(outcome.success, "{name} {}: {outcome}", target.name);
        }
        // The demo's mug is where one target puts the observed mug (centroids within 2 cm;
        // the cameras sample the two frames independently).
        let y = demo.action.centroid_m().unwrap();
        let x = episode.observation.action.centroid_m().unwrap();
        let closest = episode
            .targets
            .iter()
            .map(|t| (t.transform * x - y).norm())
            .fold(f64::MAX, f64::min);
        assert!(closest < 0.02, "{closest}");
    }
}

#[test]
fn output_is_deterministic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for d in [&a, &b] {
        let o = gen(&["--racks", "1", "--seed", "3", "--out", d.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let read = |d: &Path| {
        let mut e = read_episode(&d.join("1rack-test-0003.mcap"), &ReadOptions::default())
            .expect("reads back");
        e.source = Default::default();
        e
    };
    let (ea, eb) = (read(&a), read(&b));
    assert!(ea == eb, "two runs with the same seed differ");
}

#[test]
fn bad_input_gives_one_line_and_fails() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let under_file = file.join("sub");
    let out = dir.path().join("o");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--racks", "0", "--out", out.to_str().unwrap()],
            "--racks",
        ),
        (
            vec!["--racks", "-2", "--out", out.to_str().unwrap()],
            "--racks",
        ),
        (
            vec!["--racks", "99", "--out", out.to_str().unwrap()],
            "--racks",
        ),
        (
            vec![
                "--racks",
                "1",
                "--episodes",
                "0",
                "--out",
                out.to_str().unwrap(),
            ],
            "--episodes",
        ),
        (
            vec![
                "--racks",
                "1",
                "--episodes",
                "-3",
                "--out",
                out.to_str().unwrap(),
            ],
            "--episodes",
        ),
        (
            vec![
                "--racks",
                "1",
                "--seed",
                "-1",
                "--out",
                out.to_str().unwrap(),
            ],
            "--seed",
        ),
        (
            vec!["--racks", "1", "--out", file.to_str().unwrap()],
            "not a directory",
        ),
        (
            vec!["--racks", "1", "--out", under_file.to_str().unwrap()],
            "--out",
        ),
    ];
    for (args, needle) in cases {
        fails_in_one_line(&args, needle);
    }
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().next().is_none());
}

/// The real mug of PyBullet's data (`assets/meshes/pybullet_mug.obj`), not our procedural
/// family: its handle's opening is measured from the mesh, and every target hangs.
#[test]
fn a_real_mug_mesh_gives_episodes_whose_targets_hang() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("eps");
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/meshes/pybullet_mug.obj");
    let o = gen(&[
        "--racks",
        "2",
        "--episodes",
        "3",
        "--seed",
        "40",
        "--mug-mesh",
        mesh.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for seed in 40..43 {
        let path = out.join(format!("2racks-test-{seed:04}-pybullet_mug.mcap"));
        let episode = read_episode(&path, &ReadOptions::default()).expect("reads back");
        assert_eq!(episode.meshes.action.len(), 1);
        // The mug is the file's mesh (welded: 446 vertices, 864 triangles), moved rigidly.
        assert_eq!(episode.meshes.action[0].vertices_m.len(), 446);
        assert_eq!(episode.meshes.action[0].triangles.len(), 864);
        assert!(episode.targets.len() >= 2);
        let oracle = Oracle::new(&episode.meshes.action, &episode.meshes.anchor).expect("oracle");
        for target in &episode.targets {
            let outcome = oracle.check(&target.transform);
            assert!(
                outcome.success,
                "{} {}: {outcome}",
                path.display(),
                target.name
            );
        }
    }
}

#[test]
fn bad_mug_meshes_give_one_line_and_fail() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("o");
    let corrupt = dir.path().join("corrupt.obj");
    std::fs::write(&corrupt, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n").unwrap();
    // A closed box: no handle to hang it by.
    let cube = dir.path().join("cube.obj");
    std::fs::write(
        &cube,
        "v 0 0 0\nv 0.08 0 0\nv 0.08 0.08 0\nv 0 0.08 0\nv 0 0 0.1\nv 0.08 0 0.1\nv 0.08 0.08 0.1\nv 0 0.08 0.1\n\
         f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n",
    )
    .unwrap();
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/meshes/pybullet_mug.obj");
    let missing = dir.path().join("missing.obj");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![missing.display().to_string()], "missing.obj"),
        (
            vec![corrupt.display().to_string()],
            "corrupt.obj: line 4: vertex index 7",
        ),
        (vec![cube.display().to_string()], "no handle opening"),
        // The real mug read as if it were in millimetres: 0.12 mm across.
        (
            vec![
                mesh.display().to_string(),
                "--mug-scale".into(),
                "0.001".into(),
            ],
            "m across",
        ),
        (
            vec![
                mesh.display().to_string(),
                "--mug-scale".into(),
                "-1".into(),
            ],
            "scale",
        ),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["--racks", "1", "--out", out.to_str().unwrap(), "--mug-mesh"];
        args.extend(extra.iter().map(String::as_str));
        fails_in_one_line(&args, needle);
        assert!(!out.exists() || std::fs::read_dir(&out).unwrap().next().is_none());
    }
}
