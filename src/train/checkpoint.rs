//! Training checkpoints: a directory per checkpoint, made complete before it becomes visible.
//!
//! Layout under the run's output directory:
//! ```text
//! OUT/checkpoints/step-000001200/manifest.json   step, stage, seed, configs, wall time
//! OUT/checkpoints/step-000001200/<files>         weights + optimizer state (written by the caller)
//! OUT/checkpoints/latest.json                    {"dir": "step-000001200"}
//! ```
//! A checkpoint is written into a hidden temporary directory, renamed into place, and only then
//! does `latest.json` (itself written to a temporary file and renamed) point at it; older
//! checkpoints are removed last. A run killed at any moment leaves `latest.json` pointing at a
//! complete checkpoint.
//!
//! RNG state: every random draw of step `s` comes from [`crate::train::pipeline::step_seed`]`(seed,
//! s, stream)`, so `(seed, step)` *is* the RNG state; it is stored as such.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Format string of [`Manifest`]; changes when a field's meaning changes.
pub const CHECKPOINT_FORMAT: &str = "taxposed.checkpoint/1";
/// How the per-step randomness is derived (stored in every manifest).
pub const RNG_SCHEME: &str =
    "step_seed(seed, step, stream) -> ChaCha8 (data, stream 0) / device.seed (model, stream 1)";

/// Errors reading or writing checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file system operation failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A manifest or `latest.json` is not what this version writes.
    #[error("checkpoint {path}: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The caller's files could not be written.
    #[error("checkpoint {path}: writing the model state failed: {message}")]
    Write {
        /// The checkpoint directory being written.
        path: PathBuf,
        /// The caller's error.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What a checkpoint knows about the run besides the model files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// Steps completed: the next step to run.
    pub step: u64,
    /// Training stage of the next step (1: q(z|Y) + decoder; 2: + learned prior).
    pub stage: u8,
    /// The run's seed.
    pub seed: u64,
    /// [`RNG_SCHEME`].
    pub rng: String,
    /// The model configuration (the model's own JSON).
    pub model_config: serde_json::Value,
    /// The training configuration (schedule, batch, learning rate, …).
    pub train_config: serde_json::Value,
    /// Training wall time so far, across resumes, seconds.
    pub elapsed_s: f64,
    /// Time the training loop spent waiting for data so far, seconds.
    pub data_wait_s: f64,
    /// Names of the files the caller wrote into the checkpoint directory.
    pub files: Vec<String>,
    /// The log window in progress (loss sums and steps since the last log record), so the log
    /// of a resumed run equals that of an uninterrupted one.
    #[serde(default)]
    pub log_window: Option<LogWindow>,
}

/// Loss sums over the steps since the last log record.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LogWindow {
    /// (term, sum over the window's steps).
    pub sums: Vec<(String, f64)>,
    /// Steps in the window.
    pub steps: u64,
}

#[derive(Serialize, Deserialize)]
struct Latest {
    dir: String,
}

/// The checkpoints of one training run.
#[derive(Clone, Debug)]
pub struct Checkpoints {
    root: PathBuf,
    keep: usize,
}

impl Checkpoints {
    /// Checkpoints under `root` (created on first save), keeping the newest `keep` (≥ 1).
    pub fn new(root: impl Into<PathBuf>, keep: usize) -> Self {
        Self {
            root: root.into(),
            keep: keep.max(1),
        }
    }

