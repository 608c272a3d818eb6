//! Every entity path, timeline and custom component name the `viz` recording uses (contracts §3).
//!
//! All spatial entities live under [`WORLD`]: world frame of the episode, metres, right-handed,
//! z up. Paths that depend on a sample index `k` or a target name are built by the functions
//! below, so the layout of the recording is defined in this one file (the README's table is
//! generated from the same list).

/// Timeline: one step per episode of the run (0, 1, …), in input order.
pub const TIMELINE_EPISODE: &str = "episode";
/// Timeline: one step per latent sample k (0..K). Scene and prior are logged at sample 0, so
/// they stay visible at every step; sample k's entities are cleared at step k + 1.
pub const TIMELINE_SAMPLE: &str = "sample";

/// Root of the 3D scene; carries the view coordinates (right-handed, z up), static.
pub const WORLD: &str = "world";
/// The observed action cloud X_A (`Points3D`, world frame).
pub const OBSERVATION_ACTION: &str = "world/observation/action";
/// The observed anchor cloud X_B (`Points3D`, world frame).
pub const OBSERVATION_ANCHOR: &str = "world/observation/anchor";
/// Root of the meshes in the observation pose: `world/meshes/{action|anchor}/{part}` (`Mesh3D`).
pub const MESHES: &str = "world/meshes";

/// p(z_A|X) on the model's action points: colours (log scale, viridis) and the probabilities as
/// the custom component [`PRIOR_ARCHETYPE`]`:`[`PROBABILITY_FIELD`].
pub const PRIOR_ACTION: &str = "world/prior/action";
/// p(z_B|X) on the model's anchor points (as [`PRIOR_ACTION`]).
pub const PRIOR_ANCHOR: &str = "world/prior/anchor";
/// The colour scale of the prior: a bar of points beside the scene, labelled with probabilities.
pub const PRIOR_LEGEND: &str = "world/prior/legend";
/// q(z_A|Y) on the demo's action points (where the episode has a demo).
pub const POSTERIOR_ACTION: &str = "world/posterior/action";
/// q(z_B|Y) on the demo's anchor points.
pub const POSTERIOR_ANCHOR: &str = "world/posterior/anchor";

/// Root of the per-sample entities, `world/samples/{k}/…`; one sample visible per `sample` step.
pub const SAMPLES: &str = "world/samples";
/// Root of all K placements at once, `world/placements/{k}` (logged at sample 0), coloured by
/// the target each lands nearest.
pub const PLACEMENTS: &str = "world/placements";
/// Root of the ground-truth placements, `world/targets/{name}` (X_A moved by each target).
pub const TARGETS: &str = "world/targets";

/// Root of the latent sweep (`--sweep`).
pub const SWEEP: &str = "world/sweep";
/// The anchor points coloured by the outcome of decoding from each as p_B (p_A fixed).
pub const SWEEP_ANCHOR: &str = "world/sweep/anchor";
/// The action points coloured by the outcome of decoding from each as p_A (`--sweep both`).
pub const SWEEP_ACTION: &str = "world/sweep/action";
/// The latent points held fixed in the sweep.
pub const SWEEP_FIXED: &str = "world/sweep/fixed_latent";
/// The sweep's colour key (labelled points beside the scene).
pub const SWEEP_LEGEND: &str = "world/sweep/legend";
/// The sweep's figures and one-line verdict (markdown).
pub const METRIC_SWEEP: &str = "metrics/sweep";
/// Archetype name of the per-point sweep values.
pub const SWEEP_ARCHETYPE: &str = "Sweep";

