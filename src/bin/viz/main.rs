//! `viz EPISODE… --save out.rrd`: run the model on episodes and write a Rerun recording of the
//! prior p(z|X), the latent samples, distance features and predicted placements with the
//! oracle's verdicts; optionally the JSON report. Thin: arguments in `args.rs`, the threaded run
//! in `pipeline.rs`, the model/reader/oracle wiring in `stages.rs`, everything else in
//! `taxposed::viz`.

mod args;
mod pipeline;
mod stages;

use anyhow::{Context, Result};
use clap::Parser;
use std::io::Write as _;
use std::process::ExitCode;
use std::time::Instant;
use taxposed::viz::report::{Report, FORMAT};
use taxposed::viz::{Output, Recording};

/// `viz`'s allocator (`mimalloc` feature, on by default). glibc's malloc hands the decoder's
/// freed buffers of a few MiB back to the kernel and faults them in again, zeroed; mimalloc
/// keeps them. Measured on `recordings/2racks.mcap` (`benches/viz_ab.sh`, 15 alternations):
/// wall median 357 → 332 ms, peak RSS about 70 → 150 MB (`docs/bench/session23_mimalloc.txt`).
/// The training binary keeps the system allocator: its steps did not get faster.
#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL_ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("viz: error: {}", one_line(&e));
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<ExitCode> {
    let start = Instant::now();
    let config = args::Args::parse().resolve()?;
    if let Output::Serve { serve, .. } = &config.output {
        // A taken port costs one line, before the model loads and before anything is written.
        if let Err(e) = serve.check_ports_free() {
            eprintln!("viz: error: {e}");
            return Ok(ExitCode::FAILURE);
        }
    }

    let t = Instant::now();
    let stages = stages::RealStages::new(&config)?;
    let model_load_ms = t.elapsed().as_secs_f64() * 1e3;

    let recording_name = match config.inputs.as_slice() {
        [one] => one.describe(),
        many => format!("{} episodes", many.len()),
    };
    let recording = Recording::open(&config.output, &recording_name)?;
    let result = pipeline::run(&stages, &config.inputs, &recording, config.samples)?;

    let n_episodes = result.episodes.len();
    let wrote_any = n_episodes > 0;
    let mut serving = None;
    if wrote_any {
        recording.send_blueprint(&pipeline::layout(
            config.samples,
            &result,
            config.sweep.is_some(),
        ))?;
        let finished = recording.finish()?;
        if let Some(path) = &finished.saved {
            eprintln!("viz: wrote {} ({} episodes)", path.display(), n_episodes);
        }
        serving = finished.serving;
    } else {
        // Nothing to show: drop the recording unfinished, so no file appears at --save.
        drop(recording);
        eprintln!("viz: no episode could be read; nothing written");
    }

    if let Some(path) = &config.report {
        let mut timing = result.timing;
        timing.model_load = model_load_ms;
        timing.total = start.elapsed().as_secs_f64() * 1e3;
        let report = Report {
            format: FORMAT,
            model: stages.model_info(),
            seed: config.seed,
            episodes: result.episodes,
            errors: result.errors.clone(),
            timing_ms: timing,
        };
        taxposed::train::checkpoint::write_atomic(path, report.to_json().as_bytes())
            .with_context(|| format!("writing the report {}", path.display()))?;
    }
    if matches!(config.output, Output::Stdout) {
        std::io::stdout().flush().ok();
    }
    if let Some(serving) = serving {
        // The report is written and every episode is on the server: serve until interrupted.
        // stdout carries only the URL, so scripts can read it.
        println!("{}", serving.viewer_url());
        std::io::stdout().flush().ok();
        eprintln!(
            "viz: serving {} episodes; open the URL above in a browser (native viewer: rerun {}); Ctrl-C stops",
            n_episodes,
            serving.config().grpc_url()
        );
        serving
            .wait_for_interrupt()
            .context("installing the Ctrl-C handler")?;
        drop(serving);
        eprintln!("viz: stopped serving");
    }
    Ok(if result.errors.is_empty() && wrote_any {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// The error and its causes on one line ([`taxposed::error_line::error_line`]).
pub fn one_line(e: &anyhow::Error) -> String {
    taxposed::error_line::error_line(e.as_ref())
}
