//! Where the recording goes, and writing it atomically: `--save` writes to a temporary file in
//! the target's directory and renames it over the target only after the stream is finalised
//! (footer written), so a crash or an error never leaves a half-written file at the target path.

use super::blueprint::{blueprint, LayoutSpec};
use super::log::{log_static, LogError};
use super::serve::{ServeConfig, ServeError, Serving};
use rerun::blueprint::BlueprintActivation;
use rerun::log::ChunkBatcherConfig;
use rerun::{RecordingStream, RecordingStreamBuilder};
use std::path::PathBuf;

/// The application id of every `viz` recording (the viewer keys blueprints on it).
pub const APPLICATION_ID: &str = "taxposed_viz";
/// Where `--connect` goes without a URL (Rerun's default viewer address).
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// The sink of the recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Output {
    /// An .rrd file, written atomically.
    Save(PathBuf),
    /// A running viewer at this gRPC URL.
    Connect(String),
    /// Stdout, for `viz … --stdout | rerun -`.
    Stdout,
    /// Spawn a viewer (`rerun` on PATH) and stream to it.
    Spawn,
    /// Host the recording and the web viewer (`--serve`), and also write it to an .rrd file
    /// (atomically) when `save` is given.
    Serve {
        /// Where the servers listen.
        serve: ServeConfig,
        /// `--save` beside `--serve`.
        save: Option<PathBuf>,
    },
}

