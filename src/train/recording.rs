//! The training recording (`taxposed train --save train.rrd`): loss curves as scalars on a `step`
//! timeline, and snapshots of the prior heatmap p(z|X) on one fixed scene.
//!
//! The recording is rebuilt from the run's logs (`train.jsonl`, `prior_snapshots.jsonl`) at the
//! start of a resumed run, so one file shows the whole run. It is written to `<path>.partial`
//! and renamed to `<path>` when the run ends: a finished recording always has its footer.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::train::log::LogRecord;
use crate::viz::colormap::turbo;

/// Entity paths and timelines of the training recording (all in one place).
pub mod paths {
    /// The timeline every training datum is logged on: the step just completed.
    pub const STEP_TIMELINE: &str = "step";
    /// Loss term `name` is logged at `train/loss/{name}`.
    pub const LOSS_PREFIX: &str = "train/loss";
    /// Learning rate.
    pub const LR: &str = "train/lr";
    /// Global gradient norm before clipping.
    pub const GRAD_NORM: &str = "train/grad_norm";
    /// Training steps per second.
    pub const STEPS_PER_S: &str = "train/steps_per_s";
    /// Share of steps that waited for data.
    pub const DATA_WAITED: &str = "train/data_waited_fraction";
    /// Training stage (1 or 2).
    pub const STAGE: &str = "train/stage";
    /// The fixed scene's action cloud coloured by p(z_A|X) (values kept as `prior`).
    pub const PRIOR_ACTION: &str = "snapshot/prior/action";
    /// The fixed scene's anchor cloud coloured by p(z_B|X) (values kept as `prior`).
    pub const PRIOR_ANCHOR: &str = "snapshot/prior/anchor";
    /// The prior's mass per rack on the fixed scene: `snapshot/prior_mass/{rack}`.
    pub const PRIOR_MASS_PREFIX: &str = "snapshot/prior_mass";
}

/// Errors writing the training recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The Rerun SDK refused.
    #[error("training recording {path}: {message}")]
    Rerun {
        /// The recording file.
        path: PathBuf,
        /// The SDK's message.
        message: String,
    },
    /// A file operation failed.
    #[error("training recording {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A snapshot log line is not a snapshot.
    #[error("prior snapshot log {path}, line {line}: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// The prior p(z|X) on the fixed snapshot scene at one step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PriorSnapshot {
    /// The step just completed.
    pub step: u64,
    /// `[N_A, 3]` action points, world frame, metres.
    pub action_points_m: Vec<[f32; 3]>,
    /// `[N_A]` p(z_A = i | X), sums to 1.
    pub prior_action: Vec<f32>,
    /// `[N_B, 3]` anchor points, world frame, metres.
    pub anchor_points_m: Vec<[f32; 3]>,
    /// `[N_B]` p(z_B = j | X), sums to 1.
    pub prior_anchor: Vec<f32>,
    /// The prior's anchor mass per rack (rack name, mass).
    pub mass_per_rack: Vec<(String, f64)>,
}

/// An open training recording.
pub struct TrainRecording {
    rec: rerun::RecordingStream,
    partial: PathBuf,
    path: PathBuf,
}

fn rerun_err(path: &Path) -> impl Fn(rerun::RecordingStreamError) -> RecordingError + '_ {
    move |e| RecordingError::Rerun {
        path: path.into(),
        message: e.to_string(),
    }
}

impl TrainRecording {
    /// Starts a recording that will be at `path` when [`TrainRecording::finish`] is called.
    pub fn create(path: &Path, run_name: &str) -> Result<Self, RecordingError> {
        let partial = partial_path(path);
        let rec = rerun::RecordingStreamBuilder::new("taxposed_train")
            .recording_name(run_name)
            .enabled(true)
            .save(&partial)
            .map_err(|e| RecordingError::Rerun {
                path: partial.clone(),
                message: e.to_string(),
            })?;
        rec.set_log_time_enabled(false);
        Ok(Self {
            rec,
            partial,
            path: path.into(),
        })
    }

