//! Errors from reading and writing episode files.

use std::path::PathBuf;

/// What went wrong with an episode file. Displayed as one line naming the file, the topic where
/// there is one, and the problem.
#[derive(Debug, thiserror::Error)]
#[error("{}{}: {kind}", path.display(), topic.as_ref().map(|t| format!(" [{t}]")).unwrap_or_default())]
pub struct EpisodeError {
    /// The file.
    pub path: PathBuf,
    /// The topic (MCAP) or array/element (NPZ, PLY) where there is one.
    pub topic: Option<String>,
    /// The problem.
    pub kind: EpisodeErrorKind,
}

impl EpisodeError {
    /// An error about the file as a whole.
    pub fn file(path: impl Into<PathBuf>, kind: EpisodeErrorKind) -> Self {
        Self {
            path: path.into(),
            topic: None,
            kind,
        }
    }

    /// An error about one topic (or array) of the file.
    pub fn topic(
        path: impl Into<PathBuf>,
        topic: impl Into<String>,
        kind: EpisodeErrorKind,
    ) -> Self {
        Self {
            path: path.into(),
            topic: Some(topic.into()),
            kind,
        }
    }
}

/// The classes of bad input (contracts §1).
#[derive(Debug, thiserror::Error)]
pub enum EpisodeErrorKind {
    /// Cannot open or read the file.
    #[error("cannot read file: {0}")]
    Io(#[from] std::io::Error),
    /// Zero bytes.
    #[error("file is empty")]
    Empty,
    /// The bytes are not the format the extension says.
    #[error("not a valid {format} file: {detail}")]
    NotFormat {
        format: &'static str,
        detail: String,
    },
    /// Cut before any usable message.
    #[error("file is truncated: {0}")]
    Truncated(String),
    /// A required topic (or array) is absent.
    #[error("missing required topic (have: {available})")]
    MissingTopic { available: String },
    /// A cloud topic has a schema we cannot decode.
    #[error("unknown schema {schema:?} with encoding {encoding:?}")]
    UnknownSchema { schema: String, encoding: String },
    /// A message does not decode.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A field has the wrong type, or x/y/z are missing.
    #[error("bad field: {0}")]
    BadField(String),
    /// Point data shorter than stride × count.
    #[error("point data has {have} bytes, need {need} (stride × count)")]
    ShortData { have: usize, need: usize },
    /// A cloud that has no finite point.
    #[error("cloud has no finite points ({dropped} non-finite dropped)")]
    NoFinitePoints { dropped: usize },
    /// No message at or before the time asked for with `--at`.
    #[error("no message at or before {at_s} s{}", first_s.map(|t| format!(" (first is at {t} s)")).unwrap_or_default())]
    NothingAt { at_s: f64, first_s: Option<f64> },
    /// `/scene/points` (or an NPZ) has no finite point with the class of the action or anchor.
    #[error("no finite points with class {class} ({role})")]
    EmptyClass { class: i64, role: &'static str },
    /// Past one of the limits in [`crate::episode::limits`] (file, record, cloud or mesh size).
    #[error("over a limit: {0}")]
    OverLimit(String),
    /// Parses, but cannot be a real scene (a coordinate past
    /// [`crate::episode::limits::MAX_COORDINATE_M`], a non-finite target).
    #[error("implausible: {0}")]
    Implausible(String),
    /// Writing failed.
    #[error("cannot write: {0}")]
    Write(String),
}