/// Root of the metrics (bar charts, series, text).
pub const METRICS: &str = "metrics";
/// `BarChart`: p(z_B|X) mass per target, bars in target order.
pub const METRIC_PRIOR_MASS: &str = "metrics/prior_mass";
/// `BarChart`: number of samples whose placement is nearest each target, in target order.
pub const METRIC_SAMPLES_PER_TARGET: &str = "metrics/samples_per_target";
/// `BarChart`: p(z_B|X) mass per part of the model's anchor (its racks, found from the cloud
/// alone), bars in part order; no ground truth needed.
pub const METRIC_PRIOR_MASS_PER_PART: &str = "metrics/prior_mass_per_part";
/// `BarChart`: number of samples whose p_B lies in each anchor part, in part order.
pub const METRIC_SAMPLES_PER_PART: &str = "metrics/samples_per_part";
/// `Scalars` along `sample`: ε_R of sample k to its nearest target, degrees.
pub const METRIC_ROTATION_ERROR_DEG: &str = "metrics/errors/rotation_deg";
/// `Scalars` along `sample`: ε_t of sample k to its nearest target, centimetres (so it shares
/// an axis with ε_R in degrees; the report gives metres).
pub const METRIC_TRANSLATION_ERROR_CM: &str = "metrics/errors/translation_cm";
/// `Scalars` along `sample`: how far apart sample k and its nearest target put the observed
/// mug's centroid, centimetres (ε_t at the mug, free of the world frame; the report gives
/// metres as `centroid_error_m`).
pub const METRIC_CENTROID_ERROR_CM: &str = "metrics/errors/centroid_cm";
/// `Scalars` along `sample`: 1 for a successful placement, 0 for a failed one (oracle).
pub const METRIC_SUCCESS: &str = "metrics/success";
/// `TextDocument` (markdown): the episode summary, one line per sample, and the colour scales.
pub const METRIC_SUMMARY: &str = "metrics/summary";

/// Archetype name of the prior/posterior values kept with the points.
pub const PRIOR_ARCHETYPE: &str = "Prior";
/// Archetype name of q(z|Y) values.
pub const POSTERIOR_ARCHETYPE: &str = "Posterior";
/// Field: per-point probability (f32, sums to 1 over the cloud).
pub const PROBABILITY_FIELD: &str = "probability";
/// Archetype name of the distance-feature values.
pub const DISTANCE_ARCHETYPE: &str = "Distance";
/// Field: per-point distance ‖p − p_A‖ or ‖p − p_B‖, metres (f32).
pub const DISTANCE_FIELD: &str = "distance_m";
/// Archetype name of the Procrustes weights.
pub const WEIGHT_ARCHETYPE: &str = "Procrustes";
/// Field: per-point Procrustes weight (f32, sums to 1 over the cloud).
pub const WEIGHT_FIELD: &str = "weight";
/// Archetype name of the per-sample outcome kept on the placement entity.
pub const OUTCOME_ARCHETYPE: &str = "Outcome";
/// Archetype of the collision-aware push of a sample: `moved_m`, `clearance_before_m`,
/// `clearance_after_m`, `iterations`.
pub const PUSH_ARCHETYPE: &str = "Push";
/// Archetype of the local refinement stage of a sample: `moved_m` (how far it moved the
/// observed mug's centroid), `turned_deg`, `crop_points`.
pub const REFINE_ARCHETYPE: &str = "Refine";
/// Archetype of a sample's observation-only plausibility on the placement entity: `rank` (0 =
/// first by `taxposed::ranking::RANKING`), `probe_push_m`, `contact_m`, `support_share`,
/// `fit_residual_m`, `latent_probability`, `agreement`.
pub const PLAUSIBILITY_ARCHETYPE: &str = "Plausibility";

/// `world/samples/{k}`: the root of sample k (cleared recursively at step k + 1).
pub fn sample(k: usize) -> String {
    format!("{SAMPLES}/{k}")
}

/// `world/samples/{k}/latent`: p_A and p_B of sample k, drawn large and labelled.
pub fn sample_latent(k: usize) -> String {
    format!("{SAMPLES}/{k}/latent")
}

/// `world/samples/{k}/distance/action`: ‖x_i − p_A‖ on the model's action points.
pub fn sample_distance_action(k: usize) -> String {
    format!("{SAMPLES}/{k}/distance/action")
}

/// `world/samples/{k}/distance/anchor`: ‖y_j − p_B‖ on the model's anchor points.
pub fn sample_distance_anchor(k: usize) -> String {
    format!("{SAMPLES}/{k}/distance/anchor")
}

/// `world/samples/{k}/placement`: X_A moved by T_k, green on success, red on failure, grey
/// without an oracle; the outcome kept as [`OUTCOME_ARCHETYPE`] components.
pub fn sample_placement(k: usize) -> String {
    format!("{SAMPLES}/{k}/placement")
}

/// `world/samples/{k}/placement/mesh/{part}`: the action mesh under the `Transform3D` T_k.
pub fn sample_placement_mesh(k: usize, part: &str) -> String {
    format!("{SAMPLES}/{k}/placement/mesh/{}", sanitize(part))
}

