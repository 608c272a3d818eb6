//! taxposed: TAX-PoseD (distributional cross-pose estimation) and a Rerun debugger for it.
//!
//! Units: metres, radians internally (degrees only in reports), right-handed, z up.
//! Transforms are named `target_from_source` (e.g. `world_from_mug`).

pub mod episode;
pub mod error_line;
pub mod eval;
pub mod geometry;
pub mod infer;
pub mod malloc_tuning;
pub mod model;
pub mod packed_files;
pub mod panic_guard;
pub mod ranking;
pub mod refine;
pub mod sim;
pub mod train;
pub mod viz;
