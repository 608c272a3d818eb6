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
        let o = gen(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().next().is_none());
}
