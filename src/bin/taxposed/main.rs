//! `taxposed info | gen | train | eval`: thin; each subcommand lives in its own file.

mod eval;
mod gen;
mod info;
mod mug_mesh;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// TAX-PoseD tools: inspect episodes, generate sim episodes, train and evaluate.
#[derive(Parser, Debug)]
#[command(name = "taxposed", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print a summary of episode files (.mcap, .npz): counts, centroids, targets, meshes.
    Info(info::InfoArgs),
    /// Generate sim episodes (procedural mugs and racks, demo, targets, meshes) as MCAP files.
    Gen(gen::GenArgs),
    /// Train a model in sim (checkpoints, resume, JSON-lines log, Rerun recording).
    Train(train::TrainArgs),
    /// Evaluate models on unseen test scenes and print the comparison table.
    Eval(eval::EvalArgs),
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(err) => {
            eprintln!(
                "taxposed: error: {}",
                taxposed::error_line::error_line(err.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info(args) => info::run(args),
        Command::Gen(args) => gen::run(args),
        Command::Train(args) => {
            // Freed tensor buffers stay in the heap for the next step (speed only).
            taxposed::malloc_tuning::keep_freed_memory();
            taxposed::model::on_pool::on_pool(|| train::run_train(args))
        }
        Command::Eval(args) => {
            taxposed::malloc_tuning::keep_freed_memory();
            eval::run_eval(args)
        }
    }
}
