//! The training log: one JSON object per line (`train.jsonl`), one line per logged step.
//!
//! On resume from a checkpoint at step `s` the lines of steps ≥ `s` (written after that
//! checkpoint, and about to be redone) are dropped first, so the log of an interrupted and resumed
//! run reads like that of an uninterrupted one.

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Errors of the training log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// Reading or writing the log failed.
    #[error("training log {path}: {source}")]
    Io {
        /// The log file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line of an existing log is not a record.
    #[error("training log {path}, line {line}: {message}")]
    Corrupt {
        /// The log file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// One logged step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogRecord {
    /// The step just completed (0-based).
    pub step: u64,
    /// Training stage of that step.
    pub stage: u8,
    /// Loss terms by name (sums over points and xyz, as in method.md), averaged over the
    /// steps since the previous record.
    pub losses: BTreeMap<String, f64>,
    /// Learning rate.
    pub lr: f64,
    /// Global gradient norm before clipping, of the last step.
    pub grad_norm: f64,
    /// Training steps per second since the previous record (wall time).
    pub steps_per_s: f64,
    /// Share of the steps since the previous record for which the loop waited for data.
    pub data_waited_fraction: f64,
    /// Time waited for data since the previous record, seconds.
    pub data_wait_s: f64,
    /// Training wall time so far, across resumes, seconds.
    pub elapsed_s: f64,
}

/// An open JSON-lines training log.
pub struct JsonlLog {
    path: PathBuf,
    out: BufWriter<fs::File>,
}

impl JsonlLog {
    /// Creates (or truncates) the log at `path`.
    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = fs::File::create(path).map_err(|source| LogError::Io {
            path: path.into(),
            source,
        })?;
        Ok(Self {
            path: path.into(),
            out: BufWriter::new(file),
        })
    }

    /// Opens the log of a resumed run: keeps the records of steps `< resume_step`, drops the rest
    /// (atomically), and appends after them. Returns the log and the kept records. A missing log
    /// starts empty.
    pub fn resume(path: &Path, resume_step: u64) -> Result<(Self, Vec<LogRecord>), LogError> {
        let kept = match fs::read_to_string(path) {
            Ok(text) => parse(path, &text)?
                .into_iter()
                .filter(|r| r.step < resume_step)
                .collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(source) => {
                return Err(LogError::Io {
                    path: path.into(),
                    source,
                })
            }
        };
        let mut text = String::new();
        for r in &kept {
            text.push_str(&serde_json::to_string(r).expect("plain struct"));
            text.push('\n');
        }
        crate::train::checkpoint::write_atomic(path, text.as_bytes()).map_err(|e| {
            LogError::Io {
                path: path.into(),
                source: std::io::Error::other(e.to_string()),
            }
        })?;
        let file = fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|source| LogError::Io {
                path: path.into(),
                source,
            })?;
        Ok((
            Self {
                path: path.into(),
                out: BufWriter::new(file),
            },
            kept,
        ))
    }

    /// Appends one record and flushes it (a killed run loses no logged line).
    pub fn write(&mut self, record: &LogRecord) -> Result<(), LogError> {
        let line = serde_json::to_string(record).expect("plain struct");
        let io = |source| LogError::Io {
            path: self.path.clone(),
            source,
        };
        writeln!(self.out, "{line}").map_err(io)?;
        self.out.flush().map_err(|source| LogError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

/// Reads every record of a log file.
pub fn read_log(path: &Path) -> Result<Vec<LogRecord>, LogError> {
    let text = fs::read_to_string(path).map_err(|source| LogError::Io {
        path: path.into(),
        source,
    })?;
    parse(path, &text)
}

fn parse(path: &Path, text: &str) -> Result<Vec<LogRecord>, LogError> {
    let mut out = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<LogRecord>(line) {
            Ok(r) => out.push(r),
            // A run killed mid-write can leave a partial last line: drop it.
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {}
            Err(e) => {
                return Err(LogError::Corrupt {
                    path: path.into(),
                    line: i + 1,
                    message: e.to_string(),
                })
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(step: u64) -> LogRecord {
        LogRecord {
            step,
            stage: 1,
            losses: BTreeMap::from([("total".to_string(), step as f64 * 0.5)]),
            lr: 1e-4,
            grad_norm: 2.0,
            steps_per_s: 1.0,
            data_waited_fraction: 0.0,
            data_wait_s: 0.0,
            elapsed_s: step as f64,
        }
    }

    #[test]
    fn write_read_and_resume_truncates_redone_steps() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("train.jsonl");
        let mut log = JsonlLog::create(&p).unwrap();
        for s in [0, 10, 20, 30] {
            log.write(&record(s)).unwrap();
        }
        drop(log);
        assert_eq!(
            read_log(&p).unwrap(),
            vec![record(0), record(10), record(20), record(30)]
        );

        let (mut log, kept) = JsonlLog::resume(&p, 20).unwrap();
        assert_eq!(kept, vec![record(0), record(10)]);
        log.write(&record(20)).unwrap();
        drop(log);
        assert_eq!(
            read_log(&p).unwrap(),
            vec![record(0), record(10), record(20)]
        );
    }

    #[test]
    fn partial_last_line_is_dropped_but_corrupt_middle_is_an_error() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("train.jsonl");
        let good = serde_json::to_string(&record(0)).unwrap();
        fs::write(&p, format!("{good}\n{{\"step\": 1, \"sta")).unwrap();
        assert_eq!(read_log(&p).unwrap(), vec![record(0)]);
        fs::write(&p, format!("garbage\n{good}\n")).unwrap();
        let err = read_log(&p).unwrap_err().to_string();
        assert!(err.contains("line 1"), "{err}");
        let (_, kept) = JsonlLog::resume(&tmp.path().join("missing.jsonl"), 5).unwrap();
        assert!(kept.is_empty());
    }
}
