//! The Rerun recording of one run of `viz`: entity paths, colour maps, the blueprint, logging an
//! [`Episode`](crate::episode::Episode) with its [`Prediction`](crate::infer::Prediction), and
//! the JSON report.
//!
//! ```text
//! Episode + Prediction + oracle verdicts ─► EpisodeAnalysis ─► log_episode (recording)
//!                                                          └─► EpisodeReport (JSON)
//! (--sweep) decode_sweep ─► judge_sweep ─► SweepAnalysis ─┘ (EpisodeAnalysis::sweep)
//! ```

pub mod analysis;
pub mod blueprint;
pub mod colormap;
pub mod entity_paths;
pub mod judge;
pub mod log;
mod log_sweep;
pub mod output;
pub mod readback;
pub mod report;
pub mod serve;
pub mod summary;
pub mod sweep;

#[cfg(test)]
mod tests;

pub use analysis::{EpisodeAnalysis, SampleAnalysis, Verdict};
pub use blueprint::LayoutSpec;
pub use log::{log_episode, LogError};
pub use output::{Finished, Output, OutputError, Recording};
pub use serve::{ServeConfig, ServeError, Serving};
