//! Training (train/eval issue): data pipeline, loop, checkpoints.
