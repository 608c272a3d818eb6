//! The physics oracle's verdicts on placements, as the recording and report show them, with
//! the checks shared out over the available cores (each check is independent and deterministic,
//! so the result does not depend on which thread ran it).

use super::analysis::Verdict;
use crate::episode::Episode;
use crate::geometry::distinct::on_distinct_poses;
use crate::infer::Sample;
use crate::sim::oracle::{Oracle, Outcome};
use crate::sim::SimError;
use nalgebra::Isometry3;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The oracle for `episode`'s meshes (world frame of the observation); `None` where the episode
/// has no mug mesh or no rack mesh, so its placements cannot be judged.
pub fn episode_oracle(episode: &Episode) -> Option<Result<Oracle, SimError>> {
    if episode.meshes.action.is_empty() || episode.meshes.anchor.is_empty() {
        return None;
    }
    Some(Oracle::new(&episode.meshes.action, &episode.meshes.anchor))
}

/// The oracle's verdict on each sample's placement (`Sample::transform`), in draw order; as
/// [`judge_all`].
pub fn judge_samples(oracle: &Oracle, samples: &[Sample]) -> Vec<Option<Verdict>> {
    let placements: Vec<Isometry3<f64>> = samples.iter().map(|s| s.transform).collect();
    judge_all(oracle, &placements)
}

/// The oracle's outcome as the recording shows it.
pub fn verdict(o: &Outcome) -> Verdict {
    Verdict {
        success: o.success,
        failure: o.failure.as_ref().map(|f| f.as_str().to_owned()),
        reason: o.to_string(),
    }
}

/// The oracle's verdict on each `placed_from_observed` (world frame), in order; equal
/// placements (bit for bit) are judged once. A check that panicked leaves its placements
/// unjudged (`None`) rather than shifting the others.
pub fn judge_all(oracle: &Oracle, placements: &[Isometry3<f64>]) -> Vec<Option<Verdict>> {
    on_distinct_poses(placements, |distinct| judge_distinct(oracle, distinct))
}

/// [`judge_all`] without the deduplication: every placement is checked. The checks are taken
/// from one queue by a thread per core (a check's cost varies with how long the mug moves), and
/// a check that panics leaves only its own placement unjudged.
fn judge_distinct(oracle: &Oracle, placements: &[Isometry3<f64>]) -> Vec<Option<Verdict>> {
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, placements.len().max(1));
    let next = AtomicUsize::new(0);
    let worker = || {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(placement) = placements.get(i) else {
                return done;
            };
            let checked = catch_unwind(AssertUnwindSafe(|| verdict(&oracle.check(placement))));
            done.push((i, checked.ok()));
        }
    };
    let mut verdicts = vec![None; placements.len()];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads).map(|_| scope.spawn(worker)).collect();
        for handle in handles {
            // A worker's own panic is caught per check above, so a join cannot fail on one.
            for (i, v) in handle.join().unwrap_or_default() {
                verdicts[i] = v;
            }
        }
    });
    verdicts
}
