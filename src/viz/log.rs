//! Logging one episode and its prediction into a Rerun recording (entity paths in
//! [`super::entity_paths`]).
//!
//! Time: everything of episode `i` is logged at `episode = i`. The scene, prior, targets, all
//! placements and the bar charts are logged at `sample = 0`; sample k's own entities at
//! `sample = k`, and `world/samples/{k}` is cleared at `sample = k + 1`, so the per-sample view
//! shows one sample per step. No wall-clock timeline.

use super::analysis::{EpisodeAnalysis, SampleAnalysis};
use super::colormap::{self, LinearScale, LogScale, Rgb};
use super::entity_paths as paths;
use super::summary;
use crate::episode::{Episode, Mesh};
use crate::infer::{Prediction, Sample};
use crate::ranking::Plausibility;
use nalgebra::{Isometry3, Point3};
use rerun::external::arrow::array::{
    ArrayRef, BooleanArray, Float32Array, StringArray, UInt32Array,
};
use rerun::{AsComponents, RecordingStream};
use std::sync::Arc;

/// How many of the highest-weight pairs per side (action, anchor) are drawn as correspondences.
pub const CORRESPONDENCES_PER_SIDE: usize = 16;
/// Decades below the maximum that the prior's log colour scale spans.
pub const PRIOR_DECADES: f32 = 3.0;
/// Decades below the maximum that the Procrustes weights' log colour scale spans.
pub const WEIGHT_DECADES: f32 = 2.0;

const RADIUS_CLOUD_M: f32 = 0.0015;
pub(super) const RADIUS_HEAT_M: f32 = 0.0025;
pub(super) const RADIUS_LATENT_M: f32 = 0.009;
const RADIUS_PLACEMENT_M: f32 = 0.0018;

/// Errors while logging. Logging only fails where the recording stream does.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The recording stream refused the data.
    #[error("recording: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    /// The prediction does not fit the episode (lengths disagree).
    #[error("prediction does not fit: {0}")]
    Shape(String),
}

/// Static data logged once per recording: the view coordinates (right-handed, z up).
pub fn log_static(rec: &RecordingStream) -> Result<(), LogError> {
    rec.log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    Ok(())
}

/// Log episode number `index` of the run: scene, prior, posterior, targets, the K samples, all
/// placements and the metrics. `analysis` comes from [`EpisodeAnalysis::new`] on the same
/// episode and prediction. Sets the calling thread's `episode` and `sample` times.
pub fn log_episode(
    rec: &RecordingStream,
    index: usize,
    episode: &Episode,
    prediction: &Prediction,
    analysis: &EpisodeAnalysis,
) -> Result<(), LogError> {
    check_shapes(prediction, analysis)?;
    rec.set_time_sequence(paths::TIMELINE_EPISODE, index as i64);
    rec.set_time_sequence(paths::TIMELINE_SAMPLE, 0);
    if index > 0 {
        // The previous episode's entities (e.g. a target this episode lacks) must not linger.
        rec.log(paths::WORLD, &rerun::Clear::recursive())?;
        rec.log(paths::METRICS, &rerun::Clear::recursive())?;
    }
    log_scene(rec, episode)?;
    log_prior(rec, prediction)?;
    log_targets(rec, episode)?;
    log_all_placements(rec, episode, prediction, analysis)?;
    log_bar_charts(rec, analysis)?;
    if let Some(sweep) = &analysis.sweep {
        super::log_sweep::log_sweep(rec, episode, prediction, sweep)?;
    }
    rec.log(
        paths::METRIC_SUMMARY,
        &rerun::TextDocument::from_markdown(summary::markdown(episode, prediction, analysis)),
    )?;
    for (k, (sample, sa)) in prediction.samples.iter().zip(&analysis.samples).enumerate() {
        rec.set_time_sequence(paths::TIMELINE_SAMPLE, k as i64);
        if k > 0 {
            rec.log(paths::sample(k - 1), &rerun::Clear::recursive())?;
        }
        let rank = analysis.ranking.iter().position(|&i| i == k);
        let plaus = analysis.plausibility.get(k).zip(rank);
        log_sample(rec, k, episode, prediction, sample, sa, plaus)?;
    }
    Ok(())
}

