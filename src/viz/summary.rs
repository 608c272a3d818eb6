//! The text a person reads first: one line per sample ("sample 3: fell, 4.1 cm and 12° from
//! rack1/peg0") and a markdown summary of the episode (prior mass per target, coverage,
//! colour scales).

use super::analysis::{EpisodeAnalysis, SampleAnalysis};
use super::colormap::LogScale;
use super::log::PRIOR_DECADES;
use super::sweep::{SweepAnalysis, SweptSide};
use crate::episode::Episode;
use crate::geometry::push_out::PushOut;
use crate::infer::Prediction;
use crate::ranking::RANKING;
use std::fmt::Write as _;

/// One line about sample `k`: outcome, error to and name of the nearest target.
pub fn sample_line(k: usize, episode: &Episode, sa: &SampleAnalysis) -> String {
    let outcome = match &sa.verdict {
        Some(v) => v.reason.clone(),
        None => "not judged (no meshes for the oracle)".to_owned(),
    };
    let at_mug = sa
        .centroid_error_m
        .map(|d| format!(" ({:.1} cm at the mug's centroid)", d * 100.0))
        .unwrap_or_default();
    match sa.closest {
        Some((i, e)) => format!(
            "sample {k}: {outcome}, {:.1} cm{at_mug} and {:.0}° from {}",
            e.translation_m * 100.0,
            e.rotation_deg,
            episode.targets[i].name
        ),
        None => format!("sample {k}: {outcome}; no ground-truth targets"),
    }
}

fn count_list(v: &[usize]) -> String {
    v.iter()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(" / ")
}

