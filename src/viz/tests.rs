//! Unit tests of the logging on a synthetic episode and prediction (no model, no files).

use super::analysis::{EpisodeAnalysis, Verdict};
use super::entity_paths as paths;
use super::output::Recording;
use super::readback::Readback;
use super::report::EpisodeReport;
use crate::episode::{Cloud, Episode, EpisodeKind, Observation, Target};
use crate::infer::{Prediction, Sample, StageTiming};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use std::path::PathBuf;

/// A mug-sized action cluster at the origin and two racks at x = ±0.3; targets above each rack.
pub(crate) fn synthetic(k: usize) -> (Episode, Prediction) {
    let action: Vec<Point3<f32>> = (0..40)
        .map(|i| {
            let a = i as f32 * 0.7;
            Point3::new(0.03 * a.cos(), 0.03 * a.sin(), 0.01 * (i % 5) as f32)
        })
        .collect();
    let anchor: Vec<Point3<f32>> = (0..60)
        .map(|i| {
            let side = if i < 30 { -0.3 } else { 0.3 };
            Point3::new(
                side + 0.002 * (i % 7) as f32,
                0.003 * (i % 5) as f32,
                0.01 * (i % 30) as f32,
            )
        })
        .collect();
    let targets = vec![
        Target {
            name: "rack0/peg0".into(),
            transform: Isometry3::from_parts(
                Translation3::new(-0.3, 0.0, 0.2),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
            ),
        },
        Target {
            name: "rack1/peg0".into(),
            transform: Isometry3::translation(0.3, 0.0, 0.2),
        },
    ];
    // Prior: two peaks on the anchor (one per rack), a peak on the action.
    let mut prior_anchor = vec![1e-4f32; anchor.len()];
    prior_anchor[29] = 0.5;
    prior_anchor[59] = 0.4;
    let s: f32 = prior_anchor.iter().sum();
    prior_anchor.iter_mut().for_each(|p| *p /= s);
    let mut prior_action = vec![1e-3f32; action.len()];
    prior_action[3] = 0.9;
    let s: f32 = prior_action.iter().sum();
    prior_action.iter_mut().for_each(|p| *p /= s);

    let samples = (0..k)
        .map(|j| {
            let t = &targets[j % 2].transform;
            let jitter = Isometry3::translation(0.002 * j as f64, 0.0, 0.0);
            let transform = jitter * t;
            let (ia, ib) = (j % action.len(), (j * 7) % anchor.len());
            let pa = action[ia];
            let pb = anchor[ib];
            let iso = transform.cast::<f32>();
            let mut wa: Vec<f32> = (0..action.len()).map(|i| 1.0 + i as f32).collect();
            let s: f32 = wa.iter().sum();
            wa.iter_mut().for_each(|w| *w /= s);
            let wb = vec![1.0 / anchor.len() as f32; anchor.len()];
            Sample {
                action_index: Some(ia),
                anchor_index: Some(ib),
                latent_action_m: pa,
                latent_anchor_m: pb,
                distance_action_m: action.iter().map(|p| (p - pa).norm()).collect(),
                distance_anchor_m: anchor.iter().map(|p| (p - pb).norm()).collect(),
                flow_action_m: action.iter().map(|p| iso * p - p).collect(),
                flow_anchor_m: anchor
                    .iter()
                    .map(|_| Vector3::new(0.0, 0.0, 0.01))
                    .collect(),
                weights_action: wa,
                weights_anchor: wb,
                transform,
                push: None,
                refine: None,
            }
        })
        .collect();
    let episode = Episode {
        source: PathBuf::from("synthetic.mcap"),
        name: "synthetic-2racks".into(),
        task: "mug_on_rack".into(),
        kind: EpisodeKind::Sim,
        seed: Some(1),
        observation: Observation {
            action: Cloud::from_points(action.clone()),
            anchor: Cloud::from_points(anchor.clone()),
        },
        demo: None,
        targets,
        meshes: Default::default(),
        dropped_points: 0,
        warnings: vec![],
    };
    let prediction = Prediction {
        action_points_m: action,
        anchor_points_m: anchor,
        prior_action,
        prior_anchor,
        posterior: None,
        samples,
        timing: StageTiming::default(),
    };
    (episode, prediction)
}

fn verdicts(k: usize) -> Vec<Option<Verdict>> {
    (0..k)
        .map(|j| {
            Some(if j == 1 {
                Verdict {
                    success: false,
                    failure: Some("fell".into()),
                    reason: "fell".into(),
                }
            } else {
                Verdict {
                    success: true,
                    failure: None,
                    reason: "success".into(),
                }
            })
        })
        .collect()
}

