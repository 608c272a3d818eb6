//! The layout embedded in every recording, so it opens ready to read:
//!
//! ```text
//! ┌ scene + prior p(z|X) ┬ [latent sweep] ┬ sample k (distance | weights tabs) ┬ prior mass │ samples/target ┐
//! │   (per anchor part instead of per target where no episode has targets)      │                           │
//! ├ all K placements ────┴─ q(z|Y) (demos only) ──────────────┼ ε_R, ε_t per sample ─────────┤
//! │                                                           │ success per sample           │
//! └───────────────────────────────────────────────────────────┴ summary (text) [| sweep] ────┘
//! ```
//!
//! The time panel starts on the `sample` timeline, paused at sample 0. The Rust blueprint API
//! (0.36) cannot place the 3D camera; the viewer fits each view to its contents.

use super::entity_paths as paths;
use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintPanel, Horizontal, SelectionPanel, Spatial3DView, Tabs,
    TextDocumentView, TimePanel, TimeSeriesView, Vertical,
};

/// What the layout must provide for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayoutSpec {
    /// K, the number of samples per episode (the per-sample views list their entities).
    pub samples: usize,
    /// Some episode has a demo, so q(z|Y) gets a view.
    pub has_demo: bool,
    /// The run has a latent sweep (`--sweep`): its map sits beside the prior.
    pub sweep: bool,
    /// Some episode has ground-truth targets: the bar charts are per target; without any, they
    /// are per anchor part (found from the cloud alone), which needs no ground truth.
    pub has_targets: bool,
}

/// The blueprint for a run.
pub fn blueprint(spec: &LayoutSpec) -> Blueprint {
    let scene = Spatial3DView::new("scene + prior p(z|X)")
        .with_origin(paths::WORLD)
        .with_contents([
            format!("+ {}/**", "world/prior"),
            format!("+ {}/**", paths::TARGETS),
        ]);

    // Per sample: distance features, latent points, placement, label, correspondences; the
    // anchor meshes and targets for context. Weights go to their own tab.
    let mut distance = vec![
        format!("+ {}/anchor/**", paths::MESHES),
        format!("+ {}/**", paths::TARGETS),
    ];
    let mut weights = vec![format!("+ {}/anchor/**", paths::MESHES)];
    for k in 0..spec.samples {
        distance.push(format!("+ {}", paths::sample_latent(k)));
        distance.push(format!("+ {}/**", paths::sample_placement(k)));
        distance.push(format!("+ {}", paths::sample_label(k)));
        distance.push(format!("+ {}/**", paths::sample(k) + "/distance"));
        weights.push(format!("+ {}", paths::sample_latent(k)));
        weights.push(format!("+ {}", paths::sample_correspondences(k)));
        weights.push(format!("+ {}/**", paths::sample(k) + "/weights"));
        weights.push(format!("+ {}", paths::sample_label(k)));
    }
    let per_sample = Tabs::new([
        Spatial3DView::new("sample k: distance features + placement")
            .with_origin(paths::WORLD)
            .with_contents(distance)
            .into(),
        Spatial3DView::new("sample k: Procrustes weights + correspondences")
            .with_origin(paths::WORLD)
            .with_contents(weights)
            .into(),
    ]);
    let all = Spatial3DView::new("all placements (colour = nearest target)")
        .with_origin(paths::WORLD)
        .with_contents([
            format!("+ {}/**", paths::PLACEMENTS),
            format!("+ {}", paths::OBSERVATION_ANCHOR),
            format!("+ {}/anchor/**", paths::MESHES),
            format!("+ {}/**", paths::TARGETS),
        ]);

    let mut bottom = vec![all.into()];
    if spec.has_demo {
        bottom.push(
            Spatial3DView::new("posterior q(z|Y) (demo)")
                .with_origin("world/posterior")
                .into(),
        );
    }
    let mut top = vec![scene.into()];
    if spec.sweep {
        // The same origin and nearly the same contents' bounds as the prior view (the anchor
        // points, the action cloud, the targets and a legend column at the same place), so the
        // viewer's fit gives the two the same camera.
        top.push(
            Spatial3DView::new("latent sweep: outcome of decoding from each p_B")
                .with_origin(paths::WORLD)
                .with_contents([
                    format!("+ {}/**", paths::SWEEP),
                    format!("+ {}", paths::OBSERVATION_ACTION),
                    format!("+ {}/**", paths::TARGETS),
                ])
                .into(),
        );
    }
    top.push(per_sample.into());
    let scenes = Vertical::new([Horizontal::new(top).into(), Horizontal::new(bottom).into()]);

    let (mass, samples) = if spec.has_targets {
        (
            BarChartView::new("prior mass per target").with_origin(paths::METRIC_PRIOR_MASS),
            BarChartView::new("samples per target").with_origin(paths::METRIC_SAMPLES_PER_TARGET),
        )
    } else {
        (
            BarChartView::new("prior mass per anchor part")
                .with_origin(paths::METRIC_PRIOR_MASS_PER_PART),
            BarChartView::new("samples per anchor part")
                .with_origin(paths::METRIC_SAMPLES_PER_PART),
        )
    };
    let metrics = Vertical::new([
        Horizontal::new([mass.into(), samples.into()]).into(),
        TimeSeriesView::new("per sample: ε_R (deg), ε_t (cm)")
            .with_origin("metrics/errors")
            .into(),
        TimeSeriesView::new("per sample: success (1) / failure (0)")
            .with_origin(paths::METRIC_SUCCESS)
            .into(),
        if spec.sweep {
            Tabs::new([
                TextDocumentView::new("summary")
                    .with_origin(paths::METRIC_SUMMARY)
                    .into(),
                TextDocumentView::new("latent sweep")
                    .with_origin(paths::METRIC_SWEEP)
                    .into(),
            ])
            .into()
        } else {
            TextDocumentView::new("summary")
                .with_origin(paths::METRIC_SUMMARY)
                .into()
        },
    ])
    .with_row_shares([1.0, 1.0, 0.6, 2.6]);

    Blueprint::new(Horizontal::new([scenes.into(), metrics.into()]).with_column_shares([3.0, 1.3]))
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline(paths::TIMELINE_SAMPLE)
                .with_play_state(PlayState::Paused),
        )
        .with_auto_views(false)
}
