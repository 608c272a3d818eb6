//! Command-line arguments of `viz` (parsing only), and their resolution into a [`Config`].
//! The output flags follow Rerun's own examples (`rerun::clap::RerunArgs`): `--save PATH`,
//! `--connect [URL]`, `--stdout`/`-o`, `--spawn` (the default when none is given).

use anyhow::{bail, Result};
use clap::Parser;
use std::net::IpAddr;
use std::path::PathBuf;
use taxposed::viz::output::DEFAULT_CONNECT_URL;
use taxposed::viz::serve::{ServeConfig, DEFAULT_BIND_IP, DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT};
use taxposed::viz::sweep::SweepMode;
use taxposed::viz::Output;

/// Run the TAX-PoseD model on episodes and write a Rerun recording of what it believes:
/// the prior p(z|X), latent samples, distance features and predicted placements, with why
/// each placement failed.
#[derive(Debug, Parser)]
#[command(name = "viz", version)]
#[command(
    after_help = "Examples:\n  viz recordings/2racks.mcap --save out.rrd\n  \
viz recordings/*.mcap --save all.rrd --report report.json\n  \
viz --action mug.ply --anchor rack.ply --save out.rrd\n  \
viz recordings/2racks.mcap --sweep --save sweep.rrd   # prior or decoder?\n  \
viz episode.mcap --stdout | rerun -\n  \
viz episode.mcap --connect            # a viewer already running (`rerun`)\n  \
viz episode.mcap --serve              # a browser opens the printed URL (ssh -L 9090 -L 9876)"
)]
pub struct Args {
    /// Episode files: .mcap (contracts §1) or TAX-Pose/NDF .npz demos.
    #[arg(value_name = "EPISODE")]
    pub episodes: Vec<PathBuf>,

    /// Action object cloud as a PLY file (needs --anchor).
    #[arg(long, value_name = "A.ply", requires = "anchor")]
    pub action: Option<PathBuf>,

    /// Anchor cloud as a PLY file (needs --action).
    #[arg(long, value_name = "B.ply", requires = "action")]
    pub anchor: Option<PathBuf>,

    /// Write the recording to this .rrd file (atomically: temporary file, then rename).
    #[arg(long, value_name = "PATH", group = "sink")]
    pub save: Option<PathBuf>,

    /// Stream to a running Rerun viewer at URL.
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_CONNECT_URL, group = "sink")]
    pub connect: Option<String>,

    /// Write the recording to stdout, e.g. `viz ep.mcap --stdout | rerun -`.
    #[arg(long, short = 'o', group = "sink")]
    pub stdout: bool,

    /// Spawn a Rerun viewer (`rerun` on PATH) and stream to it; the default without
    /// --save/--connect/--stdout.
    #[arg(long, group = "sink")]
    pub spawn: bool,

    /// Host the recording and the Rerun web viewer, print the URL to open, and serve until
    /// Ctrl-C. Combines with --save.
    #[arg(long, conflicts_with_all = ["connect", "stdout", "spawn"])]
    pub serve: bool,

    /// --serve: the web viewer's HTTP port.
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_WEB_PORT, requires = "serve")]
    pub web_port: u16,

    /// --serve: the port of the gRPC server the web viewer reads the recording from.
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_GRPC_PORT, requires = "serve")]
    pub grpc_port: u16,

    /// --serve: the IPv4 address both servers bind to. The default serves this machine only
    /// (reach it with `ssh -L`); 0.0.0.0 serves every network the machine is on.
    #[arg(long, value_name = "IP", default_value_t = DEFAULT_BIND_IP, requires = "serve")]
    pub bind: IpAddr,

    /// Number of latent samples K per episode.
    #[arg(long, value_name = "K", default_value_t = 16)]
    pub samples: usize,

    /// Seed of the latent draws (every episode uses it, so an episode gives the same result
    /// alone or in a batch).
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,

    /// Model weights (`.bpk` with its config JSON beside it); default: the shipped weights in
    /// assets/.
    #[arg(long, value_name = "PATH")]
    pub weights: Option<PathBuf>,

    /// Refinement network after the push (`.bpk` of a `cpu-refine` configuration, its JSON
    /// beside it), in place of the one the weights' configuration names.
    #[arg(long, value_name = "PATH", conflicts_with = "no_refine")]
    pub refiner: Option<PathBuf>,

    /// Without the refinement stage, even where the weights' configuration names a refiner.
    #[arg(long)]
    pub no_refine: bool,

    /// Also write the JSON report (contracts §2) to this file.
    #[arg(long, value_name = "out.json")]
    pub report: Option<PathBuf>,

    /// Observation X: the last message on each cloud topic at or before this log time
    /// (seconds); default: the first message.
    #[arg(long, value_name = "SECONDS")]
    pub at: Option<f64>,

    /// Action cloud topic in .mcap episodes.
    #[arg(long, value_name = "TOPIC", default_value = "/action/points")]
    pub action_topic: String,

    /// Anchor cloud topic in .mcap episodes.
    #[arg(long, value_name = "TOPIC", default_value = "/anchor/points")]
    pub anchor_topic: String,

    /// Latent sweep: decode a placement from every anchor point as p_B (p_A fixed at the mode
    /// of p(z_A|X)) and judge each, to tell a prior failure from a decoder failure. `both`
    /// also sweeps p_A over the action points with p_B at its mode.
    #[arg(long, value_name = "WHAT", num_args = 0..=1, default_missing_value = "anchor", value_parser = ["anchor", "both"])]
    pub sweep: Option<String>,
}