fn check_shapes(prediction: &Prediction, analysis: &EpisodeAnalysis) -> Result<(), LogError> {
    let (na, nb) = (
        prediction.action_points_m.len(),
        prediction.anchor_points_m.len(),
    );
    let bad = |what: &str, have: usize, want: usize| {
        Err(LogError::Shape(format!(
            "{what} has {have} values for {want} points"
        )))
    };
    if !prediction.prior_action.is_empty() && prediction.prior_action.len() != na {
        return bad("prior_action", prediction.prior_action.len(), na);
    }
    if !prediction.prior_anchor.is_empty() && prediction.prior_anchor.len() != nb {
        return bad("prior_anchor", prediction.prior_anchor.len(), nb);
    }
    for (k, s) in prediction.samples.iter().enumerate() {
        for (what, have, want) in [
            ("distance_action_m", s.distance_action_m.len(), na),
            ("distance_anchor_m", s.distance_anchor_m.len(), nb),
            ("flow_action_m", s.flow_action_m.len(), na),
            ("flow_anchor_m", s.flow_anchor_m.len(), nb),
            ("weights_action", s.weights_action.len(), na),
            ("weights_anchor", s.weights_anchor.len(), nb),
        ] {
            if have != want {
                return bad(&format!("sample {k} {what}"), have, want);
            }
        }
    }
    if analysis.samples.len() != prediction.samples.len() {
        return Err(LogError::Shape(format!(
            "analysis has {} samples, prediction {}",
            analysis.samples.len(),
            prediction.samples.len()
        )));
    }
    Ok(())
}

pub(super) fn positions(points: &[Point3<f32>]) -> Vec<[f32; 3]> {
    points.iter().map(|p| [p.x, p.y, p.z]).collect()
}

fn f32_values(
    archetype: &'static str,
    field: &'static str,
    values: &[f32],
) -> rerun::DynamicArchetype {
    rerun::DynamicArchetype::new(archetype).with_component_from_data(
        field,
        Arc::new(Float32Array::from(values.to_vec())) as ArrayRef,
    )
}

pub(super) fn colors(c: impl IntoIterator<Item = Rgb>) -> Vec<rerun::Color> {
    c.into_iter()
        .map(|[r, g, b]| rerun::Color::from_rgb(r, g, b))
        .collect()
}

fn cloud(points: &[Point3<f32>], color: Rgb, radius_m: f32) -> rerun::Points3D {
    rerun::Points3D::new(positions(points))
        .with_colors([rerun::Color::from_rgb(color[0], color[1], color[2])])
        .with_radii([radius_m])
}

fn log_scene(rec: &RecordingStream, episode: &Episode) -> Result<(), LogError> {
    let obs = &episode.observation;
    for (path, c, default) in [
        (
            paths::OBSERVATION_ACTION,
            &obs.action,
            colormap::OBSERVED_ACTION,
        ),
        (
            paths::OBSERVATION_ANCHOR,
            &obs.anchor,
            colormap::OBSERVED_ANCHOR,
        ),
    ] {
        let mut pts = rerun::Points3D::new(positions(&c.points_m)).with_radii([RADIUS_CLOUD_M]);
        pts = match &c.colors {
            Some(cols) if cols.len() == c.points_m.len() => {
                pts.with_colors(colors(cols.iter().copied()))
            }
            _ => pts.with_colors(colors([default])),
        };
        rec.log(path, &pts)?;
    }
    for (object, meshes, color) in [
        ("action", &episode.meshes.action, [200u8, 160, 110, 90]),
        ("anchor", &episode.meshes.anchor, [150u8, 150, 160, 90]),
    ] {
        for m in meshes {
            rec.log(paths::mesh(object, &m.part), &mesh3d(m, color))?;
        }
    }
    Ok(())
}

