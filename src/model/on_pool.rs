//! Running a whole training run or prediction on a thread of rayon's global pool.
//!
//! Every fused kernel and most of burn-flex's ops split their work with rayon. Called from a
//! thread outside the pool (the program's main thread), each such op hands its work to the
//! pool and sleeps until a worker wakes it: hundreds of hand-offs a step, each a wake-up of two
//! threads. Called from a worker, the op runs there and its halves are shared with the other
//! workers by work stealing, with no hand-off. So `taxposed train` runs as one job on the pool
//! (the model built, trained and saved there), the model benchmark's cases likewise, and `viz`
//! hands each prediction over once.
//!
//! The values are the same bits: the same ops run in the same order, and the kernels give the
//! same bits however rayon splits them (checked: `viz`'s report on `recordings/2racks.mcap`;
//! the weights of 8-step `tiny`, `tiny-equi` and 2-shard `tiny-equi` runs, tensor bytes equal
//! to the main-thread runs'; the resume tests of `tests/train_cli.rs`). A training *step* alone
//! on the pool, its model made on the main thread, did not keep them: three resume tests got
//! other weights. So the unit handed over is the whole run, never one step.
//!
//! Measured (session 26, `case train cpu-equi 8`, one thread, `perf`): the kernel's share of
//! the step's samples 5.8% → 4.7%, the scheduler's functions gone from the profile.
//!
//! Only for work that does not wait on threads of its own which use the pool: with one worker,
//! that would deadlock (the training's data producers and the prediction's push-out threads do
//! not use it).

/// `f()`, run on a worker thread of rayon's global pool (on the calling thread where it is one
/// already); the caller blocks until it returns. A panic in `f` is re-raised here.
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
}

#[cfg(test)]
mod tests {
    use super::on_pool;

    #[test]
    fn the_work_runs_on_a_pool_thread_and_returns_its_value() {
        assert!(
            rayon::current_thread_index().is_none(),
            "a test thread is not a worker"
        );
        let (index, value) = on_pool(|| (rayon::current_thread_index(), 6 * 7));
        assert!(index.is_some(), "ran outside the pool");
        assert_eq!(value, 42);
        // Nested: already on a worker, it runs in place.
        let nested = on_pool(|| {
            let outer = rayon::current_thread_index();
            on_pool(move || rayon::current_thread_index() == outer)
        });
        assert!(nested);
    }
}
