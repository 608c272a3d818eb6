//! Training (`taxposed train`): the data pipeline (producer threads, bounded channels), the
//! training loop and its schedule, checkpoints, the JSON-lines log, the progress display and the
//! Rerun training recording.

pub mod checkpoint;
pub mod data;
pub mod log;
pub mod pipeline;
pub mod progress;
pub mod recording;
pub mod run;
pub mod schedule;