fn mesh3d(m: &Mesh, rgba: [u8; 4]) -> rerun::Mesh3D {
    rerun::Mesh3D::new(positions(&m.vertices_m))
        .with_triangle_indices(
            m.triangles
                .iter()
                .map(|t| rerun::components::TriangleIndices::from(*t)),
        )
        .with_albedo_factor(rerun::datatypes::Rgba32::from_unmultiplied_rgba(
            rgba[0], rgba[1], rgba[2], rgba[3],
        ))
}

/// Points coloured by a probability (log scale), the values kept as `archetype:probability`.
fn log_probability_cloud(
    rec: &RecordingStream,
    path: &str,
    archetype: &'static str,
    points: &[Point3<f32>],
    p: &[f32],
) -> Result<LogScale, LogError> {
    let scale = LogScale::fit(p, PRIOR_DECADES);
    let pts = rerun::Points3D::new(positions(points))
        .with_colors(colors(scale.colors(p, colormap::viridis)))
        .with_radii([RADIUS_HEAT_M]);
    let values = f32_values(archetype, paths::PROBABILITY_FIELD, p);
    rec.log(path, &[&pts as &dyn AsComponents, &values])?;
    Ok(scale)
}

fn log_prior(rec: &RecordingStream, prediction: &Prediction) -> Result<(), LogError> {
    let mut anchor_scale = None;
    if !prediction.prior_action.is_empty() {
        log_probability_cloud(
            rec,
            paths::PRIOR_ACTION,
            paths::PRIOR_ARCHETYPE,
            &prediction.action_points_m,
            &prediction.prior_action,
        )?;
    }
    if !prediction.prior_anchor.is_empty() {
        anchor_scale = Some(log_probability_cloud(
            rec,
            paths::PRIOR_ANCHOR,
            paths::PRIOR_ARCHETYPE,
            &prediction.anchor_points_m,
            &prediction.prior_anchor,
        )?);
    }
    if let Some(scale) = anchor_scale {
        log_legend(rec, prediction, &scale)?;
    }
    if let Some(post) = &prediction.posterior {
        if post.action.len() == post.action_points_m.len() && !post.action.is_empty() {
            log_probability_cloud(
                rec,
                paths::POSTERIOR_ACTION,
                paths::POSTERIOR_ARCHETYPE,
                &post.action_points_m,
                &post.action,
            )?;
        }
        if post.anchor.len() == post.anchor_points_m.len() && !post.anchor.is_empty() {
            log_probability_cloud(
                rec,
                paths::POSTERIOR_ANCHOR,
                paths::POSTERIOR_ARCHETYPE,
                &post.anchor_points_m,
                &post.anchor,
            )?;
        }
    }
    Ok(())
}

/// Where a legend column goes: just past the +x side of the bounding box of the model's points
/// (world frame, metres), spanning its height (at least 5 cm).
pub(super) struct LegendColumn {
    /// x of the column.
    pub x: f32,
    /// y of the column (the box's low y).
    pub y: f32,
    /// z of the column's bottom (the box's low z).
    pub bottom_z: f32,
    /// The box's high z.
    pub top_z: f32,
    /// The column's height.
    pub height: f32,
}