/// Errors opening or finishing the recording.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The temporary file next to the target could not be created.
    #[error("cannot create a temporary file in {dir}: {source}")]
    Temp {
        /// The directory.
        dir: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The recording stream could not be opened.
    #[error("cannot open the recording ({what}): {source}")]
    Open {
        /// Which sink.
        what: String,
        /// Why.
        source: rerun::RecordingStreamError,
    },
    /// The finished file could not be moved to the target.
    #[error("cannot move the recording to {path}: {source}")]
    Persist {
        /// The target.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `--connect`: the viewer did not take the recording (not running, wrong URL, or it
    /// stopped answering).
    #[error("no Rerun viewer took the recording at {url} ({why}); start one with `rerun`, or use --save")]
    Delivery {
        /// The gRPC URL.
        url: String,
        /// What the SDK reported.
        why: String,
    },
    /// `--serve` could not start its servers.
    #[error(transparent)]
    Serve(#[from] ServeError),
    /// Logging failed.
    #[error(transparent)]
    Log(#[from] LogError),
}

/// How long `finish` waits for a `--connect` viewer to take everything logged.
pub const CONNECT_FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// An open recording; [`Recording::finish`] finalises it (and renames the file for `Save`).
/// Dropped without `finish`, a `Save` recording removes its temporary file and the target is
/// left as it was.
pub struct Recording {
    stream: Option<RecordingStream>,
    temp: Option<(tempfile::TempPath, PathBuf)>,
    in_memory: bool,
    /// The viewer URL for `Output::Connect`: `finish` checks that the data got there.
    connect_url: Option<String>,
    /// `Output::Serve`: the web viewer's server and where it listens, handed on by `finish`.
    #[cfg(feature = "web")]
    web: Option<(re_web_viewer_server::WebViewerServer, ServeConfig)>,
}

/// What [`Recording::finish`] leaves behind.
pub struct Finished {
    /// The .rrd file written (`--save`), now complete at its target path.
    pub saved: Option<PathBuf>,
    /// The running servers (`--serve`): the recording is complete on them too.
    pub serving: Option<Serving>,
}

/// The batcher settings: flush by size only (no time-based flushes), so chunking does not depend
/// on timing.
fn batcher() -> ChunkBatcherConfig {
    ChunkBatcherConfig {
        flush_tick: std::time::Duration::from_secs(3600),
        flush_num_bytes: 4 << 20,
        ..ChunkBatcherConfig::DEFAULT
    }
}

fn builder(recording_name: &str) -> RecordingStreamBuilder {
    RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_name(recording_name)
        // No wall-clock timeline (log_time is turned off in `open`). The recording's start-time
        // property stays the real one: it is not a timeline, and `rerun rrd compare` ignores it.
        .batcher_config(batcher())
        .enabled(true)
}

impl Recording {
    /// Open a recording named `recording_name` on `output`, with the static scene setup logged.
    pub fn open(output: &Output, recording_name: &str) -> Result<Self, OutputError> {
        let open_err = |what: &str| {
            let what = what.to_owned();
            move |source| OutputError::Open { what, source }
        };
        #[cfg(feature = "web")]
        let mut web = None;
        let (stream, temp) = match output {
            Output::Save(target) => {
                let temp = temp_beside(target)?;
                let stream = builder(recording_name)
                    .save(temp.to_path_buf())
                    .map_err(open_err(&format!("save {}", target.display())))?;
                (stream, Some((temp, target.clone())))
            }
            #[cfg(not(feature = "web"))]
            Output::Serve { .. } => return Err(ServeError::NoWebFeature.into()),
            #[cfg(feature = "web")]
            Output::Serve { serve, save } => {
                let server = super::serve::start_web_viewer(serve)?;
                let grpc = super::serve::grpc_sink(serve)?;
                let (stream, temp) = match save {
                    Some(target) => {
                        let temp = temp_beside(target)?;
                        let file = rerun::sink::FileSink::new(temp.to_path_buf()).map_err(|e| {
                            open_err(&format!("save {}", target.display()))(e.into())
                        })?;
                        let stream = builder(recording_name)
                            .set_sinks((file, grpc))
                            .map_err(open_err("serve"))?;
                        (stream, Some((temp, target.clone())))
                    }
                    None => {
                        let stream = builder(recording_name)
                            .set_sinks((grpc,))
                            .map_err(open_err("serve"))?;
                        (stream, None)
                    }
                };
                web = Some((server, serve.clone()));
                (stream, temp)
            }
            Output::Connect(url) => (
                builder(recording_name)
                    .connect_grpc_opts(url.clone())
                    .map_err(open_err(&format!("connect {url}")))?,
                None,
            ),
            Output::Stdout => (
                builder(recording_name)
                    .stdout()
                    .map_err(open_err("stdout"))?,
                None,
            ),
            Output::Spawn => (
                builder(recording_name)
                    .spawn()
                    .map_err(open_err("spawn a viewer"))?,
                None,
            ),
        };
        stream.set_log_time_enabled(false);
        log_static(&stream)?;
        let connect_url = match output {
            Output::Connect(url) => Some(url.clone()),
            _ => None,
        };
        Ok(Self {
            stream: Some(stream),
            temp,
            in_memory: false,
            connect_url,
            #[cfg(feature = "web")]
            web,
        })
    }

    /// An in-memory recording (tests); returns the storage to read back.
    pub fn memory(
        recording_name: &str,
    ) -> Result<(Self, rerun::sink::MemorySinkStorage), OutputError> {
        let (stream, storage) =
            builder(recording_name)
                .memory()
                .map_err(|source| OutputError::Open {
                    what: "memory".into(),
                    source,
                })?;
        stream.set_log_time_enabled(false);
        log_static(&stream)?;
        Ok((
            Self {
                stream: Some(stream),
                temp: None,
                in_memory: true,
                connect_url: None,
                #[cfg(feature = "web")]
                web: None,
            },
            storage,
        ))
    }

    /// The stream to log into.
    pub fn stream(&self) -> &RecordingStream {
        // Only `finish` takes the stream, and it consumes `self`.
        self.stream
            .as_ref()
            .expect("recording stream present until finish")
    }

    /// Embed the layout (active and default).
    pub fn send_blueprint(&self, spec: &LayoutSpec) -> Result<(), OutputError> {
        blueprint(spec)
            .send(
                self.stream(),
                BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )
            .map_err(|e| OutputError::Log(LogError::Stream(e)))
    }

    /// Finalise: flush, write the footer, and for `Save` rename the file over the target.
    /// For `Connect`, an error when the viewer did not take the data within
    /// [`CONNECT_FLUSH_TIMEOUT`]. For `Serve`, the file (if any) is finished the same way and
    /// the servers keep running in [`Finished::serving`].
    pub fn finish(mut self) -> Result<Finished, OutputError> {
        let mut serving = None;
        if let Some(stream) = self.stream.take() {
            if let Some(url) = self.connect_url.take() {
                let flushed = stream.flush_with_timeout(CONNECT_FLUSH_TIMEOUT);
                stream.disconnect();
                drop(stream);
                return match flushed {
                    Ok(()) => Ok(Finished {
                        saved: None,
                        serving: None,
                    }),
                    Err(e) => Err(OutputError::Delivery {
                        url,
                        why: e.to_string(),
                    }),
                };
            }
            stream.flush_blocking().ok();
            serving = self.close(stream);
        }
        let saved = match self.temp.take() {
            Some((temp, target)) => {
                // tempfile creates 0600; a recording is an ordinary file (0644).
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt as _;
                    std::fs::set_permissions(&temp, std::fs::Permissions::from_mode(0o644)).ok();
                }
                temp.persist(&target).map_err(|e| OutputError::Persist {
                    path: target.clone(),
                    source: e.error,
                })?;
                Some(target)
            }
            None => None,
        };
        Ok(Finished { saved, serving })
    }
}

impl Recording {
    /// Close the stream after its final flush: for `Serve`, finalise only the file child
    /// (footer written, its thread joined) and hand the live gRPC server on; otherwise swap the
    /// sink out, which finalises a file sink the same way.
    fn close(&mut self, stream: RecordingStream) -> Option<Serving> {
        #[cfg(feature = "web")]
        if let Some((web, config)) = self.web.take() {
            stream.finalize_deferred_sinks();
            return Some(Serving::new(stream, web, config));
        }
        if !self.in_memory {
            stream.disconnect();
        }
        None
    }
}

/// A temporary file in `target`'s directory, named after it (`.NAME.XXXX.tmp`), removed on drop
/// unless persisted.
fn temp_beside(target: &std::path::Path) -> Result<tempfile::TempPath, OutputError> {
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|source| OutputError::Temp {
            dir: dir.clone(),
            source,
        })?
        .into_temp_path())
}

impl Drop for Recording {
    fn drop(&mut self) {
        // Unfinished: close the stream first, then the TempPath removes the temporary file.
        if let Some(stream) = self.stream.take() {
            if !self.in_memory {
                stream.disconnect();
            }
        }
    }
}