/// One input of the run.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// An .mcap or .npz episode.
    Episode(PathBuf),
    /// A pair of PLY clouds.
    PlyPair {
        /// Action cloud.
        action: PathBuf,
        /// Anchor cloud.
        anchor: PathBuf,
    },
}

impl Input {
    /// How the input is named in messages and the report.
    pub fn describe(&self) -> String {
        match self {
            Input::Episode(p) => p.display().to_string(),
            Input::PlyPair { action, anchor } => {
                format!("{} + {}", action.display(), anchor.display())
            }
        }
    }
}

/// Where the weights come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Weights {
    /// `--weights PATH`.
    Given(PathBuf),
    /// The shipped default.
    Default,
}

/// The resolved run configuration.
#[derive(Clone, Debug)]
pub struct Config {
    /// Inputs in order.
    pub inputs: Vec<Input>,
    /// Where the recording goes.
    pub output: Output,
    /// K.
    pub samples: usize,
    /// Seed.
    pub seed: u64,
    /// Weights.
    pub weights: Weights,
    /// The refinement stage.
    pub refiner: RefinerChoice,
    /// Report path.
    pub report: Option<PathBuf>,
    /// Episode reading options.
    pub read: ReadConfig,
    /// The latent sweep, if asked for.
    pub sweep: Option<SweepMode>,
}

/// Which refinement stage runs after the push.
#[derive(Clone, Debug, PartialEq)]
pub enum RefinerChoice {
    /// The one the weights' configuration names (none if it names none).
    FromConfig,
    /// `--refiner PATH`.
    Given(PathBuf),
    /// `--no-refine`.
    Off,
}

/// How episode files are read (`--at`, `--action-topic`, `--anchor-topic`).
#[derive(Clone, Debug, PartialEq)]
pub struct ReadConfig {
    /// `--at SECONDS`.
    pub at_s: Option<f64>,
    /// Action cloud topic.
    pub action_topic: String,
    /// Anchor cloud topic.
    pub anchor_topic: String,
}