    /// The directory holding the checkpoints.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The newest complete checkpoint: its manifest and directory, or `None` if there is none.
    pub fn latest(&self) -> Result<Option<(Manifest, PathBuf)>, CheckpointError> {
        let latest_path = self.root.join("latest.json");
        let text = match fs::read_to_string(&latest_path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&latest_path)(e)),
        };
        let latest: Latest = serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt {
            path: latest_path.clone(),
            message: format!("not a checkpoint pointer: {e}"),
        })?;
        if latest.dir.contains('/') || latest.dir.contains("..") {
            return Err(CheckpointError::Corrupt {
                path: latest_path,
                message: format!("bad directory name {:?}", latest.dir),
            });
        }
        let dir = self.root.join(&latest.dir);
        let manifest = read_manifest(&dir)?;
        for file in &manifest.files {
            let p = dir.join(file);
            if !p.is_file() {
                return Err(CheckpointError::Corrupt {
                    path: p,
                    message: "file listed in the manifest is missing".into(),
                });
            }
        }
        Ok(Some((manifest, dir)))
    }

    /// Writes a checkpoint: `write(dir)` puts the model files into `dir` (a temporary directory
    /// at that point); then the manifest is added, the directory renamed into place and
    /// `latest.json` switched to it. Returns the checkpoint's final directory.
    pub fn save<E: std::fmt::Display>(
        &self,
        manifest: &Manifest,
        write: impl FnOnce(&Path) -> Result<(), E>,
    ) -> Result<PathBuf, CheckpointError> {
        fs::create_dir_all(&self.root).map_err(io(&self.root))?;
        let name = dir_name(manifest.step);
        let tmp = self.root.join(format!(".{name}.tmp"));
        if tmp.exists() {
            fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        fs::create_dir(&tmp).map_err(io(&tmp))?;
        write(&tmp).map_err(|e| CheckpointError::Write {
            path: tmp.clone(),
            message: e.to_string(),
        })?;
        for file in &manifest.files {
            if !tmp.join(file).is_file() {
                return Err(CheckpointError::Write {
                    path: tmp.clone(),
                    message: format!("the manifest lists {file:?} but it was not written"),
                });
            }
        }
        let manifest_json =
            serde_json::to_vec_pretty(manifest).map_err(|e| CheckpointError::Corrupt {
                path: tmp.clone(),
                message: e.to_string(),
            })?;
        write_synced(&tmp.join("manifest.json"), &manifest_json)?;
        let dir = self.root.join(&name);
        if dir.exists() {
            fs::remove_dir_all(&dir).map_err(io(&dir))?;
        }
        fs::rename(&tmp, &dir).map_err(io(&dir))?;
        let latest = serde_json::to_vec(&Latest { dir: name.clone() }).expect("plain struct");
        write_atomic(&self.root.join("latest.json"), &latest)?;
        self.prune(&name)?;
        Ok(dir)
    }

    /// Removes all but the newest `keep` checkpoint directories (never `current`) and stale
    /// temporaries.
    fn prune(&self, current: &str) -> Result<(), CheckpointError> {
        let mut dirs = Vec::new();
        for entry in fs::read_dir(&self.root).map_err(io(&self.root))? {
            let entry = entry.map_err(io(&self.root))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(".step-") && name.ends_with(".tmp") {
                let _ = fs::remove_dir_all(entry.path());
            } else if name.starts_with("step-") && name != current {
                dirs.push(name);
            }
        }
        dirs.sort();
        let excess = (dirs.len() + 1).saturating_sub(self.keep);
        for name in dirs.into_iter().take(excess) {
            let p = self.root.join(name);
            fs::remove_dir_all(&p).map_err(io(&p))?;
        }
        Ok(())
    }
}

/// The directory name of the checkpoint at `step` (sorts by step).
pub fn dir_name(step: u64) -> String {
    format!("step-{step:09}")
}

