//! Reading a `viz` recording back with Rerun's own decoder (`re_log_encoding`), for tests and
//! tools: which entities exist, and the values of a component per row with its `episode` and
//! `sample` times. The blueprint store is kept apart: only its values' text is offered, to check
//! which views the embedded layout names.

use super::entity_paths as paths;
use rerun::external::arrow::array::Array as _;
use rerun::external::re_chunk_store::external::re_chunk::ChunkComponentSlicer as Slicer;
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use rerun::{ComponentIdentifier, StoreKind};
use std::collections::BTreeSet;
use std::path::Path;

/// Errors reading a recording back.
#[derive(Debug, thiserror::Error)]
pub enum ReadbackError {
    /// Cannot open the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not a decodable .rrd.
    #[error("decode: {0}")]
    Decode(String),
}

/// Times of one row: `(episode, sample)`, `None` where the row is not on that timeline (static).
pub type RowTime = (Option<i64>, Option<i64>);

/// The recording's chunks (recording store only), in file order.
pub struct Readback {
    chunks: Vec<Chunk>,
    /// The blueprint store's chunks (the embedded layout), in file order.
    blueprint_chunks: Vec<Chunk>,
    /// Number of blueprint messages seen (the embedded layout).
    pub blueprint_messages: usize,
    /// Number of distinct recording stores in the file.
    pub recordings: usize,
}

impl Readback {
    /// Decode an .rrd file.
    pub fn from_file(path: &Path) -> Result<Self, ReadbackError> {
        let file = std::fs::File::open(path).map_err(|source| ReadbackError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let msgs = DecoderApp::decode_eager(std::io::BufReader::new(file))
            .map_err(|e| ReadbackError::Decode(e.to_string()))?
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ReadbackError::Decode(e.to_string()))?;
        Self::from_msgs(msgs)
    }

    /// From decoded messages (e.g. a memory sink's `take()`).
    pub fn from_msgs(msgs: Vec<LogMsg>) -> Result<Self, ReadbackError> {
        let mut chunks = Vec::new();
        let mut blueprint_chunks = Vec::new();
        let mut blueprint_messages = 0;
        let mut stores = BTreeSet::new();
        for msg in msgs {
            let LogMsg::ArrowMsg(store_id, arrow_msg) = msg else {
                continue;
            };
            let chunk = Chunk::from_arrow_msg(&arrow_msg)
                .map_err(|e| ReadbackError::Decode(e.to_string()))?;
            if store_id.kind() != StoreKind::Recording {
                blueprint_messages += 1;
                blueprint_chunks.push(chunk);
                continue;
            }
            stores.insert(format!("{store_id:?}"));
            chunks.push(chunk);
        }
        Ok(Self {
            chunks,
            blueprint_chunks,
            blueprint_messages,
            recordings: stores.len(),
        })
    }

    /// All entity paths with data, without the leading `/` (e.g. `world/prior/action`).
    pub fn entities(&self) -> BTreeSet<String> {
        self.chunks
            .iter()
            .map(|c| {
                c.entity_path()
                    .to_string()
                    .trim_start_matches('/')
                    .to_owned()
            })
            .collect()
    }