/// The [`LegendColumn`] beside `prediction`'s anchor and action points; `None` without points.
pub(super) fn legend_column(prediction: &Prediction) -> Option<LegendColumn> {
    let (mut lo, mut hi) = (
        Point3::new(f32::MAX, f32::MAX, f32::MAX),
        Point3::new(f32::MIN, f32::MIN, f32::MIN),
    );
    for p in prediction
        .anchor_points_m
        .iter()
        .chain(&prediction.action_points_m)
    {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if lo.x > hi.x {
        return None;
    }
    let height = (hi.z - lo.z).max(0.05);
    Some(LegendColumn {
        x: hi.x + 0.05 * height.max(0.1),
        y: lo.y,
        bottom_z: lo.z,
        top_z: hi.z,
        height,
    })
}

/// A vertical colour bar beside the anchor's bounding box, with ticks labelled in probability.
fn log_legend(
    rec: &RecordingStream,
    prediction: &Prediction,
    scale: &LogScale,
) -> Result<(), LogError> {
    let Some(LegendColumn {
        x,
        y,
        bottom_z: lo_z,
        height,
        ..
    }) = legend_column(prediction)
    else {
        return Ok(());
    };
    const STEPS: usize = 32;
    let bar: Vec<[f32; 3]> = (0..STEPS)
        .map(|i| [x, y, lo_z + height * i as f32 / (STEPS - 1) as f32])
        .collect();
    let bar_colors = (0..STEPS).map(|i| colormap::viridis(i as f32 / (STEPS - 1) as f32));
    rec.log(
        paths::PRIOR_LEGEND,
        &rerun::Points3D::new(bar)
            .with_colors(colors(bar_colors))
            .with_radii([height / STEPS as f32 * 0.6]),
    )?;
    let ticks = [1.0f32, 2.0 / 3.0, 1.0 / 3.0, 0.0];
    let tick_pos: Vec<[f32; 3]> = ticks.iter().map(|t| [x, y, lo_z + height * t]).collect();
    let labels: Vec<String> = ticks
        .iter()
        .map(|&t| {
            let v = scale.value_at(t);
            if t == 1.0 {
                format!("p(z|X) max {v:.2e}")
            } else if t == 0.0 {
                format!("≤ {v:.1e}")
            } else {
                format!("{v:.1e}")
            }
        })
        .collect();
    rec.log(
        format!("{}/ticks", paths::PRIOR_LEGEND),
        &rerun::Points3D::new(tick_pos)
            .with_colors(colors(ticks.iter().map(|&t| colormap::viridis(t))))
            .with_radii([height / STEPS as f32])
            .with_labels(labels)
            .with_show_labels(true),
    )?;
    Ok(())
}

fn log_targets(rec: &RecordingStream, episode: &Episode) -> Result<(), LogError> {
    for (i, t) in episode.targets.iter().enumerate() {
        let placed = episode.observation.action.transformed(&t.transform);
        let c = colormap::target_color(i);
        rec.log(
            paths::target(&t.name),
            &rerun::Points3D::new(positions(&placed.points_m))
                .with_colors([rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], 110)])
                .with_radii([RADIUS_CLOUD_M])
                .with_labels([t.name.clone()])
                .with_show_labels(true),
        )?;
    }
    Ok(())
}

fn log_all_placements(
    rec: &RecordingStream,
    episode: &Episode,
    prediction: &Prediction,
    analysis: &EpisodeAnalysis,
) -> Result<(), LogError> {
    for (k, (s, sa)) in prediction.samples.iter().zip(&analysis.samples).enumerate() {
        let placed = episode.observation.action.transformed(&s.transform);
        let c = match sa.closest {
            Some((i, _)) => colormap::target_color(i),
            None => colormap::UNKNOWN,
        };
        rec.log(
            paths::placement(k),
            &cloud(&placed.points_m, c, RADIUS_PLACEMENT_M).with_labels([format!("{k}")]),
        )?;
    }
    Ok(())
}

fn log_bar_charts(rec: &RecordingStream, analysis: &EpisodeAnalysis) -> Result<(), LogError> {
    // The prior's mass in the prior's colour, sample counts in blue; each chart where it has bars.
    let mass_chart = |path: &str, mass: &[f64]| -> Result<(), LogError> {
        if !mass.is_empty() {
            rec.log(
                path,
                &rerun::BarChart::new(mass.to_vec())
                    .with_color(rerun::Color::from_rgb(253, 231, 37)),
            )?;
        }
        Ok(())
    };
    let count_chart = |path: &str, counts: &[usize]| -> Result<(), LogError> {
        if !counts.is_empty() {
            let counts: Vec<f64> = counts.iter().map(|&n| n as f64).collect();
            rec.log(
                path,
                &rerun::BarChart::new(counts).with_color(rerun::Color::from_rgb(78, 121, 167)),
            )?;
        }
        Ok(())
    };
    mass_chart(paths::METRIC_PRIOR_MASS, &analysis.target_mass)?;
    count_chart(
        paths::METRIC_SAMPLES_PER_TARGET,
        &analysis.samples_per_target,
    )?;
    mass_chart(paths::METRIC_PRIOR_MASS_PER_PART, &analysis.part_mass)?;
    count_chart(paths::METRIC_SAMPLES_PER_PART, &analysis.samples_per_part)
}

