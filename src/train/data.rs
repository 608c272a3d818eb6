//! Where training examples come from: fresh sim scenes (`sim::training_sample`, with the
//! augmentations of method.md) and, with `--data DIR`, the demos of episode files, augmented the
//! same way (X made from Y by a random mug motion and a random rack yaw and shift).
//!
//! Everything random is drawn from the step's RNG, so a batch depends on (seed, step) only.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Point3;
use rand::Rng;

use crate::episode::{read_episode, Cloud, Observation, ReadOptions};
use crate::model::training::TrainingExample;
use crate::sim::augment::{add_noise, downsample, FPS_PROBABILITY, NOISE_SIGMA_M};
use crate::sim::training::{
    centroid, demo_and_observation, random_action_motion, random_anchor_motion, MAX_ACTION_OFFSET_M,
};
use crate::sim::{training_sample, SampleOptions};
use crate::train::pipeline::StepRng;

/// Errors loading the episode files of `--data`.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The directory cannot be listed.
    #[error("--data {path}: {source}")]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// An episode file could not be read.
    #[error("--data: {0}")]
    Episode(#[from] crate::episode::EpisodeError),
    /// An episode has no demo Y to learn from.
    #[error("--data: {path}: the episode has no demo (one message per cloud topic); training needs a demo Y")]
    NoDemo {
        /// The file.
        path: PathBuf,
    },
    /// `--data` with a refiner configuration: episode demos are not cropped.
    #[error("--data {path}: a refiner configuration (refine_crop) trains on sim scenes only")]
    RefinerData {
        /// The directory.
        path: PathBuf,
    },
    /// The directory has no episode files.
    #[error("--data {path}: no .mcap or .npz episode files")]
    Empty {
        /// The directory.
        path: PathBuf,
    },
}

/// Demos read from episode files: the Y clouds only.
#[derive(Clone, Debug, Default)]
pub struct Demos {
    /// `(file, demo Y)` per episode, in file-name order.
    pub demos: Vec<(PathBuf, Observation)>,
}

impl Demos {
    /// Reads every `.mcap` / `.npz` file of `dir` (sorted by name); each must have a demo.
    pub fn load(dir: &Path) -> Result<Self, DataError> {
        let entries = std::fs::read_dir(dir).map_err(|source| DataError::Dir {
            path: dir.into(),
            source,
        })?;
        let mut files = Vec::new();
        for entry in entries {
            let p = entry
                .map_err(|source| DataError::Dir {
                    path: dir.into(),
                    source,
                })?
                .path();
            let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
            if p.is_file() && (ext == "mcap" || ext == "npz") {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(DataError::Empty { path: dir.into() });
        }
        let mut demos = Vec::with_capacity(files.len());
        for f in files {
            let ep = read_episode(&f, &ReadOptions::default())?;
            let demo = ep
                .demo
                .ok_or_else(|| DataError::NoDemo { path: f.clone() })?;
            demos.push((f, demo));
        }
        Ok(Self { demos })
    }
}

/// Makes the examples of one batch.
#[derive(Clone, Debug)]
pub struct ExampleMaker {
    /// Sim options (racks, point budgets, augmentation on).
    pub sim: SampleOptions,
    /// Demos from episode files, if any.
    pub demos: Option<Arc<Demos>>,
    /// Share of examples drawn from `demos`.
    pub episode_share: f64,
    /// A mixed-rack set (empty: every sim scene has `sim.racks` racks). Each batch draws one
    /// rack count r from this list; its examples get `sim.points_anchor · r / sim.racks`
    /// anchor points, the density of a `sim.racks`-rack scene, so that one batch shares one
    /// anchor size and every rack count meets the network at the density inference gives it.
    pub rack_mix: Vec<usize>,
}

/// Anchor points of an r-rack scene at the density of `points_anchor` points on `racks` racks
/// (at least 1).
pub fn anchor_points_for_racks(points_anchor: usize, racks: usize, r: usize) -> usize {
    ((points_anchor * r) as f64 / racks.max(1) as f64)
        .round()
        .max(1.0) as usize
}

impl ExampleMaker {
    /// `batch` examples from `rng`.
    pub fn batch(&self, batch: usize, rng: &mut StepRng) -> Vec<TrainingExample> {
        self.batch_with_max_tilt(batch, self.sim.max_tilt_rad, rng)
    }

    /// `batch` examples from `rng` with the sim mug's tilt from upright bounded by
    /// `max_tilt_rad` (radians; `None`: any rotation; see [`SampleOptions::max_tilt_rad`]), for
    /// a rotation curriculum. Episode-file examples keep their own poses.
    pub fn batch_with_max_tilt(
        &self,
        batch: usize,
        max_tilt_rad: Option<f64>,
        rng: &mut StepRng,
    ) -> Vec<TrainingExample> {
        let mut sim = SampleOptions {
            max_tilt_rad,
            ..self.sim.clone()
        };
        // Drawn only with a mix, so that a run without one keeps its random stream.
        if !self.rack_mix.is_empty() {
            let r = self.rack_mix[rng.random_range(0..self.rack_mix.len())];
            if sim.crop.is_none() {
                sim.points_anchor = anchor_points_for_racks(sim.points_anchor, sim.racks, r);
            }
            sim.racks = r;
        }
        (0..batch).map(|_| self.example(&sim, rng)).collect()
    }