fn record(episode: &Episode, prediction: &Prediction, analysis: &EpisodeAnalysis) -> Readback {
    let (rec, storage) = Recording::memory("test").unwrap();
    super::log_episode(rec.stream(), 0, episode, prediction, analysis).unwrap();
    rec.finish().unwrap();
    Readback::from_msgs(storage.take()).unwrap()
}

#[test]
fn analysis_finds_nearest_targets_and_mass() {
    let (ep, pred) = synthetic(4);
    let a = EpisodeAnalysis::new(&ep, &pred, &verdicts(4));
    let nearest: Vec<usize> = a.samples.iter().map(|s| s.closest.unwrap().0).collect();
    assert_eq!(nearest, vec![0, 1, 0, 1]);
    assert_eq!(a.samples_per_target, vec![2, 2]);
    assert_eq!(a.targets_hit(), 2);
    // Nearest is not enough: failed placements cover nothing.
    let all_fail: Vec<Option<Verdict>> = (0..4)
        .map(|_| {
            Some(Verdict {
                success: false,
                failure: Some("fell".into()),
                reason: "fell".into(),
            })
        })
        .collect();
    assert_eq!(EpisodeAnalysis::new(&ep, &pred, &all_fail).targets_hit(), 0);
    // Rack 0 (x = -0.3) holds the 0.5 peak, rack 1 the 0.4 peak.
    assert_eq!(a.target_mass.len(), 2);
    assert!((a.target_mass.iter().sum::<f64>() - 1.0).abs() < 1e-5);
    assert!(a.target_mass[0] > a.target_mass[1], "{:?}", a.target_mass);
    // The anchor's two columns are its parts, found without the targets: the same masses.
    assert_eq!(a.part_mass.len(), 2);
    for (part, target) in a.part_mass.iter().zip(&a.target_mass) {
        assert!((part - target).abs() < 1e-9, "{:?}", a.part_mass);
    }
    // p_B of the 4 samples: anchor points 0, 7, 14 and 21, all in the first column.
    assert_eq!(a.samples_per_part, vec![4, 0]);
    assert!((a.samples[2].closest.unwrap().1.translation_m - 0.004).abs() < 1e-9);
    // A pure shift moves the mug's centroid by as much as the origin.
    let at_mug = a.samples[2].centroid_error_m.unwrap();
    assert!((at_mug - 0.004).abs() < 1e-9, "{at_mug}");
}