/// Lines from each of the `n` highest-weight points to its corresponding point.
fn top_pairs(weights: &[f32], n: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..weights.len()).collect();
    idx.sort_by(|&a, &b| weights[b].total_cmp(&weights[a]).then(a.cmp(&b)));
    idx.truncate(n);
    idx
}

/// One f32 value as a single-row component array.
fn scalar_f32(v: f64) -> ArrayRef {
    Arc::new(Float32Array::from(vec![v as f32]))
}

/// One u32 value as a single-row component array.
fn scalar_u32(v: usize) -> ArrayRef {
    Arc::new(UInt32Array::from(vec![v as u32]))
}

/// The [`paths::PLAUSIBILITY_ARCHETYPE`] components of one sample: its place in the ranking
/// (0 = the one a robot would execute) and what the observation says about it.
fn plausibility_values(p: &Plausibility, rank: usize) -> rerun::DynamicArchetype {
    rerun::DynamicArchetype::new(paths::PLAUSIBILITY_ARCHETYPE)
        .with_component_from_data("rank", scalar_u32(rank))
        .with_component_from_data("probe_push_m", scalar_f32(p.probe_push_m))
        .with_component_from_data("contact_m", scalar_f32(p.contact_m))
        .with_component_from_data("support_share", scalar_f32(p.support_share))
        .with_component_from_data("fit_residual_m", scalar_f32(p.fit_residual_m))
        .with_component_from_data("latent_probability", scalar_f32(p.latent_probability))
        .with_component_from_data("agreement", scalar_f32(p.agreement))
}

/// X_A at a pose a stage started from (grey, smaller than the placement), with the stage's
/// values as components.
fn log_pose_before(
    rec: &RecordingStream,
    entity: &str,
    points_m: &[Point3<f32>],
    values: &rerun::DynamicArchetype,
) -> Result<(), LogError> {
    rec.log(
        entity,
        &[
            &cloud(points_m, colormap::UNKNOWN, RADIUS_PLACEMENT_M * 0.6) as &dyn AsComponents,
            values,
        ],
    )?;
    Ok(())
}