/// Reads `dir/manifest.json` and checks its format.
pub fn read_manifest(dir: &Path) -> Result<Manifest, CheckpointError> {
    let path = dir.join("manifest.json");
    let text = fs::read_to_string(&path).map_err(io(&path))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt {
        path: path.clone(),
        message: format!("not a checkpoint manifest: {e}"),
    })?;
    if manifest.format != CHECKPOINT_FORMAT {
        return Err(CheckpointError::Corrupt {
            path,
            message: format!(
                "format {:?}, expected {CHECKPOINT_FORMAT:?}",
                manifest.format
            ),
        });
    }
    Ok(manifest)
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = fs::File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename, so
/// readers see the old or the new content, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let parent = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.tmp"));
    write_synced(&tmp, bytes)?;
    fs::rename(&tmp, path).map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest(step: u64, files: &[&str]) -> Manifest {
        Manifest {
            format: CHECKPOINT_FORMAT.into(),
            step,
            stage: 1,
            seed: 3,
            rng: RNG_SCHEME.into(),
            model_config: serde_json::json!({"name": "test"}),
            train_config: serde_json::json!({"steps": 10}),
            elapsed_s: 1.5,
            data_wait_s: 0.25,
            files: files.iter().map(|s| s.to_string()).collect(),
            log_window: Some(LogWindow {
                sums: vec![("total".into(), 2.5)],
                steps: 3,
            }),
        }
    }

    fn write_weights(value: &'static str) -> impl FnOnce(&Path) -> Result<(), std::io::Error> {
        move |dir| fs::write(dir.join("weights.bin"), value)
    }

    #[test]
    fn save_then_latest_round_trips_and_prunes() {
        let tmp = tempfile::tempdir().unwrap();
        let ck = Checkpoints::new(tmp.path().join("ck"), 2);
        assert!(ck.latest().unwrap().is_none());
        for step in [10, 20, 30] {
            ck.save(&manifest(step, &["weights.bin"]), write_weights("w"))
                .unwrap();
        }
        let (m, dir) = ck.latest().unwrap().unwrap();
        assert_eq!(m, manifest(30, &["weights.bin"]));
        assert_eq!(fs::read_to_string(dir.join("weights.bin")).unwrap(), "w");
        let mut names: Vec<_> = fs::read_dir(ck.root())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            vec!["latest.json", "step-000000020", "step-000000030"]
        );
    }

    #[test]
    fn a_failed_write_leaves_the_previous_checkpoint_current() {
        let tmp = tempfile::tempdir().unwrap();
        let ck = Checkpoints::new(tmp.path(), 3);
        ck.save(&manifest(5, &["weights.bin"]), write_weights("old"))
            .unwrap();
        let err = ck
            .save(&manifest(6, &["weights.bin"]), |_dir: &Path| {
                Err("disk full")
            })
            .unwrap_err();
        assert!(err.to_string().contains("disk full"), "{err}");
        // A write that forgets a listed file is refused as well.
        let err = ck.save(
            &manifest(7, &["weights.bin", "optim.bin"]),
            write_weights("x"),
        );
        assert!(err.unwrap_err().to_string().contains("optim.bin"));
        let (m, dir) = ck.latest().unwrap().unwrap();
        assert_eq!(m.step, 5);
        assert_eq!(fs::read_to_string(dir.join("weights.bin")).unwrap(), "old");
    }

    #[test]
    fn corrupt_pointer_or_manifest_is_a_clear_error() {
        let tmp = tempfile::tempdir().unwrap();
        let ck = Checkpoints::new(tmp.path(), 1);
        fs::write(tmp.path().join("latest.json"), "{not json").unwrap();
        let err = ck.latest().unwrap_err().to_string();
        assert!(
            err.contains("latest.json") && err.contains("not a checkpoint pointer"),
            "{err}"
        );

        ck.save(&manifest(1, &["weights.bin"]), write_weights("w"))
            .unwrap();
        let (_, dir) = ck.latest().unwrap().unwrap();
        fs::write(dir.join("manifest.json"), r#"{"format":"other"}"#).unwrap();
        let err = ck.latest().unwrap_err().to_string();
        assert!(err.contains("manifest.json"), "{err}");

        ck.save(&manifest(2, &["weights.bin"]), write_weights("w"))
            .unwrap();
        let (_, dir) = ck.latest().unwrap().unwrap();
        fs::remove_file(dir.join("weights.bin")).unwrap();
        let err = ck.latest().unwrap_err().to_string();
        assert!(
            err.contains("weights.bin") && err.contains("missing"),
            "{err}"
        );
    }

    #[test]
    fn write_atomic_replaces_whole_content() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("x.json");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "second");
        assert_eq!(fs::read_dir(tmp.path()).unwrap().count(), 1);
    }
}
