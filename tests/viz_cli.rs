//! The real `viz` binary on `recordings/` episodes, its .rrd read back with Rerun's own decoder.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use taxposed::viz::entity_paths as paths;
use taxposed::viz::readback::Readback;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn recording(name: &str) -> PathBuf {
    root().join("recordings").join(name)
}

/// The shipped weights if they exist, else random weights of the CPU default config written
/// once for this test process (the structure of the recording does not depend on training).
fn weights() -> PathBuf {
    static W: OnceLock<PathBuf> = OnceLock::new();
    W.get_or_init(|| {
        let shipped = taxposed::infer::Predictor::default_weights();
        if shipped.is_file() {
            return shipped;
        }
        let dir = std::env::temp_dir().join(format!("viz-test-weights-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("random.bpk");
        let config = taxposed::model::config::ModelConfig::cpu_default();
        let p = taxposed::infer::Predictor::from_config(&config, 7);
        taxposed::model::training::save_weights(p.network(), p.config(), &path).unwrap();
        path
    })
    .clone()
}

fn viz(args: &[&std::ffi::OsStr]) -> Output {
    let w = weights();
    Command::new(env!("CARGO_BIN_EXE_viz"))
        .args(args)
        .arg("--weights")
        .arg(&w)
        .env_remove("RERUN")
        .output()
        .expect("run viz")
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn close(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
}

fn apply(m: &Value, p: [f32; 3]) -> [f32; 3] {
    let r = |i: usize, j: usize| m[i][j].as_f64().unwrap();
    std::array::from_fn(|i| {
        (r(i, 0) * p[0] as f64 + r(i, 1) * p[1] as f64 + r(i, 2) * p[2] as f64 + r(i, 3)) as f32
    })
}

#[test]
fn recording_holds_scene_prior_samples_and_agrees_with_report() {
    let d = tmp();
    let (rrd, json) = (d.path().join("out.rrd"), d.path().join("report.json"));
    let k = 4;
    let o = viz(&[
        os(&recording("2racks.mcap")),
        os("--save"),
        os(&rrd),
        os("--report"),
        os(&json),
        os("--samples"),
        os(&k.to_string()),
    ]);
    assert!(o.status.success(), "viz failed: {}", stderr(&o));
    let rb = Readback::from_file(&rrd).unwrap();
    assert_eq!(rb.recordings, 1);
    assert!(rb.blueprint_messages > 0, "no blueprint embedded");
    assert!(!rb.timelines().contains("log_time"));
    let ents = rb.entities();
    for e in [
        paths::WORLD,
        paths::OBSERVATION_ACTION,
        paths::OBSERVATION_ANCHOR,
        paths::PRIOR_ACTION,
        paths::PRIOR_ANCHOR,
        paths::METRIC_SUMMARY,
    ] {
        assert!(ents.contains(e), "missing {e}: {ents:?}");
    }
    for j in 0..k {
        for e in [
            paths::sample_latent(j),
            paths::sample_distance_action(j),
            paths::sample_distance_anchor(j),
            paths::sample_placement(j),
            paths::sample_weights_anchor(j),
            paths::placement(j),
        ] {
            assert!(ents.contains(&e), "missing {e}");
        }
    }

    // p(z|X) per object sums to 1, one value per point.
    for (path, what) in [
        (paths::PRIOR_ACTION, "action"),
        (paths::PRIOR_ANCHOR, "anchor"),
    ] {
        let p = rb.f32s(path, "Prior:probability");
        assert_eq!(p.len(), 1, "{path}");
        let pts = rb.positions(path);
        assert_eq!(
            p[0].1.len(),
            pts[0].1.len(),
            "{what}: one probability per point"
        );
        let s: f32 = p[0].1.iter().sum();
        assert!((s - 1.0).abs() < 1e-3, "{what} prior sums to {s}");
        assert!(p[0].1.iter().all(|v| *v >= 0.0 && v.is_finite()));
    }

    let report = read_json(&json);
    assert_eq!(report["format"], "taxposed.report/1");
    let ep = &report["episodes"][0];
    let samples = ep["samples"].as_array().unwrap();
    assert_eq!(samples.len(), k);
    let obs = &rb.positions(paths::OBSERVATION_ACTION)[0].1;
    assert_eq!(ep["points"]["action"].as_u64().unwrap() as usize, obs.len());
    for (j, s) in samples.iter().enumerate() {
        // Each placement cloud is T_k (from the report) applied to the observed action cloud.
        let placed = &rb.positions(&paths::sample_placement(j))[0];
        assert_eq!(placed.0 .1, Some(j as i64), "sample {j} logged at its step");
        assert_eq!(placed.1.len(), obs.len());
        for (p, x) in placed.1.iter().zip(obs) {
            let want = apply(&s["transform"], *x);
            assert!(close(*p, want, 1e-5), "sample {j}: {p:?} vs {want:?}");
        }
        // The latent points of the report are the recording's.
        let lat = &rb.positions(&paths::sample_latent(j))[0].1;
        let la: Vec<f32> = s["latent"]["action"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert!(close(lat[0], [la[0], la[1], la[2]], 1e-6));
        // Nearest target and errors agree.
        if let Some(name) = s["closest_target"].as_str() {
            let rec_name = rb.strings(&paths::sample_placement(j), "Outcome:closest_target");
            assert_eq!(rec_name[0].1, vec![name.to_owned()]);
            let e = rb.f64s(paths::METRIC_TRANSLATION_ERROR_CM, "Scalars:scalars");
            let want = s["translation_error_m"].as_f64().unwrap() * 100.0;
            assert!((e[j].1[0] - want).abs() < 1e-9);
        }
        if let Some(ok) = s["success"].as_bool() {
            assert_eq!(
                rb.bools(&paths::sample_placement(j), "Outcome:success")[0].1,
                vec![ok]
            );
        }
    }
    // Prior mass per target: the report's values are the bar chart's, and sum to 1.
    if let Some(tm) = ep["prior"]["target_mass"].as_array() {
        let mass: Vec<f64> = tm.iter().map(|t| t["mass"].as_f64().unwrap()).collect();
        assert!((mass.iter().sum::<f64>() - 1.0).abs() < 1e-3, "{mass:?}");
        assert!(ents.contains(paths::METRIC_PRIOR_MASS));
        for t in tm {
            let name = t["target"].as_str().unwrap();
            assert!(
                ents.contains(&paths::target(name)),
                "target {name} not drawn"
            );
        }
    }
    for stage in ["load", "prior", "decode", "log", "total"] {
        assert!(
            report["timing_ms"][stage].as_f64().unwrap() >= 0.0,
            "{stage}"
        );
    }
}

#[test]
fn same_seed_gives_the_same_recording() {
    let d = tmp();
    let runs: Vec<Readback> = ["a.rrd", "b.rrd"]
        .iter()
        .map(|name| {
            let out = d.path().join(name);
            let o = viz(&[
                os(&recording("2racks.mcap")),
                os("--save"),
                os(&out),
                os("--samples"),
                os("3"),
                os("--seed"),
                os("5"),
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
            Readback::from_file(&out).unwrap()
        })
        .collect();
    let (a, b) = (runs[0].content(), runs[1].content());
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y, "recordings differ");
    }
    // A different seed draws different samples.
    let out = d.path().join("c.rrd");
    let o = viz(&[
        os(&recording("2racks.mcap")),
        os("--save"),
        os(&out),
        os("--samples"),
        os("3"),
        os("--seed"),
        os("6"),
    ]);
    assert!(o.status.success());
    assert_ne!(Readback::from_file(&out).unwrap().content(), a);
}

fn assert_clean_failure(o: &Output, names: &str, dir: &Path, save: &Path) {
    let err = stderr(o);
    assert!(!o.status.success(), "should fail");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(err.contains(names), "stderr does not name {names}: {err}");
    assert!(!save.exists(), "a file was left at {}", save.display());
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".rrd"))
        .collect();
    assert!(left.is_empty(), "leftover files: {left:?}");
}

#[test]
fn bad_input_fails_cleanly_without_output() {
    let d = tmp();
    let save = d.path().join("out.rrd");
    let empty = d.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let garbage = d.path().join("garbage.mcap");
    std::fs::write(&garbage, b"this is not an mcap file at all, just text\n").unwrap();
    let unknown = d.path().join("cloud.xyz");
    std::fs::write(&unknown, b"1 2 3\n").unwrap();
    let missing = d.path().join("missing.mcap");
    for bad in [&empty, &garbage, &unknown, &missing] {
        let o = viz(&[os(bad), os("--save"), os(&save)]);
        let name = bad.file_name().unwrap().to_string_lossy().into_owned();
        assert_clean_failure(&o, &name, d.path(), &save);
    }
    // Weights that do not exist: named in the message.
    let o = Command::new(env!("CARGO_BIN_EXE_viz"))
        .args([
            os(&recording("2racks.mcap")),
            os("--save"),
            os(&save),
            os("--weights"),
            os("/nonexistent/w.bpk"),
        ])
        .output()
        .unwrap();
    assert_clean_failure(&o, "/nonexistent/w", d.path(), &save);
    // A PLY pair where one file is missing.
    let o = viz(&[
        os("--action"),
        os(&missing),
        os("--anchor"),
        os(&unknown),
        os("--save"),
        os(&save),
    ]);
    assert_clean_failure(&o, "missing", d.path(), &save);
}

#[test]
fn several_episodes_skip_the_bad_one_and_step_the_episode_timeline() {
    let d = tmp();
    let (rrd, json) = (d.path().join("many.rrd"), d.path().join("r.json"));
    let bad = d.path().join("bad.mcap");
    std::fs::write(&bad, b"\x89MCAP0\r\n truncated").unwrap();
    let good = recording("2racks.mcap");
    let o = viz(&[
        os(&good),
        os(&bad),
        os(&good),
        os("--samples"),
        os("2"),
        os("--save"),
        os(&rrd),
        os("--report"),
        os(&json),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("bad.mcap"));
    let rb = Readback::from_file(&rrd).unwrap();
    let eps: std::collections::BTreeSet<Option<i64>> = rb
        .positions(paths::OBSERVATION_ACTION)
        .into_iter()
        .map(|(t, _)| t.0)
        .collect();
    assert_eq!(eps.into_iter().collect::<Vec<_>>(), vec![Some(0), Some(1)]);
    let r = read_json(&json);
    assert_eq!(r["episodes"].as_array().unwrap().len(), 2);
    assert_eq!(r["errors"].as_array().unwrap().len(), 1);
    assert!(r["errors"][0]["source"]
        .as_str()
        .unwrap()
        .ends_with("bad.mcap"));
}

#[test]
fn stdout_streams_a_decodable_recording() {
    let d = tmp();
    let o = viz(&[
        os(&recording("1rack.mcap")),
        os("--stdout"),
        os("--samples"),
        os("2"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let path = d.path().join("piped.rrd");
    std::fs::write(&path, &o.stdout).unwrap();
    let rb = Readback::from_file(&path).unwrap();
    assert!(rb.entities().contains(&paths::sample_placement(1)));
    assert!(rb.blueprint_messages > 0);
}

#[test]
fn connect_without_a_viewer_fails_with_one_line_naming_the_url() {
    // Nothing listens on port 1 of the loopback address: the gRPC connection is refused.
    let url = "rerun+http://127.0.0.1:1/proxy";
    let o = viz(&[
        os(&recording("1rack.mcap")),
        os("--connect"),
        os(url),
        os("--samples"),
        os("2"),
    ]);
    assert!(!o.status.success(), "exit 0 with no viewer at {url}");
    let err = stderr(&o);
    let errors: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
    assert_eq!(errors.len(), 1, "{err}");
    assert!(errors[0].contains("127.0.0.1:1"), "{err}");
}

#[test]
fn sweep_logs_one_verdict_per_point_that_the_report_agrees_with_and_is_deterministic() {
    let d = tmp();
    let run = |name: &str| {
        let out = d.path().join(format!("{name}.rrd"));
        let report = d.path().join(format!("{name}.json"));
        let o = viz(&[
            os(&recording("1rack.mcap")),
            os("--save"),
            os(&out),
            os("--report"),
            os(&report),
            os("--samples"),
            os("2"),
            os("--seed"),
            os("3"),
            os("--sweep"),
            os("both"),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        (Readback::from_file(&out).unwrap(), read_json(&report))
    };
    let (rec, report) = run("a");
    let ep = &report["episodes"][0];
    let sweep = &ep["sweep"];
    let n_b = ep["model_points"]["anchor"].as_u64().unwrap() as usize;
    let n_a = ep["model_points"]["action"].as_u64().unwrap() as usize;
    assert_eq!(sweep["mode"], "both");
    let points = sweep["anchor"]["points"].as_array().unwrap();
    assert_eq!(points.len(), n_b);
    assert_eq!(sweep["action"]["points"].as_array().unwrap().len(), n_a);

    // The recording: one outcome per anchor point, at the model's anchor points, the same
    // outcomes as the report.
    let outcomes = rec.strings(paths::SWEEP_ANCHOR, "Sweep:outcome");
    assert_eq!(outcomes.len(), 1, "one row per episode");
    let outcomes = &outcomes[0].1;
    assert_eq!(outcomes.len(), n_b);
    for (o, p) in outcomes.iter().zip(points) {
        assert_eq!(o, p["outcome"].as_str().unwrap());
    }
    let prior = rec.f32s(paths::PRIOR_ANCHOR, "Prior:probability")[0]
        .1
        .clone();
    let swept_prior = rec.f32s(paths::SWEEP_ANCHOR, "Sweep:prior")[0].1.clone();
    assert_eq!(prior, swept_prior, "the sweep sits on the prior's points");
    assert_eq!(
        rec.positions(paths::SWEEP_ANCHOR)[0].1,
        rec.positions(paths::PRIOR_ANCHOR)[0].1
    );
    assert_eq!(
        rec.strings(paths::SWEEP_ACTION, "Sweep:outcome")[0].1.len(),
        n_a
    );
    // The report's figures follow from its points and the prior.
    let success: Vec<bool> = points.iter().map(|p| p["outcome"] == "hangs").collect();
    let under: f64 = prior
        .iter()
        .zip(&success)
        .filter(|(_, s)| **s)
        .map(|(&p, _)| f64::from(p))
        .sum();
    if let Some(u) = sweep["anchor"]["success_under_prior"].as_f64() {
        assert!((u - under).abs() < 1e-6, "{u} vs {under}");
        let best = if success.iter().any(|&s| s) { 1.0 } else { 0.0 };
        assert_eq!(sweep["anchor"]["best_possible"].as_f64(), Some(best));
    }
    let verdict = sweep["verdict"].as_str().unwrap();
    assert!(
        ["decoder:", "prior:", "fine:"]
            .iter()
            .any(|p| verdict.starts_with(p)),
        "{verdict}"
    );
    let summary = rec.strings(paths::METRIC_SWEEP, "TextDocument:text");
    assert!(
        summary
            .iter()
            .any(|(_, t)| t.iter().any(|s| s.contains(verdict))),
        "the sweep's text shows the verdict"
    );

    // The same seed gives the same sweep, in the recording and in the report.
    let (rec_b, report_b) = run("b");
    // The whole recording, not only the sweep's entities: no wall time may leak into it.
    assert_eq!(rec.content(), rec_b.content(), "recordings differ");
    let strip = |mut v: Value| {
        v["wall_ms"] = Value::Null;
        v
    };
    assert_eq!(
        strip(sweep.clone()),
        strip(report_b["episodes"][0]["sweep"].clone())
    );
}

#[test]
fn without_sweep_the_report_has_none_and_the_recording_no_sweep_entities() {
    let d = tmp();
    let out = d.path().join("o.rrd");
    let report = d.path().join("o.json");
    let o = viz(&[
        os(&recording("1rack.mcap")),
        os("--save"),
        os(&out),
        os("--report"),
        os(&report),
        os("--samples"),
        os("1"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read_json(&report)["episodes"][0].get("sweep").is_none());
    let rec = Readback::from_file(&out).unwrap();
    assert!(!rec.entities().iter().any(|e| e.starts_with(paths::SWEEP)));
}

#[test]
fn the_taxpose_baseline_runs_on_a_demo_episode_and_refuses_a_sweep_in_one_line() {
    let baseline = root().join("assets/baselines/taxpose-equi.bpk");
    let d = tmp();
    let out = d.path().join("o.rrd");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_viz"))
            .arg(recording("2racks.mcap"))
            .arg("--save")
            .arg(&out)
            .args(["--samples", "2", "--weights"])
            .arg(&baseline)
            .args(extra)
            .output()
            .expect("run viz")
    };
    let o = run(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.is_file());
    std::fs::remove_file(&out).unwrap();
    let o = run(&["--sweep"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("no latent to sweep"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(!out.exists(), "no output on failure");
}

#[test]
fn a_refiner_logs_its_stage_and_the_report_agrees() {
    let d = tmp();
    // A random refiner of the shipped refiner preset: what is logged does not depend on training.
    let refiner = d.path().join("refiner.bpk");
    let p = taxposed::infer::Predictor::from_config(
        &taxposed::model::config::ModelConfig::cpu_refine(),
        3,
    );
    taxposed::model::training::save_weights(p.network(), p.config(), &refiner).unwrap();
    let out = d.path().join("o.rrd");
    let report = d.path().join("o.json");
    let o = viz(&[
        os(&recording("2racks.mcap")),
        os("--save"),
        os(&out),
        os("--report"),
        os(&report),
        os("--samples"),
        os("2"),
        os("--refiner"),
        os(&refiner),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = read_json(&report);
    assert_eq!(
        r["model"]["refiner_sha256"].as_str().map(str::len),
        Some(64)
    );
    let rec = Readback::from_file(&out).unwrap();
    let entities = rec.entities();
    for (k, s) in r["episodes"][0]["samples"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let refine = &s["refine"];
        let crop = refine["crop_points"].as_u64().expect("refined") as usize;
        assert!(crop > 0);
        assert!(entities.contains(&paths::sample_before_refine(k)));
        let logged = rec.positions(&paths::sample_refine_crop(k));
        assert_eq!(logged.len(), 1);
        assert_eq!(logged[0].1.len(), crop);
        // The grey cloud is X_A at the first stage's pose, which the report gives.
        let before = rec.positions(&paths::sample_before_refine(k));
        let x0 = rec.positions(paths::OBSERVATION_ACTION)[0].1[0];
        assert!(close(
            before[0].1[0],
            apply(&refine["transform_before"], x0),
            1e-4
        ));
    }

    // --no-refine: no stage, no entities; both flags at once: a clear error.
    let o = viz(&[
        os(&recording("2racks.mcap")),
        os("--save"),
        os(&out),
        os("--report"),
        os(&report),
        os("--samples"),
        os("1"),
        os("--no-refine"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read_json(&report)["episodes"][0]["samples"][0]
        .get("refine")
        .is_none());
    let rec = Readback::from_file(&out).unwrap();
    assert!(!rec.entities().contains(&paths::sample_before_refine(0)));
    let o = viz(&[
        os(&recording("2racks.mcap")),
        os("--save"),
        os(&out),
        os("--no-refine"),
        os("--refiner"),
        os(&refiner),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--no-refine"), "{}", stderr(&o));
}
