//! Weights for tests that run `viz`: what the recording shows does not depend on training.

use std::path::{Path, PathBuf};

/// The shipped weights if they exist, else random weights of the CPU default config written
/// into `dir` (as `random.bpk` + `random.json`).
pub fn weights_in(dir: &Path) -> PathBuf {
    let shipped = taxposed::infer::Predictor::default_weights();
    if shipped.is_file() {
        return shipped;
    }
    let path = dir.join("random.bpk");
    let config = taxposed::model::config::ModelConfig::cpu_default();
    let p = taxposed::infer::Predictor::from_config(&config, 7);
    taxposed::model::training::save_weights(p.network(), p.config(), &path).unwrap();
    path
}
