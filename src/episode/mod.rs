//! Episodes: the observation X (action and anchor clouds), the demo Y where the file has one,
//! the ground-truth targets and the meshes. Readers for MCAP, PLY and NPZ, and the MCAP writer.
//!
//! Frames: every cloud, mesh and transform here is in the **world frame** of the file, metres,
//! right-handed, z up (contracts §1). Poses carried by a message (e.g. `foxglove.PointCloud.pose`)
//! are already applied.

pub mod cloud_message;
pub mod episode_json;
pub mod error;
pub mod foxglove_json;
pub mod foxglove_proto;
pub mod limits;
pub mod mcap_read;
pub mod mcap_write;
pub mod npz;
pub mod ply;
pub mod point_fields;
pub mod pointcloud2_cdr;
pub use error::{EpisodeError, EpisodeErrorKind};

use nalgebra::{Isometry3, Point3};
use std::path::{Path, PathBuf};

/// Task name used where a file does not say.
pub const UNKNOWN_TASK: &str = "unknown";

/// How to read an episode file.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadOptions {
    /// `--at SECONDS`: take the observation X as the last message at or before this log time
    /// (seconds) on each cloud topic; `None` = the first message.
    pub at_s: Option<f64>,
    /// Topic of the action cloud (default `/action/points`).
    pub action_topic: String,
    /// Topic of the anchor cloud (default `/anchor/points`).
    pub anchor_topic: String,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            at_s: None,
            action_topic: "/action/points".into(),
            anchor_topic: "/anchor/points".into(),
        }
    }
}

/// Reads one episode file, dispatching on the extension: `.mcap` (contracts §1) or `.npz`
/// (TAX-Pose/NDF: `clouds` `[P, 3]`, `classes` `[P]`, optional `colors` `[P, 3]`). Clouds are
/// in the world frame (message poses applied), metres; non-finite points are dropped and
/// counted in [`Episode::dropped_points`]; non-fatal problems are in [`Episode::warnings`].
///
/// Errors name the file (and the topic or array where there is one) and never panic. Files,
/// clouds and coordinates past the bounds in [`limits`] are refused.
pub fn read_episode(path: &Path, opts: &ReadOptions) -> Result<Episode, EpisodeError> {
    limits::check_file_size(path)?;
    let episode = read_episode_unchecked(path, opts)?;
    limits::check_episode(&episode)?;
    Ok(episode)
}

fn read_episode_unchecked(path: &Path, opts: &ReadOptions) -> Result<Episode, EpisodeError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("mcap") => mcap_read::read_mcap(path, opts),
        // ndarray-npy trusts the shape in each array's header; a crafted one can make it
        // panic (capacity overflow): turn that into an error naming the file.
        Some("npz") => crate::panic_guard::catch_quietly(|| npz::read_npz(path)).unwrap_or_else(|| {
            Err(EpisodeError::file(
                path,
                EpisodeErrorKind::NotFormat {
                    format: "NPZ",
                    detail: "the NPY reader failed on these bytes (impossible array shape?)".into(),
                },
            ))
        }),
        _ => Err(EpisodeError::file(
            path,
            EpisodeErrorKind::NotFormat {
                format: "episode",
                detail: "unknown extension (expected .mcap or .npz; PLY clouds come in pairs: --action A.ply --anchor B.ply)"
                    .into(),
            },
        )),
    }
}

/// Reads an observation from two PLY files (binary or ASCII, float or double `x,y,z`,
/// optional uchar `red,green,blue`): the action cloud and the anchor cloud, world frame,
/// metres. The episode has no demo, no targets and no meshes; its name is the action file's
/// stem.
pub fn read_ply_pair(action: &Path, anchor: &Path) -> Result<Episode, EpisodeError> {
    let (action_cloud, dropped_a) = ply::read_ply_cloud(action)?;
    let (anchor_cloud, dropped_b) = ply::read_ply_cloud(anchor)?;
    Ok(Episode {
        source: action.to_path_buf(),
        name: file_stem(action),
        task: UNKNOWN_TASK.into(),
        kind: EpisodeKind::Observation,
        seed: None,
        observation: Observation {
            action: action_cloud,
            anchor: anchor_cloud,
        },
        demo: None,
        targets: Vec::new(),
        meshes: Meshes::default(),
        dropped_points: dropped_a + dropped_b,
        warnings: Vec::new(),
    })
}