    /// Logs one [`LogRecord`]'s scalars at its step.
    pub fn log_record(&self, r: &LogRecord) -> Result<(), RecordingError> {
        let err = rerun_err(&self.path);
        self.rec
            .set_time_sequence(paths::STEP_TIMELINE, r.step as i64);
        for (name, value) in &r.losses {
            let entity = format!("{}/{name}", paths::LOSS_PREFIX);
            self.rec
                .log(entity, &rerun::Scalars::single(*value))
                .map_err(&err)?;
        }
        let scalars = [
            (paths::LR, r.lr),
            (paths::GRAD_NORM, r.grad_norm),
            (paths::STEPS_PER_S, r.steps_per_s),
            (paths::DATA_WAITED, r.data_waited_fraction),
            (paths::STAGE, f64::from(r.stage)),
        ];
        for (entity, value) in scalars {
            self.rec
                .log(entity, &rerun::Scalars::single(value))
                .map_err(&err)?;
        }
        Ok(())
    }

    /// Logs a prior snapshot at its step: both clouds coloured by probability (Turbo, scaled to
    /// each cloud's maximum), the raw probabilities as the `prior` component, and the mass per
    /// rack as scalars.
    pub fn log_snapshot(&self, s: &PriorSnapshot) -> Result<(), RecordingError> {
        let err = rerun_err(&self.path);
        self.rec
            .set_time_sequence(paths::STEP_TIMELINE, s.step as i64);
        for (entity, points, probs) in [
            (paths::PRIOR_ACTION, &s.action_points_m, &s.prior_action),
            (paths::PRIOR_ANCHOR, &s.anchor_points_m, &s.prior_anchor),
        ] {
            let max = probs.iter().copied().fold(0.0f32, f32::max);
            let colors: Vec<rerun::Color> = probs
                .iter()
                .map(|&p| {
                    let [r, g, b] = turbo(if max > 0.0 { p / max } else { 0.0 });
                    rerun::Color::from_rgb(r, g, b)
                })
                .collect();
            let values = Arc::new(rerun::external::arrow::array::Float32Array::from(
                probs.clone(),
            ));
            self.rec
                .log(
                    entity,
                    &[
                        &rerun::Points3D::new(points.iter().copied())
                            .with_colors(colors)
                            .with_radii([0.004f32])
                            as &dyn rerun::AsComponents,
                        &rerun::AnyValues::default().with_component_from_data("prior", values),
                    ],
                )
                .map_err(&err)?;
        }
        for (rack, mass) in &s.mass_per_rack {
            let entity = format!("{}/{rack}", paths::PRIOR_MASS_PREFIX);
            self.rec
                .log(entity, &rerun::Scalars::single(*mass))
                .map_err(&err)?;
        }
        Ok(())
    }

