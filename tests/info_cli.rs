//! `taxposed info` through the real binary: counts and centroids for files from other writers,
//! and one error line naming the file (and topic) for each class of bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn info(args: &[&Path], json: bool) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_taxposed"));
    cmd.arg("info");
    if json {
        cmd.arg("--json");
    }
    cmd.args(args).output().expect("run taxposed")
}

fn stderr_lines(out: &Output) -> Vec<String> {
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .map(str::to_owned)
        .collect()
}

fn assert_no_panic(out: &Output) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "panic: {err}"
    );
}

fn close(got: &Value, want: &Value) -> bool {
    let (g, w) = (got.as_array().unwrap(), want.as_array().unwrap());
    g.len() == 3 && (0..3).all(|i| (g[i].as_f64().unwrap() - w[i].as_f64().unwrap()).abs() < 1e-6)
}

#[test]
fn json_counts_and_centroids_for_files_from_other_writers() {
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("expected.json")).unwrap()).unwrap();
    let names = [
        "json_zstd.mcap",
        "proto_lz4.mcap",
        "ros2_none.mcap",
        "scene_points.mcap",
        "truncated.mcap",
        "ndf_demo.npz",
        "ndf_compressed.npz",
    ];
    let paths: Vec<PathBuf> = names.iter().map(|n| fixture(n)).collect();
    let refs: Vec<&Path> = paths.iter().map(|p| p.as_path()).collect();
    let out = info(&refs, true);
    assert_no_panic(&out);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), names.len());
    for (line, name) in lines.iter().zip(names) {
        assert!(
            line.starts_with(r#"{"format":"taxposed.info/1","#),
            "{line}"
        );
        let got: Value = serde_json::from_str(line).unwrap();
        let want = &expected[name];
        assert!(got["source"].as_str().unwrap().ends_with(name));
        assert_eq!(got["name"], want["name"], "{name}");
        assert_eq!(got["kind"], want["kind"], "{name}");
        assert_eq!(got["dropped_points"], want["dropped_points"], "{name}");
        assert_eq!(got["targets"], want["targets"], "{name}");
        assert_eq!(got["meshes"], want["meshes"], "{name}");
        for part in ["observation", "demo"] {
            if want[part].is_null() {
                assert!(got[part].is_null(), "{name} {part}");
                continue;
            }
            for role in ["action", "anchor"] {
                let (g, w) = (&got[part][role], &want[part][role]);
                assert_eq!(g["points"], w["points"], "{name} {part} {role} points");
                assert!(
                    close(&g["centroid"], &w["centroid"]),
                    "{name} {part} {role}: {g} vs {w}"
                );
            }
        }
    }
}

#[test]
fn human_summary() {
    let out = info(&[&fixture("json_zstd.mcap")], false);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("json_zstd.mcap: fixture-json (demo"),
        "{text}"
    );
    assert!(
        text.contains("action 40 points") && text.contains("anchor 60 points"),
        "{text}"
    );
    assert!(
        text.contains("rack0/peg0, rack1/peg0") && text.contains("3 non-finite"),
        "{text}"
    );
}

/// Each class of bad input: exit 1, one stderr line naming the file (and the topic where there
/// is one) and what is wrong, nothing on stdout, no panic.
#[test]
fn bad_inputs_each_get_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let missing = dir.path().join("missing.mcap");
    let unknown_ext = dir.path().join("cloud.xyz");
    std::fs::write(&unknown_ext, b"0 0 0\n").unwrap();
    let cases: Vec<(PathBuf, &str, &str)> = vec![
        (missing, "", "cannot read file"),
        (empty, "", "empty"),
        (unknown_ext, "", "unknown extension"),
        (fixture("bad_not_mcap.mcap"), "", "not a valid MCAP"),
        (fixture("bad_cut_header.mcap"), "", "truncated"),
        (
            fixture("bad_no_anchor.mcap"),
            "[/anchor/points]",
            "missing required topic",
        ),
        (
            fixture("bad_unknown_schema.mcap"),
            "[/anchor/points]",
            "unknown schema \"acme.Cloud\"",
        ),
        (
            fixture("bad_all_nan.mcap"),
            "[/action/points]",
            "no finite points",
        ),
        (
            fixture("bad_short_data.mcap"),
            "[/action/points]",
            "60 bytes, need 120",
        ),
        (fixture("bad_json.mcap"), "[/anchor/points]", "malformed"),
        (
            fixture("bad_npz_shape.npz"),
            "",
            "declares 2399999999999999976 bytes",
        ),
        (
            fixture("bad_npz_shape_compressed.npz"),
            "",
            "declares 2399999999999999976 bytes",
        ),
    ];
    for (path, topic, what) in &cases {
        let out = info(&[path], true);
        assert_no_panic(&out);
        assert_eq!(out.status.code(), Some(1), "{}", path.display());
        assert!(out.stdout.is_empty(), "{}", path.display());
        let lines = stderr_lines(&out);
        assert_eq!(lines.len(), 1, "{}: {lines:?}", path.display());
        let line = &lines[0];
        let file = path.file_name().unwrap().to_str().unwrap();
        assert!(line.contains(file), "does not name the file: {line}");
        assert!(
            line.contains(topic),
            "does not name the topic {topic}: {line}"
        );
        assert!(line.contains(what), "does not say {what:?}: {line}");
    }
}

#[test]
fn several_files_good_ones_still_reported_exit_nonzero() {
    let good_a = fixture("ros2_none.mcap");
    let bad = fixture("bad_json.mcap");
    let good_b = fixture("proto_lz4.mcap");
    let out = info(&[&good_a, &bad, &good_b], true);
    assert_no_panic(&out);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8(out.stdout.clone()).unwrap();
    let sources: Vec<String> = stdout
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["source"]
                .as_str()
                .unwrap()
                .to_owned()
        })
        .collect();
    assert_eq!(sources.len(), 2);
    assert!(sources[0].ends_with("ros2_none.mcap") && sources[1].ends_with("proto_lz4.mcap"));
    let errors = stderr_lines(&out);
    assert_eq!(errors.len(), 1);
    assert!(errors[0].contains("bad_json.mcap"));
}

#[test]
fn at_flag_picks_the_demo_message() {
    let out = Command::new(env!("CARGO_BIN_EXE_taxposed"))
        .args(["info", "--json", "--at", "1.0"])
        .arg(fixture("json_zstd.mcap"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["observation"]["action"]["points"], 35);
}
