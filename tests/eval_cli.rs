//! `taxposed eval` end to end: a tiny model (two training steps) on a few unseen test scenes.

use std::path::Path;
use std::process::Command;

/// The binary under test: `CARGO_BIN_EXE_taxposed`, or `TAXPOSED_BIN` where set (for a copy of
/// the binary when several checkouts share one target directory).
fn bin() -> String {
    std::env::var("TAXPOSED_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_taxposed").to_string())
}

/// Two training steps of `config` (a preset or a JSON file) into `out`; the weights' path.
fn train_two_steps(config: &std::ffi::OsStr, out: &Path) -> std::path::PathBuf {
    let o = Command::new(bin())
        .args(["train", "--config"])
        .arg(config)
        .args([
            "--steps",
            "2",
            "--batch",
            "2",
            "--snapshot-every",
            "0",
            "--quiet",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.join("taxposed.bpk")
}

/// `eval` arguments for one 1-rack scene, 2 samples, one thread, no progress lines.
const ONE_SMALL_SCENE: [&str; 9] = [
    "--racks",
    "1",
    "--episodes",
    "1",
    "--samples",
    "2",
    "--threads",
    "1",
    "--quiet",
];

fn tiny_weights(dir: &Path) -> std::path::PathBuf {
    train_two_steps("tiny".as_ref(), &dir.join("run"))
}

#[test]
fn eval_prints_the_table_and_writes_the_report() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let report = tmp.path().join("eval.json");
    let o = Command::new(bin())
        .args([
            "eval",
            "--racks",
            "1,2",
            "--episodes",
            "2",
            "--samples",
            "3",
            "--seed",
            "4",
            "--with-uniform-prior",
            "--quiet",
        ])
        .arg("--model")
        .arg(&weights)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 2 + 4, "{table}"); // header, rule, 2 models x 2 rack counts
    assert!(lines[2].starts_with("TAX-PoseD (learned prior)"), "{table}");
    assert!(
        lines[4].starts_with("TAX-PoseD (uniform prior) (same weights)"),
        "{table}"
    );

    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["format"], "taxposed.eval/1");
    let rows = r["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for row in rows {
        for key in ["place_success", "best_of_k_success", "coverage"] {
            let v = row[key].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&v), "{key} = {v}");
        }
        assert!(row["place_success"].as_f64() <= row["best_of_k_success"].as_f64());
        let mass: f64 = row["prior_mass_per_rack"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .sum();
        assert!(mass > 0.5 && mass <= 1.0 + 1e-6, "prior mass {mass}");
    }
    // Uniform prior: the mass follows the anchor points, not the network.
    let cells = r["cells"].as_array().unwrap();
    assert_eq!(cells[0]["episodes"].as_array().unwrap().len(), 2);
    assert_eq!(
        cells[0]["episodes"][0]["samples"].as_array().unwrap().len(),
        3
    );
    assert!(cells[0]["episodes"][0]["name"]
        .as_str()
        .unwrap()
        .contains("test"));
    assert_eq!(r["mug_pose"], "arbitrary");
}

#[test]
fn upright_test_scenes_are_named_and_recorded_and_bad_poses_are_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let report = tmp.path().join("eval.json");
    let eval = |pose: &str, report: &Path| {
        Command::new(bin())
            .args(["eval", "--racks", "2", "--episodes", "1", "--samples", "2"])
            .args(["--quiet", "--mug-pose", pose, "--model"])
            .arg(&weights)
            .arg("--report")
            .arg(report)
            .output()
            .unwrap()
    };
    let o = eval("upright", &report);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["mug_pose"], "upright");
    let name = r["cells"][0]["episodes"][0]["name"].as_str().unwrap();
    assert!(name.ends_with("-upright"), "{name}");

    let bad = tmp.path().join("bad.json");
    let o = eval("sideways", &bad);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("sideways") && err.contains("upright"), "{err}");
    assert!(!bad.exists());
}

/// `--mug-mesh`: the real mug of `assets/meshes/` in every test scene, named in the scenes and
/// the report; a mesh that is not a mug is one line and no report.
#[test]
fn a_mug_mesh_is_in_every_test_scene_and_a_bad_one_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let mesh = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/meshes/pybullet_mug.obj");
    let eval = |mesh: &Path, report: &Path| {
        Command::new(bin())
            .args([
                "eval",
                "--racks",
                "2",
                "--episodes",
                "1",
                "--samples",
                "2",
                "--quiet",
            ])
            .arg("--mug-mesh")
            .arg(mesh)
            .arg("--model")
            .arg(&weights)
            .arg("--report")
            .arg(report)
            .output()
            .unwrap()
    };
    let report = tmp.path().join("eval.json");
    let o = eval(&mesh, &report);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["mug_mesh"], "pybullet_mug");
    let name = r["cells"][0]["episodes"][0]["name"].as_str().unwrap();
    assert!(name.ends_with("-pybullet_mug"), "{name}");

    let flat = tmp.path().join("flat.obj");
    std::fs::write(&flat, "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n").unwrap();
    let bad = tmp.path().join("bad.json");
    let o = eval(&flat, &bad);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("flat.obj") && err.trim_end().lines().count() == 1,
        "{err}"
    );
    assert!(!bad.exists());
}

