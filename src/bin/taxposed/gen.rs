//! `taxposed gen --racks N --episodes M --seed S --out DIR` (sim issue): writes M sim episodes
//! (`DIR/<name>.mcap`, contracts §1), episode i from seed S + i.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use taxposed::sim::scene::MAX_RACKS;
use taxposed::sim::{episode_with_mug, MugPose, Split};

/// Arguments of `taxposed gen` (as typed; see [`GenConfig`] for the checked values).
#[derive(clap::Args, Debug)]
pub struct GenArgs {
    /// Racks per scene (1 to 8).
    #[arg(long, allow_negative_numbers = true)]
    pub racks: i64,
    /// Number of episodes to write (at least 1).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub episodes: i64,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub seed: i64,
    /// Output directory (created when missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Which random stream draws the mugs and racks: test episodes never share draws with
    /// training data.
    #[arg(long, value_enum, default_value_t = SplitArg::Test)]
    pub split: SplitArg,
    /// How the observation poses the mug: `arbitrary` (a uniform rotation) or `upright`
    /// (standing on the table at a random yaw).
    #[arg(long, default_value = "arbitrary")]
    pub mug_pose: MugPose,
    #[command(flatten)]
    pub mug_mesh: crate::mug_mesh::MugMeshArgs,
}

/// `--split` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum SplitArg {
    /// The training stream.
    Train,
    /// The test stream.
    Test,
}

/// The checked configuration of one `gen` run.
#[derive(Debug, Clone, PartialEq)]
pub struct GenConfig {
    /// Racks per scene, 1 ..= 8.
    pub racks: usize,
    /// Episodes, ≥ 1.
    pub episodes: usize,
    /// First seed.
    pub seed: u64,
    /// Output directory.
    pub out: PathBuf,
    /// Random stream.
    pub split: Split,
    /// The mug's pose in X.
    pub mug_pose: MugPose,
    /// The mesh-mug flags (no `--mug-mesh`: procedural mugs).
    pub mug_mesh: crate::mug_mesh::MugMeshArgs,
}

impl GenArgs {
    /// Checks the ranges; one line naming the flag on error.
    pub fn resolve(self) -> anyhow::Result<GenConfig> {
        if self.racks < 1 || self.racks > MAX_RACKS as i64 {
            bail!(
                "--racks must be between 1 and {MAX_RACKS}, got {}",
                self.racks
            );
        }
        if self.episodes < 1 {
            bail!("--episodes must be at least 1, got {}", self.episodes);
        }
        if self.seed < 0 {
            bail!("--seed must not be negative, got {}", self.seed);
        }
        let seed = self.seed as u64;
        if seed.checked_add(self.episodes as u64 - 1).is_none() {
            bail!(
                "--seed {} + --episodes {} overflows",
                self.seed,
                self.episodes
            );
        }
        Ok(GenConfig {
            racks: self.racks as usize,
            episodes: self.episodes as usize,
            seed,
            out: self.out,
            split: match self.split {
                SplitArg::Train => Split::Train,
                SplitArg::Test => Split::Test,
            },
            mug_pose: self.mug_pose,
            mug_mesh: self.mug_mesh,
        })
    }
}

/// Runs `taxposed gen`.
pub fn run(args: GenArgs) -> anyhow::Result<ExitCode> {
    let config = args.resolve()?;
    let mug = config.mug_mesh.load()?;
    let out = &config.out;
    if out.exists() && !out.is_dir() {
        bail!("--out {} exists and is not a directory", out.display());
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create --out directory {}", out.display()))?;
    tempfile::tempfile_in(out)
        .with_context(|| format!("--out directory {} is not writable", out.display()))?;
    for i in 0..config.episodes {
        let seed = config.seed + i as u64;
        let mut episode = episode_with_mug(
            config.racks,
            seed,
            config.split,
            config.mug_pose,
            mug.as_ref(),
        )
        .with_context(|| {
            format!(
                "generating {} racks, seed {seed} ({})",
                config.racks,
                config.split.as_str()
            )
        })?;
        let path = out.join(format!("{}.mcap", episode.name));
        episode.source = path.clone();
        taxposed::episode::write_mcap(&path, &episode)?;
        println!(
            "wrote {} ({} targets, {} + {} points)",
            path.display(),
            episode.targets.len(),
            episode.observation.action.len(),
            episode.observation.anchor.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}
