//! Evaluation (train/eval issue): metrics and the comparison table.
