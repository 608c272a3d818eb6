//! Logging the latent sweep (`viz --sweep`): the swept points coloured by outcome, with the
//! per-point values kept, the fixed latents, a colour key and the figures (entity paths in
//! [`super::entity_paths`]). Logged at `sample = 0`, like the prior it sits beside.

use super::colormap::{self, sweep_color, SWEEP_OUTCOMES};
use super::entity_paths as paths;
use super::log::{colors, legend_column, positions, LogError, RADIUS_HEAT_M, RADIUS_LATENT_M};
use super::summary::sweep_markdown;
use super::sweep::{SweepAnalysis, SweptSide};
use crate::episode::Episode;
use crate::infer::Prediction;
use nalgebra::Point3;
use rerun::external::arrow::array::{ArrayRef, BooleanArray, Float32Array, StringArray};
use rerun::{AsComponents, RecordingStream};
use std::sync::Arc;

/// Log `sweep` (of `prediction` on `episode`).
pub fn log_sweep(
    rec: &RecordingStream,
    episode: &Episode,
    prediction: &Prediction,
    sweep: &SweepAnalysis,
) -> Result<(), LogError> {
    log_side(
        rec,
        paths::SWEEP_ANCHOR,
        episode,
        &prediction.anchor_points_m,
        &prediction.prior_anchor,
        &sweep.anchor,
    )?;
    if let Some(action) = &sweep.action {
        log_side(
            rec,
            paths::SWEEP_ACTION,
            episode,
            &prediction.action_points_m,
            &prediction.prior_action,
            action,
        )?;
    }
    let mut fixed = Vec::new();
    let mut fixed_colors = Vec::new();
    let mut labels = Vec::new();
    if let Some(p) = prediction.action_points_m.get(sweep.fixed_action.0) {
        fixed.push(*p);
        fixed_colors.push(colormap::LATENT_ACTION);
        labels.push(format!(
            "p_A fixed (mode of p(z_A|X), {:.3})",
            sweep.fixed_action.1
        ));
    }
    if let Some((j, pj)) = sweep.fixed_anchor {
        if let Some(p) = prediction.anchor_points_m.get(j) {
            fixed.push(*p);
            fixed_colors.push(colormap::LATENT_ANCHOR);
            labels.push(format!("p_B fixed for the p_A sweep ({pj:.3})"));
        }
    }
    rec.log(
        paths::SWEEP_FIXED,
        &rerun::Points3D::new(positions(&fixed))
            .with_colors(colors(fixed_colors))
            .with_radii([RADIUS_LATENT_M])
            .with_labels(labels)
            .with_show_labels(true),
    )?;
    log_legend(rec, prediction, sweep)?;
    rec.log(
        paths::METRIC_SWEEP,
        &rerun::TextDocument::from_markdown(sweep_markdown(episode, sweep)),
    )?;
    Ok(())
}

fn log_side(
    rec: &RecordingStream,
    path: &str,
    episode: &Episode,
    points: &[Point3<f32>],
    prior: &[f32],
    side: &SweptSide,
) -> Result<(), LogError> {
    if side.points.len() != points.len() {
        return Err(LogError::Shape(format!(
            "{path}: {} swept placements for {} points",
            side.points.len(),
            points.len()
        )));
    }
    let pts = rerun::Points3D::new(positions(points))
        .with_colors(colors(side.points.iter().map(|p| sweep_color(p.outcome()))))
        .with_radii([RADIUS_HEAT_M]);
    let strings = |f: &dyn Fn(usize) -> String| {
        Arc::new(StringArray::from(
            (0..side.points.len()).map(f).collect::<Vec<_>>(),
        )) as ArrayRef
    };
    let floats = |f: &dyn Fn(usize) -> f32| {
        Arc::new(Float32Array::from(
            (0..side.points.len()).map(f).collect::<Vec<_>>(),
        )) as ArrayRef
    };
    let sp = &side.points;
    let values = rerun::DynamicArchetype::new(paths::SWEEP_ARCHETYPE)
        .with_component_from_data("outcome", strings(&|j| sp[j].outcome().to_owned()))
        .with_component_from_data(
            "success",
            Arc::new(BooleanArray::from(
                sp.iter().map(|p| p.success()).collect::<Vec<_>>(),
            )) as ArrayRef,
        )
        .with_component_from_data(
            "reason",
            strings(&|j| {
                sp[j]
                    .verdict
                    .as_ref()
                    .map_or_else(|| "not judged".to_owned(), |v| v.reason.clone())
            }),
        )
        .with_component_from_data(
            "closest_target",
            strings(&|j| {
                sp[j]
                    .closest
                    .map_or_else(String::new, |(t, _)| episode.targets[t].name.clone())
            }),
        )
        .with_component_from_data(
            "translation_error_m",
            floats(&|j| {
                sp[j]
                    .closest
                    .map_or(f32::NAN, |(_, e)| e.translation_m as f32)
            }),
        )
        .with_component_from_data(
            "rotation_error_deg",
            floats(&|j| {
                sp[j]
                    .closest
                    .map_or(f32::NAN, |(_, e)| e.rotation_deg as f32)
            }),
        )
        .with_component_from_data(
            "prior",
            floats(&|j| prior.get(j).copied().unwrap_or(f32::NAN)),
        );
    rec.log(path, &[&pts as &dyn AsComponents, &values])?;
    Ok(())
}

/// A column of labelled points beside the scene's bounding box: each outcome that occurs, with
/// its count over the anchor sweep.
fn log_legend(
    rec: &RecordingStream,
    prediction: &Prediction,
    sweep: &SweepAnalysis,
) -> Result<(), LogError> {
    let Some(col) = legend_column(prediction) else {
        return Ok(());
    };
    let present: Vec<(&str, usize)> = SWEEP_OUTCOMES
        .iter()
        .map(|&o| {
            let n = sweep
                .anchor
                .points
                .iter()
                .filter(|p| p.outcome() == o)
                .count();
            (o, n)
        })
        .filter(|(_, n)| *n > 0)
        .collect();
    let rows = present.len().max(1);
    let pos: Vec<[f32; 3]> = (0..present.len())
        .map(|i| {
            [
                col.x,
                col.y,
                col.top_z - col.height * i as f32 / rows as f32,
            ]
        })
        .collect();
    rec.log(
        paths::SWEEP_LEGEND,
        &rerun::Points3D::new(pos)
            .with_colors(colors(present.iter().map(|(o, _)| sweep_color(o))))
            .with_radii([RADIUS_LATENT_M * 0.8])
            .with_labels(
                present
                    .iter()
                    .map(|(o, n)| format!("p_B → {o} ({n})"))
                    .collect::<Vec<_>>(),
            )
            .with_show_labels(true),
    )?;
    Ok(())
}