fn log_sample(
    rec: &RecordingStream,
    k: usize,
    episode: &Episode,
    prediction: &Prediction,
    s: &Sample,
    sa: &SampleAnalysis,
    plausibility: Option<(&Plausibility, usize)>,
) -> Result<(), LogError> {
    let pa = s.latent_action_m;
    let pb = s.latent_anchor_m;
    rec.log(
        paths::sample_latent(k),
        &rerun::Points3D::new([[pa.x, pa.y, pa.z], [pb.x, pb.y, pb.z]])
            .with_colors(colors([colormap::LATENT_ACTION, colormap::LATENT_ANCHOR]))
            .with_radii([RADIUS_LATENT_M])
            .with_labels([format!("p_A (sample {k})"), format!("p_B (sample {k})")])
            .with_show_labels(true),
    )?;

    for (path, points, d) in [
        (
            paths::sample_distance_action(k),
            &prediction.action_points_m,
            &s.distance_action_m,
        ),
        (
            paths::sample_distance_anchor(k),
            &prediction.anchor_points_m,
            &s.distance_anchor_m,
        ),
    ] {
        let scale = LinearScale::fit(d);
        // Near the latent point is hot (red), far is cold (blue).
        let cols = d.iter().map(|&v| colormap::turbo(1.0 - scale.normalize(v)));
        let pts = rerun::Points3D::new(positions(points))
            .with_colors(colors(cols))
            .with_radii([RADIUS_HEAT_M]);
        let values = f32_values(paths::DISTANCE_ARCHETYPE, paths::DISTANCE_FIELD, d);
        rec.log(path, &[&pts as &dyn AsComponents, &values])?;
    }

    for (path, points, w) in [
        (
            paths::sample_weights_action(k),
            &prediction.action_points_m,
            &s.weights_action,
        ),
        (
            paths::sample_weights_anchor(k),
            &prediction.anchor_points_m,
            &s.weights_anchor,
        ),
    ] {
        let scale = LogScale::fit(w, WEIGHT_DECADES);
        let pts = rerun::Points3D::new(positions(points))
            .with_colors(colors(scale.colors(w, colormap::viridis)))
            .with_radii([RADIUS_HEAT_M]);
        let values = f32_values(paths::WEIGHT_ARCHETYPE, paths::WEIGHT_FIELD, w);
        rec.log(path, &[&pts as &dyn AsComponents, &values])?;
    }

    // Correspondences: x_i → x_i + f_i (action pairs) and y_j + g_j → y_j (anchor pairs).
    let mut strips: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut strip_colors = Vec::new();
    let mut strip_radii = Vec::new();
    let wmax = s
        .weights_action
        .iter()
        .chain(&s.weights_anchor)
        .copied()
        .fold(0.0f32, f32::max);
    let radius = |w: f32| 0.0004 + 0.0016 * if wmax > 0.0 { w / wmax } else { 0.0 };
    for i in top_pairs(&s.weights_action, CORRESPONDENCES_PER_SIDE) {
        let x = prediction.action_points_m[i];
        let to = x + s.flow_action_m[i];
        strips.push(vec![[x.x, x.y, x.z], [to.x, to.y, to.z]]);
        strip_colors.push(rerun::Color::from_rgb(255, 120, 255));
        strip_radii.push(radius(s.weights_action[i]));
    }
    for j in top_pairs(&s.weights_anchor, CORRESPONDENCES_PER_SIDE) {
        let y = prediction.anchor_points_m[j];
        let from = y + s.flow_anchor_m[j];
        strips.push(vec![[from.x, from.y, from.z], [y.x, y.y, y.z]]);
        strip_colors.push(rerun::Color::from_rgb(80, 230, 255));
        strip_radii.push(radius(s.weights_anchor[j]));
    }
    if !strips.is_empty() {
        rec.log(
            paths::sample_correspondences(k),
            &rerun::LineStrips3D::new(strips)
                .with_colors(strip_colors)
                .with_radii(strip_radii),
        )?;
    }

    if let Some(push) = &s.push {
        let before = episode.observation.action.transformed(&push.before);
        let values = rerun::DynamicArchetype::new(paths::PUSH_ARCHETYPE)
            .with_component_from_data("moved_m", scalar_f32(push.moved_m.norm()))
            .with_component_from_data("clearance_before_m", scalar_f32(push.min_distance_before_m))
            .with_component_from_data("clearance_after_m", scalar_f32(push.min_distance_after_m))
            .with_component_from_data("iterations", scalar_u32(push.iterations));
        log_pose_before(
            rec,
            &paths::sample_before_push(k),
            &before.points_m,
            &values,
        )?;
    }

    if let Some(refine) = &s.refine {
        let before = episode.observation.action.transformed(&refine.before);
        let centroid = episode
            .observation
            .action
            .centroid_m()
            .unwrap_or(Point3::origin());
        let values = rerun::DynamicArchetype::new(paths::REFINE_ARCHETYPE)
            .with_component_from_data("moved_m", scalar_f32(refine.moved_m(&centroid)))
            .with_component_from_data("turned_deg", scalar_f32(refine.turned_deg()))
            .with_component_from_data("crop_points", scalar_u32(refine.crop_m.len()));
        log_pose_before(
            rec,
            &paths::sample_before_refine(k),
            &before.points_m,
            &values,
        )?;
        rec.log(
            paths::sample_refine_crop(k),
            &cloud(
                &refine.crop_m,
                colormap::REFINE_CROP,
                RADIUS_PLACEMENT_M * 0.8,
            ),
        )?;
    }

    let placed = episode.observation.action.transformed(&s.transform);
    let color = match &sa.verdict {
        Some(v) if v.success => colormap::SUCCESS,
        Some(_) => colormap::FAILURE,
        None => colormap::UNKNOWN,
    };
    let mut label = summary::sample_line(k, episode, sa);
    if let Some((_, rank)) = plausibility {
        label.push_str(&format!(
            " (ranked {} of {})",
            rank + 1,
            prediction.samples.len()
        ));
    }
    let outcome = outcome_values(episode, sa);
    let plausibility = plausibility.map(|(p, rank)| plausibility_values(p, rank));
    let placed_cloud = cloud(&placed.points_m, color, RADIUS_PLACEMENT_M);
    let mut parts: Vec<&dyn AsComponents> = vec![&placed_cloud, &outcome];
    if let Some(v) = &plausibility {
        parts.push(v);
    }
    rec.log(paths::sample_placement(k), &parts)?;
    for m in &episode.meshes.action {
        let t = transform3d(&s.transform);
        let mesh = mesh3d(m, [color[0], color[1], color[2], 160]);
        rec.log(
            paths::sample_placement_mesh(k, &m.part),
            &[&t as &dyn AsComponents, &mesh],
        )?;
    }
    if let Some(c) = placed.centroid_m() {
        let top = placed.points_m.iter().map(|p| p.z).fold(f32::MIN, f32::max);
        rec.log(
            paths::sample_label(k),
            &rerun::Points3D::new([[c.x as f32, c.y as f32, top + 0.02]])
                .with_colors(colors([color]))
                .with_radii([0.003])
                .with_labels([label])
                .with_show_labels(true),
        )?;
    }

    if let Some((_, e)) = sa.closest {
        rec.log(
            paths::METRIC_ROTATION_ERROR_DEG,
            &rerun::Scalars::single(e.rotation_deg),
        )?;
        rec.log(
            paths::METRIC_TRANSLATION_ERROR_CM,
            &rerun::Scalars::single(e.translation_m * 100.0),
        )?;
    }
    if let Some(d) = sa.centroid_error_m {
        rec.log(
            paths::METRIC_CENTROID_ERROR_CM,
            &rerun::Scalars::single(d * 100.0),
        )?;
    }
    if let Some(v) = &sa.verdict {
        rec.log(
            paths::METRIC_SUCCESS,
            &rerun::Scalars::single(if v.success { 1.0 } else { 0.0 }),
        )?;
    }
    Ok(())
}