    fn rows<'a, S: Slicer + 'a, T>(
        &'a self,
        entity: &str,
        component: &str,
        f: impl Fn(S::Item<'a>) -> T,
    ) -> Vec<(RowTime, T)> {
        let entity = entity.trim_start_matches('/');
        let Ok(component) = ComponentIdentifier::try_new(component) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for c in &self.chunks {
            if c.entity_path().to_string().trim_start_matches('/') != entity {
                continue;
            }
            let row_time = RowTimes::of(c);
            // The slicer skips rows without this component; pair the rest with their row numbers.
            let present: Vec<usize> = match c.components().get_array(component) {
                Some(list) => (0..list.len()).filter(|&i| !list.is_null(i)).collect(),
                None => continue,
            };
            for (row, item) in present.into_iter().zip(c.iter_slices::<S>(component)) {
                let t = row_time.at(row);
                out.push((t, f(item)));
            }
        }
        out.sort_by_key(|(t, _)| *t);
        out
    }

    /// f32 values of `component` (e.g. `Prior:probability`) on `entity`, one entry per row.
    pub fn f32s(&self, entity: &str, component: &str) -> Vec<(RowTime, Vec<f32>)> {
        self.rows::<f32, _>(entity, component, |s| s.to_vec())
    }

    /// f64 values of `component` (e.g. `Scalars:scalars`) on `entity`.
    pub fn f64s(&self, entity: &str, component: &str) -> Vec<(RowTime, Vec<f64>)> {
        self.rows::<f64, _>(entity, component, |s| s.to_vec())
    }

    /// Points of `Points3D:positions` (or any `[f32; 3]` component) on `entity`.
    pub fn positions(&self, entity: &str) -> Vec<(RowTime, Vec<[f32; 3]>)> {
        self.rows::<[f32; 3], _>(entity, "Points3D:positions", |s| s.to_vec())
    }

    /// String values of `component` on `entity`.
    pub fn strings(&self, entity: &str, component: &str) -> Vec<(RowTime, Vec<String>)> {
        self.rows::<String, _>(entity, component, |s| {
            s.into_iter().map(|a| a.to_string()).collect()
        })
    }

    /// Boolean values of `component` on `entity`.
    pub fn bools(&self, entity: &str, component: &str) -> Vec<(RowTime, Vec<bool>)> {
        self.rows::<bool, _>(entity, component, |s| s.iter().collect())
    }

    /// Every row's content as `(entity, component, time, value)` with the value in arrow's debug
    /// form, sorted: two recordings of the same data give equal lists, however the SDK chunked
    /// them and whatever their recording ids and row ids. The recording properties
    /// (`/__properties`: name, start time) are left out, as `rerun rrd compare` does.
    pub fn content(&self) -> Vec<(String, String, RowTime, String)> {
        let mut out = Vec::new();
        for c in &self.chunks {
            let entity = c.entity_path().to_string();
            if entity.starts_with("/__") {
                continue;
            }
            let row_time = RowTimes::of(c);
            for (component, column) in c.components().iter() {
                let list = &column.list_array;
                for row in 0..list.len() {
                    if list.is_null(row) {
                        continue;
                    }
                    let t = row_time.at(row);
                    out.push((
                        entity.clone(),
                        component.to_string(),
                        t,
                        format!("{:?}", list.value(row)),
                    ));
                }
            }
        }
        out.sort();
        out
    }

    /// Every value in the embedded layout (view names, origins, contents), in arrow's debug
    /// form, one string per row and component: what a test searches for a view's origin.
    pub fn blueprint_values(&self) -> Vec<String> {
        let mut out = Vec::new();
        for c in &self.blueprint_chunks {
            for (_, column) in c.components().iter() {
                let list = &column.list_array;
                for row in 0..list.len() {
                    if !list.is_null(row) {
                        out.push(format!("{:?}", list.value(row)));
                    }
                }
            }
        }
        out
    }

    /// Timelines used anywhere in the recording.
    pub fn timelines(&self) -> BTreeSet<String> {
        self.chunks
            .iter()
            .flat_map(|c| c.timelines().keys().map(|k| k.to_string()))
            .collect()
    }
}

/// The `episode` and `sample` times of every row of one chunk (`None` where the chunk is not on
/// that timeline).
struct RowTimes {
    episode: Option<Vec<i64>>,
    sample: Option<Vec<i64>>,
}

impl RowTimes {
    fn of(c: &Chunk) -> Self {
        let times = |name: &'static str| {
            c.timelines()
                .get(&rerun::TimelineName::from_static_str(name))
                .map(|t| t.times_raw().to_vec())
        };
        Self {
            episode: times(paths::TIMELINE_EPISODE),
            sample: times(paths::TIMELINE_SAMPLE),
        }
    }

    fn at(&self, row: usize) -> RowTime {
        (
            self.episode.as_ref().map(|v| v[row]),
            self.sample.as_ref().map(|v| v[row]),
        )
    }
}
