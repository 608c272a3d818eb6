//! `taxposed info FILE…`: a summary of each episode file (human, or one `taxposed.info/1` JSON
//! object per line with `--json`). Bad files get one error line each on stderr, naming the
//! file; the others are still reported, and the exit code is 1 if any failed.

use std::{path::PathBuf, process::ExitCode};

use serde::Serialize;
use taxposed::episode::{read_episode, Cloud, Episode, Observation, ReadOptions};

/// Version string of the `--json` output.
const INFO_FORMAT: &str = "taxposed.info/1";

/// Arguments of `taxposed info`.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Episode files (.mcap, .npz).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// One JSON object per file per line (`taxposed.info/1`).
    #[arg(long)]
    pub json: bool,
    /// Take the observation as the last message at or before this log time (seconds).
    #[arg(long, value_name = "SECONDS")]
    pub at: Option<f64>,
    /// Topic of the action cloud.
    #[arg(long, default_value = "/action/points")]
    pub action_topic: String,
    /// Topic of the anchor cloud.
    #[arg(long, default_value = "/anchor/points")]
    pub anchor_topic: String,
}

/// One cloud in the `--json` output: its size and world-frame centroid (metres).
#[derive(Serialize)]
struct CloudInfo {
    points: usize,
    centroid: Option<[f64; 3]>,
}

#[derive(Serialize)]
struct ObservationInfo {
    action: CloudInfo,
    anchor: CloudInfo,
}

#[derive(Serialize)]
struct MeshCounts {
    action: usize,
    anchor: usize,
}

/// One line of `taxposed info --json` (fields in this order).
#[derive(Serialize)]
struct FileInfo<'a> {
    format: &'static str,
    source: String,
    name: &'a str,
    kind: &'static str,
    task: &'a str,
    seed: Option<u64>,
    observation: ObservationInfo,
    demo: Option<ObservationInfo>,
    targets: Vec<&'a str>,
    meshes: MeshCounts,
    dropped_points: usize,
    warnings: &'a [String],
}

fn cloud_info(cloud: &Cloud) -> CloudInfo {
    CloudInfo {
        points: cloud.len(),
        centroid: cloud.centroid_m().map(|c| [c.x, c.y, c.z]),
    }
}

fn observation_info(obs: &Observation) -> ObservationInfo {
    ObservationInfo {
        action: cloud_info(&obs.action),
        anchor: cloud_info(&obs.anchor),
    }
}

fn info_json(ep: &Episode) -> anyhow::Result<String> {
    let info = FileInfo {
        format: INFO_FORMAT,
        source: ep.source.display().to_string(),
        name: &ep.name,
        kind: ep.kind.as_str(),
        task: &ep.task,
        seed: ep.seed,
        observation: observation_info(&ep.observation),
        demo: ep.demo.as_ref().map(observation_info),
        targets: ep.targets.iter().map(|t| t.name.as_str()).collect(),
        meshes: MeshCounts {
            action: ep.meshes.action.len(),
            anchor: ep.meshes.anchor.len(),
        },
        dropped_points: ep.dropped_points,
        warnings: &ep.warnings,
    };
    Ok(serde_json::to_string(&info)?)
}

fn cloud_line(role: &str, cloud: &Cloud) -> String {
    let colour = if cloud.colors.is_some() {
        ", with colour"
    } else {
        ""
    };
    match cloud.centroid_m() {
        Some(c) => format!(
            "{role} {} points, centroid ({:.4}, {:.4}, {:.4}) m{colour}",
            cloud.len(),
            c.x,
            c.y,
            c.z
        ),
        None => format!("{role} 0 points"),
    }
}

fn info_human(ep: &Episode) -> String {
    let mut out = format!(
        "{}: {} ({}, task {}{})\n",
        ep.source.display(),
        ep.name,
        ep.kind.as_str(),
        ep.task,
        ep.seed.map(|s| format!(", seed {s}")).unwrap_or_default()
    );
    let obs = |label: &str, o: &Observation| {
        format!(
            "  {label:<12} {}; {}\n",
            cloud_line("action", &o.action),
            cloud_line("anchor", &o.anchor)
        )
    };
    out += &obs("observation:", &ep.observation);
    match &ep.demo {
        Some(d) => out += &obs("demo:", d),
        None => out += "  demo:        none\n",
    }
    let names: Vec<&str> = ep.targets.iter().map(|t| t.name.as_str()).collect();
    out += &format!(
        "  targets:     {}{}\n",
        ep.targets.len(),
        if names.is_empty() {
            String::new()
        } else {
            format!(" ({})", names.join(", "))
        }
    );
    out += &format!(
        "  meshes:      action {}, anchor {}\n  dropped:     {} non-finite points\n",
        ep.meshes.action.len(),
        ep.meshes.anchor.len(),
        ep.dropped_points
    );
    out
}

pub fn run(args: InfoArgs) -> anyhow::Result<ExitCode> {
    let opts = ReadOptions {
        at_s: args.at,
        action_topic: args.action_topic.clone(),
        anchor_topic: args.anchor_topic.clone(),
    };
    let mut failed = 0usize;
    for path in &args.files {
        match read_episode(path, &opts) {
            Ok(ep) => {
                for w in &ep.warnings {
                    eprintln!("taxposed: warning: {w}");
                }
                if args.json {
                    println!("{}", info_json(&ep)?);
                } else {
                    print!("{}", info_human(&ep));
                }
            }
            Err(err) => {
                failed += 1;
                eprintln!("taxposed: error: {err}");
            }
        }
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
