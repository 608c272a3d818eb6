//! `taxposed info FILE…` (foundation issue).

use std::{path::PathBuf, process::ExitCode};

/// Arguments of `taxposed info`.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Episode files (.mcap, .npz).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// One JSON object per file per line (`taxposed.info/1`).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: InfoArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("info is not implemented yet ({} files)", args.files.len())
}