/// Writes `episode` as an MCAP file readable by [`read_episode`], Python's `mcap` and
/// Foxglove: JSON `foxglove.PointCloud` on `/action/points` and `/anchor/points` (observation X
/// at log time 0, demo Y if any at 1 s; identity pose, frame `world`), `/episode`
/// (`taxposed.Episode`) and one `taxposed.Mesh` message per part on `/action/mesh` and
/// `/anchor/mesh`; zstd chunks. Atomic: written to a temporary file in the same directory and
/// renamed, so a failure leaves no partial file. Empty or non-finite clouds are refused.
pub fn write_mcap(path: &Path, episode: &Episode) -> Result<(), EpisodeError> {
    mcap_write::write_mcap(path, episode)
}

/// The file name without its extension, for episodes that carry no name.
pub(crate) fn file_stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "episode".into())
}

/// A point cloud in the world frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cloud {
    /// `[N, 3]` points, metres, world frame. Always finite (readers drop non-finite points).
    pub points_m: Vec<Point3<f32>>,
    /// Optional `[N, 3]` per-point colours (sRGB, 0–255), same order as `points_m`.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl Cloud {
    /// A cloud without colours.
    pub fn from_points(points_m: Vec<Point3<f32>>) -> Self {
        Self {
            points_m,
            colors: None,
        }
    }

    /// Number of points N.
    pub fn len(&self) -> usize {
        self.points_m.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points_m.is_empty()
    }

    /// Mean of the points (metres, world frame); `None` for an empty cloud.
    pub fn centroid_m(&self) -> Option<Point3<f64>> {
        if self.points_m.is_empty() {
            return None;
        }
        let mut sum = nalgebra::Vector3::<f64>::zeros();
        for p in &self.points_m {
            sum += p.coords.cast::<f64>();
        }
        Some(Point3::from(sum / self.points_m.len() as f64))
    }

    /// The cloud moved by `world_from_cloud` (applied to every point; colours kept).
    pub fn transformed(&self, world_from_cloud: &Isometry3<f64>) -> Self {
        let iso = world_from_cloud.cast::<f32>();
        Self {
            points_m: self.points_m.iter().map(|p| iso * p).collect(),
            colors: self.colors.clone(),
        }
    }
}

/// The two segmented clouds of one frame: the action object (mug) and the anchor (racks).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    /// X_A: the action object's cloud, world frame.
    pub action: Cloud,
    /// X_B: the anchor's cloud (one or more racks), world frame.
    pub anchor: Cloud,
}

/// Where an episode came from (`kind` in `taxposed.Episode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EpisodeKind {
    /// Generated by `taxposed gen`.
    Sim,
    /// A recorded demonstration (has a demo Y).
    Demo,
    /// An observation only (no demo, maybe no targets).
    Observation,
}

impl EpisodeKind {
    /// The lowercase name used in files and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Demo => "demo",
            Self::Observation => "observation",
        }
    }
}

/// One valid placement (one mode): a ground-truth cross-pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Target {
    /// e.g. `rack1/peg0`.
    pub name: String,
    /// `placed_from_observed`: maps the observed action cloud X_A onto the valid placement
    /// (world frame on both sides).
    pub transform: Isometry3<f64>,
}

/// Which object a mesh belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MeshObject {
    /// The action object (mug).
    Action,
    /// The anchor (a rack).
    Anchor,
}

/// A triangle mesh (`taxposed.Mesh`), in the world frame and pose of the observation X.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// Action or anchor.
    pub object: MeshObject,
    /// Part name, e.g. `mug` or `rack1`.
    pub part: String,
    /// `[V, 3]` vertices, metres, world frame.
    pub vertices_m: Vec<Point3<f32>>,
    /// `[T, 3]` vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// The meshes of an episode, split by object.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Meshes {
    /// Parts of the action object (usually one: the mug).
    pub action: Vec<Mesh>,
    /// Parts of the anchor (one per rack).
    pub anchor: Vec<Mesh>,
}

/// One episode: what `viz`, `eval` and `info` work on.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// The file it was read from (or will be written to).
    pub source: PathBuf,
    /// Episode name (from `/episode`, else the file stem).
    pub name: String,
    /// Task name, e.g. `mug_on_rack`.
    pub task: String,
    /// sim, demo or observation.
    pub kind: EpisodeKind,
    /// Generator seed, where known.
    pub seed: Option<u64>,
    /// The observation X (first message per topic, or the one picked by `--at`).
    pub observation: Observation,
    /// The demo Y (last message per topic) where the file has more than one message per topic.
    pub demo: Option<Observation>,
    /// Valid placements, one per mode; may be empty.
    pub targets: Vec<Target>,
    /// Meshes in the observation pose; may be empty.
    pub meshes: Meshes,
    /// Non-finite points dropped while reading (all clouds together).
    pub dropped_points: usize,
    /// Non-fatal problems met while reading (e.g. a truncated file read from its complete
    /// messages), one line each, naming the file.
    pub warnings: Vec<String>,
}