/// `world/samples/{k}/before_push`: X_A moved by the Procrustes pose, before the
/// collision-aware push (configurations with the push on), with [`PUSH_ARCHETYPE`] components.
pub fn sample_before_push(k: usize) -> String {
    format!("{SAMPLES}/{k}/before_push")
}

/// `world/samples/{k}/before_refine`: X_A at the first stage's placement (after its push),
/// before the refinement stage (models with a refiner), with [`REFINE_ARCHETYPE`] components.
pub fn sample_before_refine(k: usize) -> String {
    format!("{SAMPLES}/{k}/before_refine")
}

/// `world/samples/{k}/refine_crop`: the observed anchor points the refiner saw around the
/// first stage's placement.
pub fn sample_refine_crop(k: usize) -> String {
    format!("{SAMPLES}/{k}/refine_crop")
}

/// `world/samples/{k}/label`: one point at the placement with the outcome as its label.
pub fn sample_label(k: usize) -> String {
    format!("{SAMPLES}/{k}/label")
}

/// `world/samples/{k}/correspondences`: lines from the highest-weight points to their
/// predicted corresponding points (`LineStrips3D`).
pub fn sample_correspondences(k: usize) -> String {
    format!("{SAMPLES}/{k}/correspondences")
}

/// `world/samples/{k}/weights/action`: per-point Procrustes weights of the action pairs.
pub fn sample_weights_action(k: usize) -> String {
    format!("{SAMPLES}/{k}/weights/action")
}

/// `world/samples/{k}/weights/anchor`: per-point Procrustes weights of the anchor pairs.
pub fn sample_weights_anchor(k: usize) -> String {
    format!("{SAMPLES}/{k}/weights/anchor")
}

/// `world/placements/{k}`: sample k's placement in the all-placements view.
pub fn placement(k: usize) -> String {
    format!("{PLACEMENTS}/{k}")
}

/// `world/targets/{name}`: a ground-truth placement (`rack1/peg0` gives `world/targets/rack1/peg0`).
pub fn target(name: &str) -> String {
    format!("{TARGETS}/{}", sanitize(name))
}

/// `world/meshes/{object}/{part}`: a mesh in the observation pose.
pub fn mesh(object: &str, part: &str) -> String {
    format!("{MESHES}/{object}/{}", sanitize(part))
}

/// Keep `/` as a hierarchy separator; anything outside `[A-Za-z0-9_\-/.]` becomes `_`, so a
/// name never changes the path's meaning.
fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '/' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_matches('/');
    if s.is_empty() {
        "unnamed".to_owned()
    } else {
        s.to_owned()
    }
}

