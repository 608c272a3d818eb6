//! The run over several episodes: a loader thread reads files, the calling thread runs the model,
//! a logger thread runs the oracle and writes the recording; bounded channels let the three
//! overlap (episode i is judged and logged while episode i + 1 is decoded).
//! Episodes are logged in input order (the `episode` timeline), so the recording does not depend
//! on thread timing. A bad input is reported on stderr, recorded in the report's `errors`, and
//! skipped.

use crate::args::Input;
use anyhow::Result;
use crossbeam::channel::bounded;
use std::time::Instant;
use taxposed::episode::Episode;
use taxposed::infer::Prediction;
use taxposed::sim::{Oracle, SimError};
use taxposed::viz::report::{EpisodeReport, InputError, Timing};
use taxposed::viz::sweep::{LatentSweep, SweepAnalysis, SweepVerdicts};
use taxposed::viz::{log_episode, EpisodeAnalysis, LayoutSpec, Recording, Verdict};

/// What the model stage produces for one episode.
pub struct Predicted {
    /// The model's belief.
    pub prediction: Prediction,
    /// The oracle's verdict per sample (`None` where it could not judge).
    pub verdicts: Vec<Option<Verdict>>,
    /// The episode's oracle, built by the model stage beside the model, for `judge` to take;
    /// `None` where the episode has no meshes to judge with.
    pub oracle: Option<Result<Oracle, SimError>>,
    /// Oracle wall time, ms: the checks (the oracle was built beside the model).
    pub oracle_ms: f64,
    /// The latent sweep's placements (`--sweep`), decoded by the model stage.
    pub sweep: Option<LatentSweep>,
    /// The oracle's verdicts on them, filled by `judge`.
    pub sweep_verdicts: SweepVerdicts,
}

/// The stages, supplied by the caller (the real readers and model, or fakes in tests).
pub trait Stages: Sync {
    /// Read one input.
    fn load(&self, input: &Input) -> Result<Episode>;
    /// Predict one episode (runs on the calling thread); `verdicts` left empty, `oracle` built.
    fn predict(&self, episode: &Episode) -> Result<Predicted>;
    /// Judge the placements of one prediction (runs on the logger thread): fills `verdicts`
    /// and `oracle_ms`.
    fn judge(&self, episode: &Episode, predicted: &mut Predicted);
}

/// The outcome of a run.
pub struct RunResult {
    /// Report entries of the episodes that were logged, in input order.
    pub episodes: Vec<EpisodeReport>,
    /// Inputs that failed.
    pub errors: Vec<InputError>,
    /// Stage times summed over episodes.
    pub timing: Timing,
    /// Some episode had a demo.
    pub has_demo: bool,
    /// Some episode had ground-truth targets.
    pub has_targets: bool,
}

struct Loaded {
    index: usize,
    input: Input,
    episode: Result<Episode>,
    load_ms: f64,
}