#[test]
fn recording_holds_the_contract_entities_and_values() {
    let k = 4;
    let (ep, pred) = synthetic(k);
    let a = EpisodeAnalysis::new(&ep, &pred, &verdicts(k));
    let rb = record(&ep, &pred, &a);
    let ents = rb.entities();
    for e in [
        paths::WORLD,
        paths::OBSERVATION_ACTION,
        paths::OBSERVATION_ANCHOR,
        paths::PRIOR_ACTION,
        paths::PRIOR_ANCHOR,
        paths::PRIOR_LEGEND,
        paths::METRIC_PRIOR_MASS,
        paths::METRIC_SAMPLES_PER_TARGET,
        paths::METRIC_SUMMARY,
        paths::METRIC_ROTATION_ERROR_DEG,
        paths::METRIC_SUCCESS,
        "world/targets/rack0/peg0",
        "world/targets/rack1/peg0",
    ] {
        assert!(ents.contains(e), "missing {e}; have {ents:?}");
    }
    for j in 0..k {
        for e in [
            paths::sample_latent(j),
            paths::sample_distance_action(j),
            paths::sample_distance_anchor(j),
            paths::sample_placement(j),
            paths::sample_correspondences(j),
            paths::sample_weights_action(j),
            paths::placement(j),
        ] {
            assert!(ents.contains(&e), "missing {e}");
        }
    }
    // Probabilities kept with the points, summing to 1.
    let p = rb.f32s(paths::PRIOR_ANCHOR, "Prior:probability");
    assert_eq!(p.len(), 1);
    assert_eq!(p[0].1.len(), pred.anchor_points_m.len());
    assert!((p[0].1.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    assert_eq!(p[0].0, (Some(0), Some(0)));
    // Distance values of sample 2, at sample step 2.
    let d = rb.f32s(&paths::sample_distance_anchor(2), "Distance:distance_m");
    assert_eq!(d.len(), 1);
    assert_eq!(d[0].0, (Some(0), Some(2)));
    assert_eq!(d[0].1, pred.samples[2].distance_anchor_m);
    // Each placement is T_k applied to the observation.
    for (j, s) in pred.samples.iter().enumerate() {
        let got = rb.positions(&paths::sample_placement(j));
        assert_eq!(got.len(), 1);
        let want = ep.observation.action.transformed(&s.transform);
        for (g, w) in got[0].1.iter().zip(&want.points_m) {
            assert!((Point3::from(*g) - w).norm() < 1e-6);
        }
    }
    // Outcome kept on the placement entity.
    let r = rb.strings(&paths::sample_placement(1), "Outcome:failure");
    assert_eq!(r[0].1, vec!["fell".to_owned()]);
    let ok = rb.bools(&paths::sample_placement(0), "Outcome:success");
    assert_eq!(ok[0].1, vec![true]);
    // Per-sample errors along `sample`.
    let errs = rb.f64s(paths::METRIC_TRANSLATION_ERROR_CM, "Scalars:scalars");
    assert_eq!(errs.len(), k);
    assert!(errs
        .iter()
        .enumerate()
        .all(|(j, (t, _))| t.1 == Some(j as i64)));
    assert!((errs[2].1[0] - 0.4).abs() < 1e-9, "{errs:?}");
    let at_mug = rb.f64s(paths::METRIC_CENTROID_ERROR_CM, "Scalars:scalars");
    assert_eq!(at_mug.len(), k);
    for (j, (_, v)) in at_mug.iter().enumerate() {
        let want = a.samples[j].centroid_error_m.unwrap() * 100.0;
        assert!((v[0] - want).abs() < 1e-4, "sample {j}: {v:?} vs {want}");
    }
    assert!(!rb.timelines().contains("log_time"), "{:?}", rb.timelines());
}

#[test]
fn report_agrees_with_analysis() {
    let k = 4;
    let (ep, pred) = synthetic(k);
    let a = EpisodeAnalysis::new(&ep, &pred, &verdicts(k));
    let r = EpisodeReport::new(&ep, &pred, &a, Default::default());
    let v = serde_json::to_value(&r).unwrap();
    assert_eq!(v["samples"][1]["failure"], "fell");
    assert_eq!(v["samples"][1]["success"], false);
    assert_eq!(v["samples"][0]["closest_target"], "rack0/peg0");
    assert_eq!(v["coverage"]["targets_hit"], 2);
    assert_eq!(v["prior"]["target_mass"][1]["target"], "rack1/peg0");
    assert_eq!(v["prior"]["samples_per_part"], serde_json::json!([4, 0]));
    let part_mass = v["prior"]["part_mass"][0].as_f64().unwrap();
    assert!((part_mass - a.part_mass[0]).abs() < 1e-12);
    let m = &v["samples"][2]["transform"];
    assert_eq!(m[3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    assert!((m[0][3].as_f64().unwrap() - (-0.296)).abs() < 1e-9);
}

#[test]
fn shape_mismatch_is_an_error_not_a_panic() {
    let (ep, mut pred) = synthetic(2);
    pred.samples[1].weights_anchor.pop();
    let a = EpisodeAnalysis::new(&ep, &pred, &[]);
    let (rec, _storage) = Recording::memory("test").unwrap();
    let err = super::log_episode(rec.stream(), 0, &ep, &pred, &a).unwrap_err();
    assert!(err.to_string().contains("weights_anchor"), "{err}");
}

#[test]
fn no_targets_no_oracle_still_logs() {
    let (mut ep, pred) = synthetic(3);
    ep.targets.clear();
    let a = EpisodeAnalysis::new(&ep, &pred, &[]);
    assert!(a.target_mass.is_empty());
    let rb = record(&ep, &pred, &a);
    assert!(rb.entities().contains(&paths::sample_placement(2)));
    assert!(!rb.entities().contains(paths::METRIC_PRIOR_MASS));
    // The per-part charts need no targets.
    assert!(rb.entities().contains(paths::METRIC_PRIOR_MASS_PER_PART));
    assert!(rb.entities().contains(paths::METRIC_SAMPLES_PER_PART));
    let r = EpisodeReport::new(&ep, &pred, &a, Default::default());
    let v = serde_json::to_value(&r).unwrap();
    assert!(v["coverage"].is_null());
    assert!(v["samples"][0]["closest_target"].is_null());
    assert!(v["prior"]["target_mass"].is_null());
    // The parts need no targets: a demo or a live cloud still gets the mass per part.
    assert_eq!(v["prior"]["part_mass"].as_array().map(Vec::len), Some(2));
    // Without a prior (TAX-Pose) there is nothing to split.
    let mut no_prior = pred.clone();
    no_prior.prior_anchor.clear();
    no_prior.prior_action.clear();
    let a = EpisodeAnalysis::new(&ep, &no_prior, &[]);
    assert!(a.part_mass.is_empty() && a.samples_per_part.is_empty());
    let v =
        serde_json::to_value(EpisodeReport::new(&ep, &no_prior, &a, Default::default())).unwrap();
    assert!(v["prior"]["part_mass"].is_null());
    assert!(v["prior"]["samples_per_part"].is_null());
}

#[test]
fn save_is_atomic_and_reads_back() {
    use super::output::Output;
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("out.rrd");
    let (ep, pred) = synthetic(4);
    let a = EpisodeAnalysis::new(&ep, &pred, &verdicts(4));
    let rec = Recording::open(&Output::Save(target.clone()), "atomic").unwrap();
    super::log_episode(rec.stream(), 0, &ep, &pred, &a).unwrap();
    rec.send_blueprint(&super::LayoutSpec {
        samples: 4,
        has_demo: false,
        sweep: false,
        has_targets: true,
    })
    .unwrap();
    assert!(!target.exists(), "target must not appear before finish");
    assert_eq!(rec.finish().unwrap().saved, Some(target.clone()));
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names,
        vec![std::ffi::OsString::from("out.rrd")],
        "temporary file left behind"
    );
    let rb = Readback::from_file(&target).unwrap();
    assert!(rb.blueprint_messages > 0);
    assert!(rb.entities().contains(&paths::sample_placement(3)));
    if let Some(keep) = std::env::var_os("VIZ_TEST_KEEP_RRD") {
        std::fs::copy(&target, keep).unwrap();
    }

    // Dropped unfinished: nothing at the target, no temporary file.
    let target2 = dir.path().join("never.rrd");
    let rec = Recording::open(&Output::Save(target2.clone()), "dropped").unwrap();
    super::log_episode(rec.stream(), 0, &ep, &pred, &a).unwrap();
    drop(rec);
    assert!(!target2.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn the_push_is_logged_before_and_after_with_how_far_it_moved() {
    let (ep, mut pred) = synthetic(2);
    let before = pred.samples[0].transform;
    let moved = Vector3::new(0.0, 0.0, 0.004);
    pred.samples[0].push = Some(crate::geometry::push_out::PushOut {
        before,
        after: Translation3::from(moved) * before,
        moved_m: moved,
        min_distance_before_m: 0.001,
        min_distance_after_m: 0.006,
        iterations: 3,
    });
    pred.samples[0].transform = Translation3::from(moved) * before;
    let a = EpisodeAnalysis::new(&ep, &pred, &verdicts(2));
    let rb = record(&ep, &pred, &a);
    let ents = rb.entities();
    assert!(ents.contains(&paths::sample_before_push(0)), "{ents:?}");
    assert!(
        !ents.contains(&paths::sample_before_push(1)),
        "no push, no entity"
    );
    let path = paths::sample_before_push(0);
    let got = rb.f32s(&path, "Push:moved_m");
    assert_eq!(got.len(), 1);
    assert!((got[0].1[0] - 0.004).abs() < 1e-7, "{got:?}");
    let after = rb.f32s(&path, "Push:clearance_after_m");
    assert!((after[0].1[0] - 0.006).abs() < 1e-7);
    // The grey cloud is the pre-push placement: 4 mm below the logged placement.
    let pre = rb.positions(&path);
    let post = rb.positions(&paths::sample_placement(0));
    let dz = post[0].1[0][2] - pre[0].1[0][2];
    assert!((dz - 0.004).abs() < 1e-5, "{dz}");
    let report = EpisodeReport::new(&ep, &pred, &a, Default::default());
    let push = report.samples[0].push.as_ref().expect("push in the report");
    assert!((push.moved_m - 0.004).abs() < 1e-12);
    assert!(report.samples[1].push.is_none());
}

#[test]
fn the_layout_shows_the_per_part_charts_where_no_episode_has_targets() {
    use super::output::Output;
    let dir = tempfile::tempdir().unwrap();
    let (ep, pred) = synthetic(4);
    let a = EpisodeAnalysis::new(&ep, &pred, &verdicts(4));
    let origins_with = |has_targets: bool| {
        let target = dir.path().join(format!("layout-{has_targets}.rrd"));
        let rec = Recording::open(&Output::Save(target.clone()), "layout").unwrap();
        super::log_episode(rec.stream(), 0, &ep, &pred, &a).unwrap();
        rec.send_blueprint(&super::LayoutSpec {
            samples: 4,
            has_demo: false,
            sweep: false,
            has_targets,
        })
        .unwrap();
        rec.finish().unwrap();
        let values = Readback::from_file(&target).unwrap().blueprint_values();
        let names = |path: &str| values.iter().any(|v| v.contains(path));
        (
            names(paths::METRIC_PRIOR_MASS_PER_PART),
            names(paths::METRIC_SAMPLES_PER_PART),
            names(paths::METRIC_SAMPLES_PER_TARGET),
        )
    };
    assert_eq!(origins_with(true), (false, false, true));
    assert_eq!(origins_with(false), (true, true, false));
}
