//! The latent sweep's figures against a stub decoder whose successes are known, judged by the
//! real physics oracle; and the real decoder's sweep against its own samples.

use nalgebra::{Isometry3, Point3};
use taxposed::episode::Episode;
use taxposed::infer::{Prediction, Predictor};
use taxposed::model::config::ModelConfig;
use taxposed::sim::episode_gen::{episode_for, Split};
use taxposed::sim::oracle::Oracle;
use taxposed::viz::sweep::{
    decode_sweep, judge_sweep, LatentSweep, SweepAnalysis, SweepMode, SweepVerdicts,
};

/// Where target `t` puts the mug: its transform applied to the observed action centroid.
fn hang_point(episode: &Episode, t: usize) -> Point3<f64> {
    let c = episode.observation.action.centroid_m().unwrap();
    episode.targets[t].transform * c
}

/// The stub decoder: from p_B within `radius_m` of where a target hangs the mug, that target's
/// exact cross-pose; from anywhere else, the observed pose lifted 0.4 m (the mug drops).
fn stub_placements(
    episode: &Episode,
    prediction: &Prediction,
    radius_m: f64,
) -> (Vec<Isometry3<f64>>, Vec<Option<usize>>) {
    let lifted = Isometry3::translation(0.0, 0.0, 0.4);
    prediction
        .anchor_points_m
        .iter()
        .map(|p| {
            let p = p.cast::<f64>();
            let near = (0..episode.targets.len())
                .find(|&t| (hang_point(episode, t) - p).norm() < radius_m);
            match near {
                Some(t) => (episode.targets[t].transform, Some(t)),
                None => (lifted, None),
            }
        })
        .unzip()
}

#[test]
fn a_stub_decoder_gives_its_success_map_and_the_prior_mass_on_it() {
    let episode = episode_for(2, 3, Split::Test).unwrap();
    let oracle = Oracle::new(&episode.meshes.action, &episode.meshes.anchor).unwrap();
    for t in &episode.targets {
        assert!(
            oracle.check(&t.transform).success,
            "target {} must hang",
            t.name
        );
    }
    // A real (random) prior over the real model inputs.
    let predictor = Predictor::from_config(&ModelConfig::tiny(), 11);
    let prediction = predictor.predict(&episode.observation, 1, 0).unwrap();
    let radius_m = 0.08;
    let (placements, expected) = stub_placements(&episode, &prediction, radius_m);
    let working = expected.iter().filter(|e| e.is_some()).count();
    assert!(
        working > 0 && working < expected.len(),
        "the stub must succeed on some points and fail on others ({working})"
    );
    let sweep = LatentSweep {
        mode: SweepMode::Anchor,
        fixed_action: 0,
        anchor_placements: placements,
        fixed_anchor: None,
        action_placements: Vec::new(),
        decode_ms: 0.0,
    };
    let verdicts = judge_sweep(&oracle, &sweep);
    let analysis = SweepAnalysis::new(&episode, &prediction, &sweep, &verdicts);

    // The swept success map is exactly the stub's points.
    let got: Vec<bool> = analysis.anchor.points.iter().map(|p| p.success()).collect();
    let want: Vec<bool> = expected.iter().map(Option::is_some).collect();
    assert_eq!(got, want);
    assert!(analysis.anchor.points.iter().all(|p| p.verdict.is_some()));

    // success_under_prior is the prior mass on those points, to 1e-6.
    let mass: f64 = prediction
        .prior_anchor
        .iter()
        .zip(&expected)
        .filter(|(_, e)| e.is_some())
        .map(|(&p, _)| f64::from(p))
        .sum();
    let under = analysis.anchor.success_under_prior.unwrap();
    assert!((under - mass).abs() < 1e-6, "{under} vs {mass}");
    assert_eq!(analysis.anchor.best_possible, Some(1.0));

    // Per target: reachable exactly where the stub reaches, and the mass splits by target.
    for t in 0..episode.targets.len() {
        let m: f64 = prediction
            .prior_anchor
            .iter()
            .zip(&expected)
            .filter(|(_, e)| **e == Some(t))
            .map(|(&p, _)| f64::from(p))
            .sum();
        assert!((analysis.anchor.prior_mass_on_success[t] - m).abs() < 1e-6);
        assert_eq!(
            analysis.anchor.targets_reachable.contains(&t),
            expected.contains(&Some(t))
        );
    }
    let total: f64 = analysis.anchor.prior_mass_on_success.iter().sum();
    assert!((total - under).abs() < 1e-9);
    let line = analysis.verdict_line();
    assert!(
        line.starts_with("prior:") || line.starts_with("fine:"),
        "{line}"
    );

    // A stub that never succeeds is the decoder's fault.
    let never = LatentSweep {
        anchor_placements: vec![
            Isometry3::translation(0.0, 0.0, 0.4);
            sweep.anchor_placements.len()
        ],
        ..sweep.clone()
    };
    let v = judge_sweep(&oracle, &never);
    let a = SweepAnalysis::new(&episode, &prediction, &never, &v);
    assert_eq!(a.anchor.best_possible, Some(0.0));
    assert_eq!(a.anchor.success_under_prior, Some(0.0));
    assert_eq!(a.verdict_line(), "decoder: no latent hangs the mug");

    // Without an oracle nothing is claimed.
    let a = SweepAnalysis::new(&episode, &prediction, &sweep, &SweepVerdicts::default());
    assert_eq!(a.anchor.success_under_prior, None);
    assert!(a.verdict_line().starts_with("not judged"));
}