#[test]
fn missing_weights_is_one_clear_line_and_no_report() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("eval.json");
    let o = Command::new(bin())
        .args(["eval", "--episodes", "1", "--model"])
        .arg(tmp.path().join("nope.bpk"))
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("nope") && err.lines().count() == 1, "{err}");
    assert!(!report.exists());
}

#[test]
fn eval_finds_the_shipped_weights_from_any_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("eval.json");
    let o = Command::new(bin())
        .current_dir(tmp.path())
        .arg("eval")
        .args(ONE_SMALL_SCENE)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let weights = r["models"][0]["weights"].as_str().unwrap();
    assert!(weights.ends_with("assets/taxposed.bpk"), "{weights}");
    assert_eq!(r["models"][0]["variant"], "learned_prior");
}

#[test]
fn eval_sweep_adds_its_columns_for_the_learned_prior_only() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let report = tmp.path().join("eval.json");
    let o = Command::new(bin())
        .args(["eval", "--racks", "1", "--episodes", "2", "--samples", "2"])
        .args(["--seed", "4", "--with-uniform-prior", "--sweep", "--quiet"])
        .arg("--model")
        .arg(&weights)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = table.lines().collect();
    assert!(
        lines[0].ends_with("sweep: prior  uniform  any latent"),
        "{table}"
    );
    assert!(lines[3].ends_with('-'), "uniform row has no sweep: {table}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let sweep = &r["rows"][0]["sweep"];
    for key in ["success_under_prior", "uniform_share", "best_possible"] {
        let v = sweep[key].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&v), "{key} = {v}");
    }
    // The row is the mean of its episodes.
    let eps = r["cells"][0]["episodes"].as_array().unwrap();
    let mean: f64 = eps
        .iter()
        .map(|e| e["sweep"]["success_under_prior"].as_f64().unwrap())
        .sum::<f64>()
        / eps.len() as f64;
    assert!((mean - sweep["success_under_prior"].as_f64().unwrap()).abs() < 1e-12);
    assert!(r["rows"][1].get("sweep").is_none());
}

#[test]
fn models_of_one_variant_need_labels_and_get_them_in_their_rows() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let eval = |extra: &[&str]| {
        Command::new(bin())
            .args(["eval", "--racks", "1", "--episodes", "1", "--samples", "2"])
            .args(["--seed", "4", "--quiet", "--model"])
            .arg(&weights)
            .arg("--model")
            .arg(&weights)
            .args(extra)
            .output()
            .unwrap()
    };

    // Two rows that the table would not tell apart: refused in one line, before any scene.
    let o = eval(&[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.lines().count() == 1 && err.contains("--label") && err.contains("learned prior"),
        "{err}"
    );
    assert!(o.stdout.is_empty());

    // More labels than models: one line.
    let o = eval(&["--label", "a", "--label", "b", "--label", "c"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.lines().count() == 1 && err.contains("3 labels for 2"),
        "{err}"
    );

    // Each label names its model's rows, and the uniform-prior row says whose decoder it shares.
    let o = eval(&[
        "--label",
        "trained upright",
        "--label",
        "trained arbitrary",
        "--with-uniform-prior",
    ]);
    assert_rows_start_with(
        &o,
        &[
            "trained upright ",
            "trained upright (uniform prior) ",
            "trained arbitrary ",
            "trained arbitrary (uniform prior) ",
        ],
    );
}

/// `o` succeeded and its table has exactly one row per prefix, in order, each starting with it.
fn assert_rows_start_with(o: &std::process::Output, prefixes: &[&str]) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    let rows: Vec<&str> = table.lines().skip(2).collect();
    assert_eq!(rows.len(), prefixes.len(), "{table}");
    for (row, prefix) in rows.iter().zip(prefixes) {
        assert!(row.starts_with(prefix), "{prefix}: {table}");
    }
}

/// A copy of `weights` (and its configuration) in `dir/name/` with `edit` applied to the
/// configuration: the same network under another inference setting.
fn with_config_edit(
    weights: &Path,
    dir: &Path,
    name: &str,
    edit: impl FnOnce(&mut serde_json::Value),
) -> std::path::PathBuf {
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(weights.with_extension("json")).unwrap())
            .unwrap();
    edit(&mut config);
    let dir = dir.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(weights, dir.join("taxposed.bpk")).unwrap();
    std::fs::write(dir.join("taxposed.json"), config.to_string()).unwrap();
    dir.join("taxposed.bpk")
}