struct ToLog {
    index: usize,
    episode: Episode,
    predicted: Predicted,
    load_ms: f64,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn report_error(errors: &mut Vec<InputError>, input: &Input, e: &anyhow::Error) {
    let line = crate::one_line(e);
    let source = input.describe();
    // Reader errors already start with the file's name; don't print it twice.
    if line.starts_with(&source) {
        eprintln!("viz: skipped {line}");
    } else {
        eprintln!("viz: skipped {source}: {line}");
    }
    errors.push(InputError {
        source,
        error: line,
    });
}

/// Run every input through the stages into `recording` (K = `samples`).
pub fn run(
    stages: &dyn Stages,
    inputs: &[Input],
    recording: &Recording,
    samples: usize,
) -> Result<RunResult> {
    let (load_tx, load_rx) = bounded::<Loaded>(2);
    let (log_tx, log_rx) = bounded::<ToLog>(2);
    let stream = recording.stream();

    std::thread::scope(|scope| {
        // Loader.
        scope.spawn(move || {
            for (index, input) in inputs.iter().enumerate() {
                let t = Instant::now();
                let episode = stages.load(input);
                let loaded = Loaded {
                    index,
                    input: input.clone(),
                    episode,
                    load_ms: ms(t),
                };
                if load_tx.send(loaded).is_err() {
                    break;
                }
            }
        });

        // Oracle + logger: in arrival order, which is input order (one loader, one model stage).
        let logger = scope.spawn(move || -> Result<RunResult> {
            let mut reports = Vec::new();
            let mut timing = Timing::default();
            let mut has_demo = false;
            let mut has_targets = false;
            let mut errors = Vec::new();
            let mut logged = 0usize;
            for mut item in log_rx {
                stages.judge(&item.episode, &mut item.predicted);
                let t = Instant::now();
                let mut analysis = EpisodeAnalysis::new(
                    &item.episode,
                    &item.predicted.prediction,
                    &item.predicted.verdicts,
                );
                analysis.sweep = item.predicted.sweep.as_ref().map(|sw| {
                    SweepAnalysis::new(
                        &item.episode,
                        &item.predicted.prediction,
                        sw,
                        &item.predicted.sweep_verdicts,
                    )
                });
                if let Err(e) = log_episode(
                    stream,
                    logged,
                    &item.episode,
                    &item.predicted.prediction,
                    &analysis,
                ) {
                    let e = anyhow::Error::from(e).context(format!("episode {}", item.index));
                    report_error(
                        &mut errors,
                        &Input::Episode(item.episode.source.clone()),
                        &e,
                    );
                    continue;
                }
                logged += 1;
                has_demo |= item.predicted.prediction.posterior.is_some();
                has_targets |= !item.episode.targets.is_empty();
                let pt = item.predicted.prediction.timing;
                let mut et = Timing {
                    model_load: 0.0,
                    load: item.load_ms,
                    prepare: pt.prepare_ms,
                    prior: pt.prior_ms,
                    decode: pt.decode_ms,
                    oracle: item.predicted.oracle_ms,
                    sweep: analysis.sweep.as_ref().map_or(0.0, |sw| sw.wall_ms),
                    log: ms(t),
                    total: 0.0,
                };
                et.total =
                    et.load + et.prepare + et.prior + et.decode + et.oracle + et.sweep + et.log;
                timing.add(&et);
                reports.push(EpisodeReport::new(
                    &item.episode,
                    &item.predicted.prediction,
                    &analysis,
                    et,
                ));
            }
            Ok(RunResult {
                episodes: reports,
                errors,
                timing,
                has_demo,
                has_targets,
            })
        });

        // Model stage, on this thread.
        let mut errors = Vec::new();
        for loaded in load_rx {
            let episode = match loaded.episode {
                Ok(e) => e,
                Err(e) => {
                    report_error(&mut errors, &loaded.input, &e);
                    continue;
                }
            };
            for w in &episode.warnings {
                eprintln!("viz: warning: {w}");
            }
            match stages.predict(&episode) {
                Ok(predicted) if predicted.prediction.samples.len() == samples => {
                    let item = ToLog {
                        index: loaded.index,
                        episode,
                        predicted,
                        load_ms: loaded.load_ms,
                    };
                    if log_tx.send(item).is_err() {
                        break;
                    }
                }
                Ok(predicted) => {
                    let e = anyhow::anyhow!(
                        "the model returned {} samples, asked for {samples}",
                        predicted.prediction.samples.len()
                    );
                    report_error(&mut errors, &loaded.input, &e);
                }
                Err(e) => report_error(&mut errors, &loaded.input, &e),
            }
        }
        drop(log_tx);
        let logged = logger
            .join()
            .map_err(|_| anyhow::anyhow!("the logger thread panicked"))??;
        // The model stage's errors first, then the logger's.
        errors.extend(logged.errors);
        Ok(RunResult { errors, ..logged })
    })
}

/// The layout for a run with K samples.
pub fn layout(samples: usize, result: &RunResult, sweep: bool) -> LayoutSpec {
    LayoutSpec {
        samples,
        has_demo: result.has_demo,
        sweep,
        has_targets: result.has_targets,
    }
}
