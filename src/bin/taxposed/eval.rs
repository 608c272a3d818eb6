//! `taxposed eval`: load the models, run `taxposed::eval::run::evaluate`, print the table,
//! write the report.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use taxposed::eval::run::{evaluate, EvalModel, EvalOptions};
use taxposed::eval::table::format_table;
use taxposed::infer::Predictor;
use taxposed::refine::Refiner;
use taxposed::sim::MugPose;

/// Arguments of `taxposed eval`.
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Weights to evaluate (`.bpk`, its `.json` config beside it); repeat for several models.
    /// Default: the shipped TAX-PoseD weights in assets/.
    #[arg(long = "model", alias = "weights")]
    pub models: Vec<PathBuf>,
    /// Table label of the `--model` in the same position (repeat in order; the models without
    /// one are labelled by their variant, e.g. `TAX-PoseD (learned prior)`). Two models of one
    /// variant need labels: the table would not tell them apart.
    #[arg(long = "label")]
    pub labels: Vec<String>,
    /// Rack counts of the test scenes, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub racks: Vec<usize>,
    /// Test scenes per rack count.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Samples per scene, K.
    #[arg(long, default_value_t = 16)]
    pub samples: usize,
    /// First test-scene seed (scene i is `episode_for(racks, seed + i, Split::Test)`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How the test scenes pose the mug: `arbitrary` (a uniform rotation, the paper's
    /// setting) or `upright` (standing on the table at a random yaw).
    #[arg(long, default_value = "arbitrary")]
    pub mug_pose: MugPose,
    #[command(flatten)]
    pub mug_mesh: crate::mug_mesh::MugMeshArgs,
    /// Write the JSON report (table rows and every sample's score) here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Worker threads for scene generation and oracle checks.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Also evaluate each learned-prior model with its prior replaced by the uniform prior
    /// (same decoder weights): the TAX-PoseD (uniform prior) row.
    #[arg(long)]
    pub with_uniform_prior: bool,
    /// Also evaluate each model that pushes its placements out of the anchor cloud with the
    /// push off (same weights): the "(no push)" ablation rows.
    #[arg(long)]
    pub without_push: bool,
    /// Also evaluate each learned-prior model with p_A at the mode of p(z_A|X) in every draw
    /// (p_B still sampled; same weights): the "(p_A at mode)" rows.
    #[arg(long)]
    pub with_action_mode: bool,
    /// Also evaluate each learned-prior model that takes p_A at its mode with p_A sampled in
    /// every draw, as the paper does (same weights): the "(p_A sampled)" rows.
    #[arg(long)]
    pub with_sampled_action: bool,
    /// Also evaluate each model that samples its anchor by spacing (`anchor_spacing_m`) with
    /// exactly `points_anchor` anchor points instead (same weights): the "(fixed N_B)" rows.
    #[arg(long)]
    pub with_fixed_anchor_points: bool,
    /// Also evaluate each model that sets a floor on its spaced anchor (`anchor_points_fewest`)
    /// with the default floor, the spacing alone (same weights): the "(spacing only)" rows.
    #[arg(long)]
    pub with_spacing_only: bool,
    /// Also evaluate each model that draws from a tempered prior (`prior_temperature`) with
    /// the learned prior as it is (same weights): the "(untempered prior)" rows.
    #[arg(long)]
    pub with_untempered_prior: bool,
    /// Also evaluate each model that draws p_B over the anchor's parts (`anchor_draws:
    /// Systematic` or `PerPart`) with K independent draws instead (same weights): the
    /// "(independent draws)" rows.
    #[arg(long)]
    pub with_independent_draws: bool,
    /// A refinement network (`.bpk` of a `cpu-refine` configuration, its `.json` beside it)
    /// applied after the push by every `--model` with a latent, in place of the one its
    /// configuration names (if any).
    #[arg(long)]
    pub refiner: Option<PathBuf>,
    /// Also evaluate each model that has a refinement stage without it (same weights): the
    /// "(no refinement)" rows.
    #[arg(long)]
    pub without_refinement: bool,
    /// Also run the latent sweep (p_B over every anchor point, p_A at the mode of p(z_A|X)) on
    /// every scene for the learned-prior models, and add its means to the table: success under
    /// the learned prior, under a uniform prior with the same decoder, and whether any latent
    /// works. N_B decodes per scene: about 12× the time of K = 16.
    #[arg(long)]
    pub sweep: bool,
    /// No per-cell progress lines.
    #[arg(long)]
    pub quiet: bool,
}