#[test]
fn the_real_sweep_decodes_every_point_and_agrees_with_the_samples() {
    let episode = episode_for(1, 4, Split::Test).unwrap();
    let predictor = Predictor::from_config(&ModelConfig::tiny(), 5);
    let prediction = predictor.predict(&episode.observation, 3, 9).unwrap();
    let sweep = decode_sweep(
        &predictor,
        &episode.observation,
        &prediction,
        SweepMode::Both,
    )
    .unwrap();
    assert_eq!(
        sweep.anchor_placements.len(),
        prediction.anchor_points_m.len()
    );
    assert_eq!(
        sweep.action_placements.len(),
        prediction.action_points_m.len()
    );
    let argmax = |p: &[f32]| (0..p.len()).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap();
    assert_eq!(sweep.fixed_action, argmax(&prediction.prior_action));
    assert_eq!(sweep.fixed_anchor, Some(argmax(&prediction.prior_anchor)));
    // Decoding a sample's own latent gives that sample's cross-pose.
    for s in &prediction.samples {
        let (i, j) = (s.action_index.unwrap(), s.anchor_index.unwrap());
        let t = predictor
            .decode_latents(&episode.observation, &[(i, j)], 1)
            .unwrap()[0];
        let d = t.inverse() * s.transform;
        assert!(d.translation.vector.norm() < 1e-5, "{d:?}");
        assert!(d.rotation.angle() < 1e-4, "{d:?}");
    }
    // The sweep row of a point equals decoding it alone (batching does not change it).
    let j = prediction.anchor_points_m.len() / 2;
    let alone = predictor
        .decode_latents(&episode.observation, &[(sweep.fixed_action, j)], 1)
        .unwrap()[0];
    let d = alone.inverse() * sweep.anchor_placements[j];
    assert!(d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-4);
    // Determinism.
    let again = decode_sweep(
        &predictor,
        &episode.observation,
        &prediction,
        SweepMode::Both,
    )
    .unwrap();
    assert_eq!(again.anchor_placements, sweep.anchor_placements);
    assert_eq!(again.action_placements, sweep.action_placements);
    // Out-of-range latents are errors, not panics.
    let e = predictor
        .decode_latents(&episode.observation, &[(0, 100_000)], 4)
        .unwrap_err()
        .to_string();
    assert!(e.contains("out of range"), "{e}");
}

#[test]
fn the_taxpose_baseline_has_no_latent_to_sweep() {
    let episode = episode_for(1, 4, Split::Test).unwrap();
    let config = ModelConfig::tiny().with_variant_set(taxposed::model::config::Variant::TaxPose);
    let predictor = Predictor::from_config(&config, 5);
    let prediction = predictor.predict(&episode.observation, 1, 0).unwrap();
    let e = decode_sweep(
        &predictor,
        &episode.observation,
        &prediction,
        SweepMode::Anchor,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("no latent"), "{e}");
}