fn slash_list(v: &[f64]) -> String {
    v.iter()
        .map(|m| format!("{m:.2}"))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The markdown summary shown in the metrics panel.
pub fn markdown(episode: &Episode, prediction: &Prediction, analysis: &EpisodeAnalysis) -> String {
    let mut s = String::new();
    let k = prediction.samples.len();
    let _ = writeln!(
        s,
        "## {} ({}, {} samples)\n\nsource `{}`\n",
        episode.name,
        episode.kind.as_str(),
        k,
        episode.source.display()
    );
    let n = episode.targets.len();
    if n > 0 {
        let names: Vec<&str> = episode.targets.iter().map(|t| t.name.as_str()).collect();
        if !analysis.target_mass.is_empty() {
            let _ = writeln!(
                s,
                "**prior mass {} over {n} targets** ({})\n",
                slash_list(&analysis.target_mass),
                names.join(", ")
            );
        }
        let _ = writeln!(
            s,
            "samples per target {}; coverage {}/{n} targets with a sample that lands on it\n",
            count_list(&analysis.samples_per_target),
            analysis.targets_hit()
        );
        let _ = writeln!(
            s,
            "bars in the charts, left to right: {}\n",
            names.join(", ")
        );
    } else {
        let _ = writeln!(
            s,
            "the episode has no ground-truth targets: errors and coverage are not known\n"
        );
    }
    if !analysis.part_mass.is_empty() {
        let _ = writeln!(
            s,
            "prior mass per anchor part (from the cloud alone) {} over {} part{}; samples per part {}\n",
            slash_list(&analysis.part_mass),
            analysis.part_mass.len(),
            if analysis.part_mass.len() == 1 { "" } else { "s" },
            count_list(&analysis.samples_per_part)
        );
    }
    let judged: Vec<_> = analysis
        .samples
        .iter()
        .filter_map(|a| a.verdict.as_ref())
        .collect();
    if !judged.is_empty() {
        let ok = judged.iter().filter(|v| v.success).count();
        let _ = writeln!(s, "**{ok} of {} placements succeed**\n", judged.len());
    }
    if let Some(sweep) = &analysis.sweep {
        let _ = writeln!(s, "**latent sweep: {}**\n", sweep.verdict_line());
    }
    if let Some(&top) = analysis.ranking.first() {
        let ranked: Vec<String> = analysis.ranking.iter().map(|i| i.to_string()).collect();
        let outcome = analysis.samples[top]
            .verdict
            .as_ref()
            .map_or(
                "is not judged",
                |v| if v.success { "hangs" } else { "fails" },
            );
        let _ = writeln!(
            s,
            "**ranked first (observation only): sample {top}, which {outcome}**; order by {}: {}\n",
            RANKING.describe(),
            ranked.join(", ")
        );
    }
    for (i, sa) in analysis.samples.iter().enumerate() {
        let _ = writeln!(s, "- {}", sample_line(i, episode, sa));
    }
    let pushes: Vec<PushOut> = prediction.samples.iter().filter_map(|x| x.push).collect();
    if !pushes.is_empty() && pushes.len() == prediction.samples.len() {
        let moved_mm: Vec<String> = pushes
            .iter()
            .map(|p| format!("{:.1}", p.moved_m.norm() * 1e3))
            .collect();
        let _ = writeln!(
            s,
            "\ncollision-aware push (observation only): moved {} mm per sample",
            moved_mm.join(" / ")
        );
    }
    let _ = writeln!(s, "\n### colour scales\n");
    if !prediction.prior_anchor.is_empty() {
        let scale = LogScale::fit(&prediction.prior_anchor, PRIOR_DECADES);
        let _ = writeln!(
            s,
            "- prior p(z|X): viridis on a log scale, yellow = max {:.2e}, dark purple ≤ {:.1e} ({PRIOR_DECADES} decades); the bar beside the scene is the legend",
            scale.max,
            scale.value_at(0.0)
        );
        if let (Some(ha), Some(hb)) = (analysis.action_entropy, analysis.anchor_entropy) {
            let _ = writeln!(
                s,
                "- entropy of p(z|X): action {ha:.2} nats (uniform {:.2}), anchor {hb:.2} nats (uniform {:.2})",
                (prediction.action_points_m.len().max(1) as f64).ln(),
                (prediction.anchor_points_m.len().max(1) as f64).ln()
            );
        }
    }
    let _ = writeln!(
        s,
        "- distance features ‖p − p_A‖, ‖p − p_B‖: turbo, red at the latent point, blue at the farthest point\n\
         - Procrustes weights: viridis, log scale over 2 decades below the largest weight\n\
         - placements: green success, red failure, grey not judged; in *all placements* each is coloured like the target it lands nearest"
    );
    s
}

fn side_lines(s: &mut String, episode: &Episode, what: &str, side: &SweptSide) {
    let n = side.points.len();
    match (side.success_under_prior, side.best_possible) {
        (Some(under), Some(best)) => {
            let _ = writeln!(
                s,
                "- {what}: {} of {n} latents hang the mug; success under the prior {under:.3}; best possible {best:.0}",
                side.successes()
            );
        }
        _ => {
            let _ = writeln!(s, "- {what}: {n} latents decoded, not judged (no meshes)");
        }
    }
    if !episode.targets.is_empty() && side.success_under_prior.is_some() {
        let per: Vec<String> = episode
            .targets
            .iter()
            .enumerate()
            .map(|(t, target)| {
                let reach = if side.targets_reachable.contains(&t) {
                    "reachable"
                } else {
                    "no latent reaches it"
                };
                format!(
                    "{} {:.3} ({reach})",
                    target.name, side.prior_mass_on_success[t]
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "  - prior mass on working latents per target: {}",
            per.join(", ")
        );
    }
}

/// The markdown of the latent sweep (`metrics/sweep`): what was fixed, the figures per swept
/// side, the verdict and how to read the map.
pub fn sweep_markdown(episode: &Episode, sweep: &SweepAnalysis) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "## latent sweep ({})\n", sweep.mode.as_str());
    let _ = writeln!(s, "**{}**\n", sweep.verdict_line());
    let _ = writeln!(
        s,
        "p_A fixed at action point {} (the mode of p(z_A|X), {:.3}); p_B swept over every anchor point the model sees.\n",
        sweep.fixed_action.0, sweep.fixed_action.1
    );
    side_lines(&mut s, episode, "p_B sweep", &sweep.anchor);
    if let (Some((j, pj)), Some(action)) = (sweep.fixed_anchor, &sweep.action) {
        let _ = writeln!(
            s,
            "\np_B fixed at anchor point {j} (the mode of p(z_B|X), {pj:.3}); p_A swept over every action point.\n"
        );
        side_lines(&mut s, episode, "p_A sweep", action);
    }
    let _ = writeln!(
        s,
        "\ncolours: green hangs, red collision, orange fell, purple missed_peg, yellow wrong_orientation, grey not judged. \
         Where the prior's bright points lie on green, sampling works; bright points on other colours are the prior's fault; \
         no green at all is the decoder's."
    );
    s
}