impl Args {
    /// Check and resolve.
    pub fn resolve(self) -> Result<Config> {
        let mut inputs: Vec<Input> = self.episodes.into_iter().map(Input::Episode).collect();
        if let (Some(action), Some(anchor)) = (self.action, self.anchor) {
            inputs.push(Input::PlyPair { action, anchor });
        }
        if inputs.is_empty() {
            bail!("no input: give episode files (.mcap, .npz) or --action A.ply --anchor B.ply");
        }
        if self.samples == 0 {
            bail!("--samples must be at least 1");
        }
        if let Some(at) = self.at {
            if !at.is_finite() || at < 0.0 {
                bail!("--at must be a non-negative number of seconds, got {at}");
            }
        }
        if let Some(save) = &self.save {
            if save.as_os_str().is_empty() || save.is_dir() {
                bail!("--save {}: not a file path", save.display());
            }
        }
        let output = if self.serve {
            if !cfg!(feature = "web") {
                return Err(taxposed::viz::ServeError::NoWebFeature.into());
            }
            if !self.bind.is_ipv4() {
                bail!(
                    "--bind {}: give an IPv4 address (Rerun's gRPC server takes IPv4 only)",
                    self.bind
                );
            }
            for (flag, port) in [
                ("--web-port", self.web_port),
                ("--grpc-port", self.grpc_port),
            ] {
                if port == 0 {
                    bail!("{flag} 0: give a port from 1 to 65535");
                }
            }
            if self.web_port == self.grpc_port {
                bail!(
                    "--web-port and --grpc-port are both {}: give two ports",
                    self.web_port
                );
            }
            Output::Serve {
                serve: ServeConfig {
                    bind_ip: self.bind,
                    web_port: self.web_port,
                    grpc_port: self.grpc_port,
                },
                save: self.save,
            }
        } else if let Some(p) = self.save {
            Output::Save(p)
        } else if let Some(url) = self.connect {
            Output::Connect(url)
        } else if self.stdout {
            Output::Stdout
        } else {
            Output::Spawn
        };
        let sweep = match self.sweep.as_deref().map(str::parse::<SweepMode>) {
            None => None,
            Some(Ok(m)) => Some(m),
            Some(Err(e)) => bail!("--sweep: {e}"),
        };
        Ok(Config {
            sweep,
            inputs,
            output,
            samples: self.samples,
            seed: self.seed,
            weights: self.weights.map(Weights::Given).unwrap_or(Weights::Default),
            refiner: match (self.refiner, self.no_refine) {
                (Some(p), _) => RefinerChoice::Given(p),
                (None, true) => RefinerChoice::Off,
                (None, false) => RefinerChoice::FromConfig,
            },
            report: self.report,
            read: ReadConfig {
                at_s: self.at,
                action_topic: self.action_topic,
                anchor_topic: self.anchor_topic,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(a: &[&str]) -> Result<Config> {
        Args::try_parse_from(std::iter::once("viz").chain(a.iter().copied()))?.resolve()
    }

    #[test]
    fn outputs() {
        assert_eq!(
            parse(&["e.mcap", "--save", "o.rrd"]).unwrap().output,
            Output::Save("o.rrd".into())
        );
        assert_eq!(
            parse(&["e.mcap", "--connect"]).unwrap().output,
            Output::Connect(DEFAULT_CONNECT_URL.into())
        );
        assert_eq!(
            parse(&["e.mcap", "--connect", "rerun+http://h:1/proxy"])
                .unwrap()
                .output,
            Output::Connect("rerun+http://h:1/proxy".into())
        );
        assert_eq!(parse(&["e.mcap", "-o"]).unwrap().output, Output::Stdout);
        assert_eq!(parse(&["e.mcap"]).unwrap().output, Output::Spawn);
        assert!(parse(&["e.mcap", "--save", "a.rrd", "--stdout"]).is_err());
        assert_eq!(
            parse(&["e.mcap", "--serve"]).unwrap().output,
            Output::Serve {
                serve: ServeConfig::default(),
                save: None
            }
        );
        assert_eq!(
            parse(&[
                "e.mcap",
                "--serve",
                "--save",
                "o.rrd",
                "--web-port",
                "8000",
                "--grpc-port",
                "8001",
                "--bind",
                "0.0.0.0"
            ])
            .unwrap()
            .output,
            Output::Serve {
                serve: ServeConfig {
                    bind_ip: "0.0.0.0".parse().unwrap(),
                    web_port: 8000,
                    grpc_port: 8001
                },
                save: Some("o.rrd".into())
            }
        );
        assert!(parse(&["e.mcap", "--serve", "--stdout"]).is_err());
        assert!(parse(&["e.mcap", "--serve", "--connect"]).is_err());
        assert!(parse(&["e.mcap", "--web-port", "8000"]).is_err());
        assert!(parse(&["e.mcap", "--serve", "--web-port", "0"]).is_err());
        assert!(parse(&["e.mcap", "--serve", "--web-port", "9876"]).is_err());
        assert!(parse(&["e.mcap", "--serve", "--bind", "::1"]).is_err());
    }

    #[test]
    fn inputs_and_checks() {
        let c = parse(&["--action", "a.ply", "--anchor", "b.ply", "--save", "o.rrd"]).unwrap();
        assert_eq!(
            c.inputs,
            vec![Input::PlyPair {
                action: "a.ply".into(),
                anchor: "b.ply".into()
            }]
        );
        assert!(parse(&["--action", "a.ply", "--save", "o.rrd"]).is_err());
        assert!(parse(&["--save", "o.rrd"]).is_err());
        assert!(parse(&["e.mcap", "--samples", "0"]).is_err());
        assert!(parse(&["e.mcap", "--at", "-1"]).is_err());
        let c = parse(&["e.mcap", "--at", "2.5", "--samples", "4", "--seed", "9"]).unwrap();
        assert_eq!((c.read.at_s, c.samples, c.seed), (Some(2.5), 4, 9));
        assert_eq!(c.read.action_topic, "/action/points");
        assert_eq!(c.sweep, None);
        let sweep = |a: &[&str]| parse(a).map(|c| c.sweep);
        assert_eq!(
            sweep(&["e.mcap", "--sweep"]).unwrap(),
            Some(SweepMode::Anchor)
        );
        assert_eq!(
            sweep(&["e.mcap", "--sweep", "both"]).unwrap(),
            Some(SweepMode::Both)
        );
        assert!(sweep(&["e.mcap", "--sweep", "action"]).is_err());
    }
}
