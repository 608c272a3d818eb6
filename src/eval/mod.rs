//! Evaluation (`taxposed eval`): the paper's metrics, the comparison table and the JSON report.

pub mod metrics;
pub mod report;
pub mod run;
pub mod table;