/// Every fixed path and path pattern with what it holds: the README's table.
pub const TABLE: &[(&str, &str)] = &[
    (WORLD, "view coordinates: right-handed, z up (static)"),
    (OBSERVATION_ACTION, "observed action cloud X_A"),
    (OBSERVATION_ANCHOR, "observed anchor cloud X_B"),
    (
        "world/meshes/{action|anchor}/{part}",
        "meshes in the observation pose, where the episode has them",
    ),
    (
        PRIOR_ACTION,
        "p(z_A|X) as colours (viridis, log scale); `Prior:probability` kept per point",
    ),
    (
        PRIOR_ANCHOR,
        "p(z_B|X) as colours; `Prior:probability` kept per point",
    ),
    (
        PRIOR_LEGEND,
        "colour bar of the prior, labelled with probabilities",
    ),
    (
        POSTERIOR_ACTION,
        "q(z_A|Y) on the demo (demos only); `Posterior:probability`",
    ),
    (
        POSTERIOR_ANCHOR,
        "q(z_B|Y) on the demo (demos only); `Posterior:probability`",
    ),
    (
        "world/samples/{k}/latent",
        "p_A, p_B of sample k (large, labelled)",
    ),
    (
        "world/samples/{k}/distance/action",
        "‖x − p_A‖ as colours (turbo); `Distance:distance_m`",
    ),
    (
        "world/samples/{k}/distance/anchor",
        "‖y − p_B‖ as colours; `Distance:distance_m`",
    ),
    (
        "world/samples/{k}/placement",
        "X_A moved by T_k; green success, red failure, grey unknown; `Outcome:*`",
    ),
    (
        "world/samples/{k}/placement/mesh/{part}",
        "the action mesh moved by T_k (Transform3D)",
    ),
    (
        "world/samples/{k}/before_push",
        "X_A moved by the Procrustes pose before the collision-aware push (grey); `Push:moved_m`, `Push:clearance_before_m`, `Push:clearance_after_m`, `Push:iterations`",
    ),
    (
        "world/samples/{k}/before_refine",
        "X_A at the first stage's placement before the refinement stage (grey; models with a refiner); `Refine:moved_m`, `Refine:turned_deg`, `Refine:crop_points`",
    ),
    (
        "world/samples/{k}/refine_crop",
        "the observed anchor points the refiner saw (orange)",
    ),
    (
        "world/samples/{k}/label",
        "outcome label, e.g. `sample 3: fell, 4.1 cm and 12° from rack1/peg0`",
    ),
    (
        "world/samples/{k}/correspondences",
        "lines from the highest-weight points to their corresponding points",
    ),
    (
        "world/samples/{k}/weights/action",
        "Procrustes weight per action point; `Procrustes:weight`",
    ),
    (
        "world/samples/{k}/weights/anchor",
        "Procrustes weight per anchor point; `Procrustes:weight`",
    ),
    (
        "world/placements/{k}",
        "all K placements at once, coloured by nearest target",
    ),
    (
        "world/targets/{name}",
        "ground-truth placements (X_A moved by each target)",
    ),
    (
        SWEEP_ANCHOR,
        "`--sweep`: anchor points coloured by the outcome of decoding from each as p_B (p_A fixed at the mode of p(z_A|X)); `Sweep:outcome`, `Sweep:success`, `Sweep:reason`, `Sweep:closest_target`, `Sweep:translation_error_m`, `Sweep:rotation_error_deg`, `Sweep:prior` per point",
    ),
    (
        SWEEP_ACTION,
        "`--sweep both`: action points coloured by the outcome of decoding from each as p_A (p_B fixed at its mode); same values",
    ),
    (SWEEP_FIXED, "`--sweep`: the latent points held fixed"),
    (SWEEP_LEGEND, "`--sweep`: colour key of the outcomes, with counts"),
    (
        METRIC_SWEEP,
        "`--sweep`: markdown: success under the prior, best possible, mass on success per target, verdict",
    ),
    (METRIC_PRIOR_MASS, "bar chart: prior mass per target"),
    (
        METRIC_SAMPLES_PER_TARGET,
        "bar chart: samples per nearest target",
    ),
    (
        METRIC_PRIOR_MASS_PER_PART,
        "bar chart: prior mass per part of the model's anchor (its racks, found from the cloud alone; no ground truth needed)",
    ),
    (
        METRIC_SAMPLES_PER_PART,
        "bar chart: samples whose p_B lies in each anchor part",
    ),
    (
        METRIC_ROTATION_ERROR_DEG,
        "ε_R per sample (along `sample`), degrees",
    ),
    (
        METRIC_TRANSLATION_ERROR_CM,
        "ε_t per sample (along `sample`), centimetres",
    ),
    (
        METRIC_CENTROID_ERROR_CM,
        "translation error at the observed mug's centroid per sample (along `sample`), centimetres",
    ),
    (
        METRIC_SUCCESS,
        "1 success / 0 failure per sample (along `sample`)",
    ),
    (
        METRIC_SUMMARY,
        "markdown summary: per-sample outcome, prior mass, colour scales",
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_paths_nest_under_sample_root() {
        for k in [0, 7, 15] {
            let root = sample(k);
            for p in [
                sample_latent(k),
                sample_distance_action(k),
                sample_distance_anchor(k),
                sample_placement(k),
                sample_placement_mesh(k, "mug"),
                sample_label(k),
                sample_correspondences(k),
                sample_weights_action(k),
                sample_weights_anchor(k),
            ] {
                assert!(p.starts_with(&format!("{root}/")), "{p} not under {root}");
            }
        }
        assert_eq!(sample_latent(3), "world/samples/3/latent");
    }

    #[test]
    fn names_are_sanitized_but_keep_hierarchy() {
        assert_eq!(target("rack1/peg0"), "world/targets/rack1/peg0");
        assert_eq!(target("rack 1:peg#0"), "world/targets/rack_1_peg_0");
        assert_eq!(target("/"), "world/targets/unnamed");
        assert_eq!(mesh("anchor", "rack0"), "world/meshes/anchor/rack0");
    }
}