    /// Flushes, writes the footer and moves the file to its final path.
    pub fn finish(self) -> Result<PathBuf, RecordingError> {
        let Self { rec, partial, path } = self;
        rec.flush_blocking().map_err(|e| RecordingError::Rerun {
            path: path.clone(),
            message: e.to_string(),
        })?;
        drop(rec); // the last clone: writes the footer
        fs::rename(&partial, &path).map_err(|source| RecordingError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

/// Where a recording is written while the run is going: `<path>.partial`.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".partial");
    PathBuf::from(p)
}

/// The JSON-lines log of prior snapshots (`prior_snapshots.jsonl`), rebuilt like the training log
/// on resume.
pub struct SnapshotLog {
    path: PathBuf,
    out: BufWriter<fs::File>,
}

impl SnapshotLog {
    /// Opens the snapshot log of a run that starts (or resumes) at `start_step`: keeps the
    /// snapshots of earlier steps, returns them.
    pub fn open(
        path: &Path,
        start_step: u64,
    ) -> Result<(Self, Vec<PriorSnapshot>), RecordingError> {
        let io = |source| RecordingError::Io {
            path: path.into(),
            source,
        };
        let kept: Vec<PriorSnapshot> = match fs::read_to_string(path) {
            Ok(text) => {
                let lines: Vec<&str> = text.lines().collect();
                let mut kept = Vec::new();
                for (i, line) in lines.iter().enumerate() {
                    match serde_json::from_str::<PriorSnapshot>(line) {
                        Ok(s) if s.step < start_step => kept.push(s),
                        Ok(_) => {}
                        Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {}
                        Err(e) => {
                            return Err(RecordingError::Corrupt {
                                path: path.into(),
                                line: i + 1,
                                message: e.to_string(),
                            })
                        }
                    }
                }
                kept
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(io(e)),
        };
        let mut text = String::new();
        for s in &kept {
            text.push_str(&serde_json::to_string(s).expect("plain struct"));
            text.push('\n');
        }
        crate::train::checkpoint::write_atomic(path, text.as_bytes())
            .map_err(|e| io(std::io::Error::other(e.to_string())))?;
        let file = fs::OpenOptions::new().append(true).open(path).map_err(io)?;
        Ok((
            Self {
                path: path.into(),
                out: BufWriter::new(file),
            },
            kept,
        ))
    }

    /// Appends one snapshot (flushed).
    pub fn write(&mut self, s: &PriorSnapshot) -> Result<(), RecordingError> {
        let line = serde_json::to_string(s).expect("plain struct");
        let path = self.path.clone();
        let io = move |source| RecordingError::Io {
            path: path.clone(),
            source,
        };
        writeln!(self.out, "{line}").map_err(io.clone())?;
        self.out.flush().map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn record(step: u64) -> LogRecord {
        LogRecord {
            step,
            stage: 1,
            losses: BTreeMap::from([("total".to_string(), 1.0 / (1.0 + step as f64))]),
            lr: 1e-4,
            grad_norm: 1.0,
            steps_per_s: 2.0,
            data_waited_fraction: 0.0,
            data_wait_s: 0.0,
            elapsed_s: 0.0,
        }
    }

    fn snapshot(step: u64) -> PriorSnapshot {
        PriorSnapshot {
            step,
            action_points_m: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]],
            prior_action: vec![0.25, 0.75],
            anchor_points_m: vec![[0.0, 0.0, 0.5]],
            prior_anchor: vec![1.0],
            mass_per_rack: vec![("rack0".into(), 1.0)],
        }
    }

    #[test]
    fn recording_has_loss_curves_and_snapshots_on_the_step_timeline() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("train.rrd");
        let rec = TrainRecording::create(&path, "test").unwrap();
        assert!(partial_path(&path).exists());
        for step in [0, 10, 20] {
            rec.log_record(&record(step)).unwrap();
        }
        rec.log_snapshot(&snapshot(10)).unwrap();
        let final_path = rec.finish().unwrap();
        assert_eq!(final_path, path);
        assert!(!partial_path(&path).exists());

        let mut file = fs::File::open(&path).unwrap();
        let stores =
            rerun::ChunkStore::from_rrd_reader(&rerun::ChunkStoreConfig::ALL_DISABLED, &mut file)
                .unwrap();
        let store = stores
            .iter()
            .find(|(id, _)| id.kind() == rerun::StoreKind::Recording)
            .map(|(_, s)| s)
            .expect("a recording store");
        let entities: Vec<String> = store
            .all_entities_sorted()
            .iter()
            .map(|e| e.to_string())
            .collect();
        for wanted in [
            "/train/loss/total",
            "/train/lr",
            "/snapshot/prior/action",
            "/snapshot/prior_mass/rack0",
        ] {
            assert!(
                entities.iter().any(|e| e == wanted),
                "{wanted} missing in {entities:?}"
            );
        }
        let range = store
            .time_range(&paths::STEP_TIMELINE.into())
            .expect("step timeline");
        assert_eq!((range.min().as_i64(), range.max().as_i64()), (0, 20));
    }

    #[test]
    fn snapshot_log_round_trips_and_truncates_on_resume() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("prior_snapshots.jsonl");
        let (mut log, kept) = SnapshotLog::open(&p, 0).unwrap();
        assert!(kept.is_empty());
        for s in [0, 100, 200] {
            log.write(&snapshot(s)).unwrap();
        }
        drop(log);
        let (_, kept) = SnapshotLog::open(&p, 150).unwrap();
        assert_eq!(kept, vec![snapshot(0), snapshot(100)]);
        let (_, kept) = SnapshotLog::open(&p, 1000).unwrap();
        assert_eq!(kept.len(), 2);
    }
}