fn outcome_values(episode: &Episode, sa: &SampleAnalysis) -> rerun::DynamicArchetype {
    let mut a = rerun::DynamicArchetype::new(paths::OUTCOME_ARCHETYPE);
    if let Some((i, e)) = sa.closest {
        a = a
            .with_component_from_data(
                "closest_target",
                Arc::new(StringArray::from(vec![episode.targets[i].name.clone()])) as ArrayRef,
            )
            .with_component_from_data("rotation_error_deg", scalar_f32(e.rotation_deg))
            .with_component_from_data("translation_error_m", scalar_f32(e.translation_m));
    }
    if let Some(d) = sa.centroid_error_m {
        a = a.with_component_from_data("centroid_error_m", scalar_f32(d));
    }
    if let Some(v) = &sa.verdict {
        a = a
            .with_component_from_data(
                "success",
                Arc::new(BooleanArray::from(vec![v.success])) as ArrayRef,
            )
            .with_component_from_data(
                "reason",
                Arc::new(StringArray::from(vec![v.reason.clone()])) as ArrayRef,
            );
        if let Some(f) = &v.failure {
            a = a.with_component_from_data(
                "failure",
                Arc::new(StringArray::from(vec![f.clone()])) as ArrayRef,
            );
        }
    }
    a
}

/// `Transform3D` of an isometry (f64 → f32).
pub fn transform3d(iso: &Isometry3<f64>) -> rerun::Transform3D {
    let t = iso.translation.vector.cast::<f32>();
    let q = iso.rotation.cast::<f32>();
    rerun::Transform3D::from_translation_rotation(
        [t.x, t.y, t.z],
        rerun::Quaternion::from_xyzw([q.i, q.j, q.k, q.w]),
    )
}