    fn example(&self, sim: &SampleOptions, rng: &mut StepRng) -> TrainingExample {
        if let Some(demos) = &self.demos {
            if !demos.demos.is_empty() && rng.random_bool(self.episode_share) {
                let (_, demo) = &demos.demos[rng.random_range(0..demos.demos.len())];
                return example_from_demo(demo, sim.points_action, sim.points_anchor, rng);
            }
        }
        let s = training_sample(rng, sim);
        TrainingExample {
            demo: s.demo,
            observation: s.observation,
            placed_from_observed: s.placed_from_observed,
        }
    }
}

fn to_f64(c: &Cloud) -> Vec<Point3<f64>> {
    c.points_m.iter().map(|p| p.cast::<f64>()).collect()
}

/// An example from a recorded demo Y: each object downsampled to its budget (FPS or random),
/// 1 mm noise, the mug moved by a uniform rotation and up to 0.5 m, the anchor by a random yaw
/// and an xy shift; the ground truth is `T1 · T0⁻¹` (as in `sim::training_sample`).
pub fn example_from_demo(
    demo: &Observation,
    points_action: usize,
    points_anchor: usize,
    rng: &mut impl Rng,
) -> TrainingExample {
    let mut mug = downsample(&to_f64(&demo.action), points_action, FPS_PROBABILITY, rng);
    let mut racks = downsample(&to_f64(&demo.anchor), points_anchor, FPS_PROBABILITY, rng);
    add_noise(&mut mug, NOISE_SIGMA_M, rng);
    add_noise(&mut racks, NOISE_SIGMA_M, rng);
    let t0 = random_action_motion(rng, &centroid(&mug), MAX_ACTION_OFFSET_M);
    let t1 = random_anchor_motion(rng, &centroid(&racks));
    let (demo, observation) = demo_and_observation(&mug, &racks, &t0, &t1);
    TrainingExample {
        demo,
        observation,
        placed_from_observed: t1 * t0.inverse(),
    }
}

/// A maker of augmented 2-rack sim examples only, with these point budgets (for tests).
#[cfg(test)]
pub(crate) fn sim_only_maker(points_action: usize, points_anchor: usize) -> ExampleMaker {
    ExampleMaker {
        sim: SampleOptions {
            racks: 2,
            points_action,
            points_anchor,
            augment: true,
            mug_pose: Default::default(),
            max_tilt_rad: None,
            crop: None,
            camera_view_share: 0.0,
            camera_upright_share: 0.0,
        },
        demos: None,
        episode_share: 0.0,
        rack_mix: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::pipeline::step_rng;

    #[test]
    fn demo_examples_map_x_onto_y_up_to_the_anchor_motion() {
        let mut rng = step_rng(1, 0);
        let s = training_sample(
            &mut rng,
            &SampleOptions {
                racks: 2,
                points_action: 64,
                points_anchor: 96,
                augment: true,
                mug_pose: Default::default(),
                max_tilt_rad: None,
                crop: None,
                camera_view_share: 0.0,
                camera_upright_share: 0.0,
            },
        );
        let ex = example_from_demo(&s.demo, 32, 48, &mut rng);
        assert_eq!(ex.observation.action.len(), 32);
        assert_eq!(ex.demo.anchor.len(), 48);
        // T·X_A keeps Y_A's distances to the anchor points (X_B = T1 Y_B).
        let t = ex.placed_from_observed;
        for i in 0..32 {
            let placed = t * ex.observation.action.points_m[i].cast::<f64>();
            for j in (0..48).step_by(7) {
                let d_x = (placed - ex.observation.anchor.points_m[j].cast::<f64>()).norm();
                let d_y = (ex.demo.action.points_m[i] - ex.demo.anchor.points_m[j]).norm() as f64;
                assert!((d_x - d_y).abs() < 1e-4, "{d_x} vs {d_y}");
            }
        }
    }

    #[test]
    fn batches_are_deterministic_per_rng_seed() {
        let maker = sim_only_maker(32, 32);
        let a = maker.batch(2, &mut step_rng(3, 5));
        let b = maker.batch(2, &mut step_rng(3, 5));
        let c = maker.batch(2, &mut step_rng(3, 6));
        assert_eq!(a[1].observation, b[1].observation);
        assert_ne!(a[0].observation, c[0].observation);
    }

    #[test]
    fn a_rack_mix_gives_each_batch_one_count_at_the_reference_density() {
        let maker = ExampleMaker {
            sim: SampleOptions {
                racks: 2,
                points_action: 16,
                points_anchor: 40,
                augment: false,
                ..Default::default()
            },
            demos: None,
            episode_share: 0.0,
            rack_mix: vec![1, 3],
        };
        let mut sizes = std::collections::BTreeSet::new();
        for step in 0..12 {
            let batch = maker.batch(2, &mut step_rng(4, step));
            let n = batch[0].observation.anchor.len();
            assert!(batch.iter().all(|e| e.observation.anchor.len() == n));
            assert!(batch.iter().all(|e| e.demo.anchor.len() == n));
            sizes.insert(n);
        }
        // 40 points on 2 racks: 20 on one rack, 60 on three; no batch keeps the 2-rack size.
        assert_eq!(sizes.into_iter().collect::<Vec<_>>(), vec![20, 60]);
        assert_eq!(anchor_points_for_racks(192, 2, 3), 288);
        assert_eq!(anchor_points_for_racks(1, 2, 1), 1);
    }

    #[test]
    fn empty_or_missing_data_dir_is_a_clear_error() {
        let tmp = tempfile::tempdir().unwrap();
        let err = Demos::load(tmp.path()).unwrap_err().to_string();
        assert!(err.contains("no .mcap or .npz"), "{err}");
        let err = Demos::load(&tmp.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("nope"), "{err}");
    }
}