/// A tiny refiner (`refine_crop`, TAX-Pose) trained for two steps from a JSON configuration.
fn tiny_refiner(dir: &Path) -> std::path::PathBuf {
    let first = tiny_weights(&dir.join("first"));
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(first.with_extension("json")).unwrap())
            .unwrap();
    config["name"] = "tiny-refine".into();
    config["variant"] = "TaxPose".into();
    config["refine_crop"] = serde_json::json!({
        "radius_m": 0.05, "max_offset_m": 0.04, "max_angle_deg": 20.0, "dense_points": 400
    });
    let json = dir.join("tiny-refine.json");
    std::fs::write(&json, config.to_string()).unwrap();
    train_two_steps(json.as_os_str(), &dir.join("refiner"))
}

#[test]
fn a_refiner_adds_its_stage_and_its_ablation_row_and_a_wrong_one_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let refiner = tiny_refiner(tmp.path());
    let report = tmp.path().join("eval.json");
    let o = Command::new(bin())
        .args(["eval", "--model"])
        .arg(&weights)
        .arg("--refiner")
        .arg(&refiner)
        .arg("--without-refinement")
        .args(ONE_SMALL_SCENE)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("(no refinement)"), "{table}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let models = r["models"].as_array().unwrap();
    assert_eq!(models.len(), 2);
    assert_eq!(models[0]["refiner_sha256"].as_str().map(str::len), Some(64));
    assert!(models[1].get("refiner_sha256").is_none());

    // A first-stage network given as the refiner.
    let bad = tmp.path().join("bad.json");
    let o = Command::new(bin())
        .args(["eval", "--episodes", "1", "--model"])
        .arg(&weights)
        .arg("--refiner")
        .arg(&weights)
        .arg("--report")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("not a refiner") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!bad.exists());
}

#[test]
fn a_floor_on_the_spaced_anchor_has_its_ablation_row_and_a_floor_below_k_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let with_floor = |fewest: usize| {
        with_config_edit(&weights, tmp.path(), &format!("floor-{fewest}"), |c| {
            c["anchor_spacing_m"] = 0.03.into();
            c["anchor_points_fewest"] = fewest.into();
        })
    };
    let eval = |model: &Path| {
        Command::new(bin())
            .args(["eval", "--model"])
            .arg(model)
            .args(["--with-fixed-anchor-points", "--with-spacing-only"])
            .args(ONE_SMALL_SCENE)
            .output()
            .unwrap()
    };
    assert_rows_start_with(
        &eval(&with_floor(40)),
        &[
            "TAX-PoseD (learned prior) ",
            "TAX-PoseD (learned prior) (fixed N_B)",
            "TAX-PoseD (learned prior) (spacing only)",
        ],
    );

    // Without a floor (and without a spacing) neither ablation has a row.
    let o = eval(&weights);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 3);

    // The tiny network has k = 8: a floor of 4 points cannot make its kNN graph.
    let o = eval(&with_floor(4));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("anchor_points_fewest"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_tempered_prior_has_its_ablation_row_and_a_temperature_of_zero_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let with_temperature = |name: &str, t: f64| {
        with_config_edit(&weights, tmp.path(), name, |c| {
            c["prior_temperature"] = t.into();
        })
    };
    let eval = |model: &Path| {
        Command::new(bin())
            .args(["eval", "--model"])
            .arg(model)
            .arg("--with-untempered-prior")
            .args(ONE_SMALL_SCENE)
            .output()
            .unwrap()
    };
    assert_rows_start_with(
        &eval(&with_temperature("warm", 2.0)),
        &[
            "TAX-PoseD (learned prior) ",
            "TAX-PoseD (learned prior) (untempered prior)",
        ],
    );
    // Without a temperature there is no ablation row.
    assert_rows_start_with(&eval(&weights), &["TAX-PoseD (learned prior) "]);

    let o = eval(&with_temperature("frozen", 0.0));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("prior_temperature"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn systematic_draws_have_their_ablation_row_and_an_unknown_kind_is_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let weights = tiny_weights(tmp.path());
    let with_draws = |name: &str, kind: &str| {
        with_config_edit(&weights, tmp.path(), name, |c| {
            c["anchor_draws"] = kind.into();
        })
    };
    let eval = |model: &Path| {
        Command::new(bin())
            .args(["eval", "--model"])
            .arg(model)
            .arg("--with-independent-draws")
            .args(ONE_SMALL_SCENE)
            .output()
            .unwrap()
    };
    for kind in ["Systematic", "PerPart"] {
        assert_rows_start_with(
            &eval(&with_draws(kind, kind)),
            &[
                "TAX-PoseD (learned prior) ",
                "TAX-PoseD (learned prior) (independent draws)",
            ],
        );
    }
    // Independent draws are the paper's: there is nothing to ablate.
    assert_rows_start_with(
        &eval(&with_draws("independent", "Independent")),
        &["TAX-PoseD (learned prior) "],
    );
    assert_rows_start_with(&eval(&weights), &["TAX-PoseD (learned prior) "]);

    let o = eval(&with_draws("unknown", "Stratified"));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("Stratified"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
