//! The sim (sim issue): procedural mugs and racks, multi-rack scenes, demos, point clouds, the
//! physics success oracle, and complete sim episodes.
//!
//! World frame: z up, table top at z = 0, metres. Transforms are `Isometry3<f64>` named
//! `target_from_source`; a target's transform is `placed_from_observed` (maps the observed mug
//! cloud X_A onto a hanging mug).
//!
//! - [`mug`], [`rack`]: the shape families and their documented parameter ranges.
//! - [`scene`]: racks laid out on the table, the hanging pose on every peg.
//! - [`clouds`], [`augment`]: surface sampling, depth cameras, the training augmentations.
//! - [`oracle`]: does the mug, put at a pose, hang? (rapier3d drop test).
//! - [`episode_for`] / [`training_sample`]: what gen, train, eval and viz use.

pub mod augment;
pub mod clouds;
pub mod convex_parts;
pub mod episode_gen;
pub mod glam_convert;
pub mod handle_hole;
pub mod mug;
pub mod obj_mesh;
pub mod oracle;
pub mod penetration;
pub mod rack;
pub mod scene;
pub mod surface_mesh;
pub mod training;

pub use episode_gen::{episode_for, episode_name, episode_with_mug, episode_with_pose, Split};
pub use oracle::{Failure, Oracle, Outcome};
pub use training::{training_sample, MugPose, SampleOptions, TrainingSample};

/// What can go wrong in the sim. Displayed as one line.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A parameter out of its range (e.g. 0 racks).
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// Racks could not be placed without overlap.
    #[error("scene layout failed: {0}")]
    Layout(String),
    /// A mesh is unusable (empty, non-finite, bad indices).
    #[error("bad mesh: {0}")]
    Mesh(String),
    /// No scene for this seed gave a demo that passes the oracle.
    #[error("no valid demo for {racks} racks, seed {seed} after {attempts} scenes")]
    NoValidDemo {
        /// Racks asked for.
        racks: usize,
        /// Seed.
        seed: u64,
        /// Scenes tried.
        attempts: usize,
    },
}
