//! The evaluation report (`taxposed eval --report eval.json`): the table's rows plus every
//! episode's per-sample scores, so a script can recompute or slice any number.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::eval::metrics::{EpisodeScore, Summary};
use crate::sim::MugPose;

/// Format string of [`EvalReport`]; changes when a field's meaning changes.
pub const EVAL_REPORT_FORMAT: &str = "taxposed.eval/1";

/// One evaluated model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Table label, e.g. `TAX-PoseD (learned prior)`.
    pub label: String,
    /// The weights file evaluated.
    pub weights: String,
    /// SHA-256 of the weights, where known.
    pub weights_sha256: Option<String>,
    /// The model configuration's name.
    pub config: String,
    /// `learned_prior`, `uniform_prior` or `tax_pose`.
    pub variant: String,
    /// SHA-256 of the refinement network's weights, where the row has a refinement stage
    /// (omitted otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refiner_sha256: Option<String>,
}

/// The episodes of one (model, racks) cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Index into [`EvalReport::models`].
    pub model: usize,
    /// Racks per scene.
    pub racks: usize,
    /// Per-episode scores, in episode order.
    pub episodes: Vec<EpisodeScore>,
}

/// Everything `taxposed eval` measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// [`EVAL_REPORT_FORMAT`].
    pub format: String,
    /// The evaluation seed (test scenes are `sim::episode_for(racks, seed + i, Split::Test)`).
    pub seed: u64,
    /// Samples per episode, K.
    pub samples: usize,
    /// How the test scenes pose the mug (reports written before this field: arbitrary).
    #[serde(default)]
    pub mug_pose: MugPose,
    /// The mesh mug of every test scene (its name), where one replaced the procedural mugs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mug_mesh: Option<String>,
    /// The models evaluated.
    pub models: Vec<ModelInfo>,
    /// The table: one summary per (model, racks).
    pub rows: Vec<Summary>,
    /// The per-episode detail behind each row, same order as `rows`.
    pub cells: Vec<Cell>,
    /// Wall time of the whole evaluation, seconds.
    pub wall_s: f64,
}

/// Errors writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The file could not be written.
    #[error("eval report {path}: {message}")]
    Write {
        /// The report path.
        path: String,
        /// What went wrong.
        message: String,
    },
}

impl EvalReport {
    /// Writes the report as pretty JSON, atomically (temp file + rename). Non-finite numbers
    /// (e.g. the mean error of zero episodes) are written as `null`.
    pub fn write(&self, path: &Path) -> Result<(), ReportError> {
        let err = |message: String| ReportError::Write {
            path: path.display().to_string(),
            message,
        };
        let json = serde_json::to_vec_pretty(self).map_err(|e| err(e.to_string()))?;
        crate::train::checkpoint::write_atomic(path, &json).map_err(|e| err(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::metrics::SampleScore;

    #[test]
    fn report_round_trips_through_json() {
        let ep = EpisodeScore {
            name: "2racks-0001".into(),
            racks: vec!["rack0".into(), "rack1".into()],
            samples: vec![SampleScore {
                success: Some(true),
                failure: None,
                closest_target: Some("rack0/peg0".into()),
                rotation_error_deg: Some(3.0),
                translation_error_m: Some(0.01),
                centroid_error_m: Some(0.004),
                plausibility: None,
            }],
            prior_mass: Some(vec![0.5, 0.5]),
            sweep: None,
        };
        let row = Summary::new("m", 2, std::slice::from_ref(&ep));
        let report = EvalReport {
            format: EVAL_REPORT_FORMAT.into(),
            seed: 1,
            mug_pose: MugPose::Arbitrary,
            mug_mesh: None,
            samples: 1,
            models: vec![ModelInfo {
                label: "m".into(),
                weights: "assets/x.bpk".into(),
                weights_sha256: None,
                config: "cpu-default".into(),
                variant: "learned_prior".into(),
                refiner_sha256: None,
            }],
            rows: vec![row],
            cells: vec![Cell {
                model: 0,
                racks: 2,
                episodes: vec![ep],
            }],
            wall_s: 1.0,
        };
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("eval.json");
        report.write(&p).unwrap();
        let back: EvalReport = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        assert_eq!(back, report);
        let err = report
            .write(&tmp.path().join("no/such/dir/eval.json"))
            .unwrap_err();
        assert!(err.to_string().contains("eval.json"), "{err}");
    }
}