/// An ablation row of a model: the same weights under another inference setting, `None`
/// where its configuration has nothing to ablate.
type AblationRow = fn(&EvalModel) -> Option<EvalModel>;

pub fn run_eval(args: EvalArgs) -> anyhow::Result<ExitCode> {
    let paths = if args.models.is_empty() {
        vec![Predictor::default_weights()]
    } else {
        args.models.clone()
    };
    if args.labels.len() > paths.len() {
        anyhow::bail!(
            "--label: {} labels for {} --model weights; give at most one label per model, in order",
            args.labels.len(),
            paths.len()
        );
    }
    let refiner = match &args.refiner {
        Some(path) => Some((
            Refiner::load(path).with_context(|| format!("--refiner {}", path.display()))?,
            path,
        )),
        None => None,
    };
    let mut models = Vec::with_capacity(paths.len());
    for (i, path) in paths.into_iter().enumerate() {
        let mut model =
            EvalModel::load(&path).with_context(|| format!("--model {}", path.display()))?;
        if let Some((r, p)) = &refiner {
            model = model.with_refiner(r.clone(), p);
        }
        if let Some(label) = args.labels.get(i) {
            model = model.labelled(label);
        }
        let uniform = if args.with_uniform_prior {
            model.with_uniform_prior()
        } else {
            None
        };
        let ablations: Vec<EvalModel> = if args.without_push {
            [Some(&model), uniform.as_ref()]
                .into_iter()
                .flatten()
                .filter_map(EvalModel::without_push)
                .collect()
        } else {
            Vec::new()
        };
        let unrefined = if args.without_refinement {
            model.without_refinement()
        } else {
            None
        };
        // The same weights under another inference setting, each row behind its flag, in
        // table order (each is `None` where the model's configuration has nothing to ablate).
        let inference_rows: [(bool, AblationRow); 6] = [
            (args.with_action_mode, EvalModel::with_action_mode),
            (args.with_sampled_action, EvalModel::with_sampled_action),
            (
                args.with_fixed_anchor_points,
                EvalModel::with_fixed_anchor_points,
            ),
            (args.with_spacing_only, EvalModel::with_spacing_only),
            (args.with_untempered_prior, EvalModel::with_untempered_prior),
            (
                args.with_independent_draws,
                EvalModel::with_independent_draws,
            ),
        ];
        let inference_ablations: Vec<EvalModel> = inference_rows
            .into_iter()
            .filter(|&(asked, _)| asked)
            .filter_map(|(_, row)| row(&model))
            .collect();
        models.push(model);
        models.extend(inference_ablations);
        models.extend(uniform);
        models.extend(ablations);
        models.extend(unrefined);
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(m) = models.iter().find(|m| !seen.insert(m.label.as_str())) {
        anyhow::bail!(
            "--model {}: a second row labelled `{}`; give each model its own --label",
            m.weights.display(),
            m.label
        );
    }
    let opts = EvalOptions {
        racks: args.racks.clone(),
        episodes: args.episodes,
        samples: args.samples,
        mug_pose: args.mug_pose,
        seed: args.seed,
        threads: args.threads,
        verbose: !args.quiet,
        sweep: args.sweep,
        mug: args.mug_mesh.load()?,
    };
    let report = evaluate(&models, &opts)?;
    print!("{}", format_table(&report.rows));
    if let Some(path) = &args.report {
        report.write(path)?;
    }
    Ok(ExitCode::SUCCESS)
}
