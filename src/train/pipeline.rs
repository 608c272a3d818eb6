//! The training data pipeline: producer threads make batches into bounded crossbeam channels,
//! the training loop takes them in step order.
//!
//! Determinism: the batch of step `s` is made from an RNG seeded by [`step_seed`]`(seed, s)` only,
//! whichever thread makes it and whenever. So a run resumed at step `s` sees exactly the batches
//! an uninterrupted run would have seen from `s` on.
//!
//! Layout: producer `p` (of `P`) makes the steps `first + p, first + p + P, …` into its own
//! bounded channel; the consumer reads channel `s mod P` for step `s`. Every queue is bounded, the
//! order is fixed, and no reorder buffer is needed.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam::channel::{bounded, Receiver, TryRecvError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The RNG a producer uses for one training step's batch.
pub type StepRng = ChaCha8Rng;

/// Errors of the data pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A producer failed to make the batch of a step.
    #[error("data producer failed at step {step}: {message}")]
    Producer {
        /// The step whose batch failed.
        step: u64,
        /// What the producer reported.
        message: String,
    },
    /// A producer stopped without sending (it panicked, or the run is past its last step).
    #[error("data producer for step {step} stopped (panicked or past the last step)")]
    Disconnected {
        /// The step that was asked for.
        step: u64,
    },
    /// The pipeline configuration cannot work.
    #[error("invalid pipeline configuration: {0}")]
    Config(String),
}

/// A 64-bit mix of `(seed, step, stream)` (SplitMix64 finaliser over the three words): the seed of
/// everything random about one step, per stream (data = 0, model noise = 1, …).
pub fn step_seed(seed: u64, step: u64, stream: u64) -> u64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(step.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(stream.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7))
        .wrapping_add(0x2545_F491_4F6C_DD1D);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Stream id of the data RNG in [`step_seed`].
pub const DATA_STREAM: u64 = 0;
/// Stream id of the model's noise (Gumbel draws) in [`step_seed`]; with several shards, of the
/// first shard's.
pub const MODEL_STREAM: u64 = 1;
/// Stream id of shard `i ≥ 1`'s model noise is `SHARD_STREAM_BASE + i` (see [`model_stream`]).
pub const SHARD_STREAM_BASE: u64 = 1 << 16;

/// The stream of shard `shard`'s model noise in [`step_seed`]: [`MODEL_STREAM`] for the first
/// (so a one-shard run draws what it drew before shards existed), then one stream per shard.
pub fn model_stream(shard: usize) -> u64 {
    match shard {
        0 => MODEL_STREAM,
        i => SHARD_STREAM_BASE + i as u64,
    }
}

/// The ChaCha stream of every training data RNG. `sim::episode_for` draws test scenes on
/// streams `2 << 32 | racks` and train episodes on `1 << 32 | racks`; this one is neither, so no
/// training draw ever repeats a test scene's (train and eval mugs and racks are kept apart).
pub const TRAIN_DATA_CHACHA_STREAM: u64 = (1 << 32) | (1 << 31);

/// The data RNG of `step` for a run seeded with `seed` (on [`TRAIN_DATA_CHACHA_STREAM`]).
pub fn step_rng(seed: u64, step: u64) -> StepRng {
    let mut rng = StepRng::seed_from_u64(step_seed(seed, step, DATA_STREAM));
    rng.set_stream(TRAIN_DATA_CHACHA_STREAM);
    rng
}

/// How many producers and how deep their queues are.
#[derive(Clone, Copy, Debug)]
pub struct PipelineConfig {
    /// Producer threads (≥ 1).
    pub producers: usize,
    /// Batches each producer may have ready ahead of the consumer (≥ 1).
    pub queue_batches: usize,
}

/// What the consumer spent waiting for data.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WaitStats {
    /// Batches taken.
    pub batches: u64,
    /// Batches that were not ready when asked for (the consumer blocked).
    pub waited_batches: u64,
    /// Total time blocked, seconds.
    pub wait_s: f64,
    /// The longest single block, seconds.
    pub max_wait_s: f64,
}

impl WaitStats {
    /// Share of batches the consumer had to wait for, in [0, 1].
    pub fn waited_fraction(&self) -> f64 {
        if self.batches == 0 {
            0.0
        } else {
            self.waited_batches as f64 / self.batches as f64
        }
    }
}

type Message<T> = Result<T, String>;

/// Batches for steps `first..end`, made by producer threads, handed out in step order.
pub struct Pipeline<T> {
    receivers: Vec<Receiver<Message<T>>>,
    handles: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    first_step: u64,
    next_step: u64,
    end_step: u64,
    stats: WaitStats,
}

impl<T: Send + 'static> Pipeline<T> {
    /// Starts the producers for steps `first_step..end_step` of a run seeded with `seed`.
    ///
    /// `make(step, rng)` makes the batch of `step` from `rng` = [`step_rng`]`(seed, step)`; it
    /// must depend on nothing else random for the run to be reproducible.
    pub fn start<F, E>(
        seed: u64,
        first_step: u64,
        end_step: u64,
        config: PipelineConfig,
        make: F,
    ) -> Result<Self, PipelineError>
    where
        F: Fn(u64, &mut StepRng) -> Result<T, E> + Send + Sync + 'static,
        E: std::fmt::Display,
    {
        if config.producers == 0 || config.queue_batches == 0 {
            return Err(PipelineError::Config(format!(
                "producers ({}) and queue_batches ({}) must be at least 1",
                config.producers, config.queue_batches
            )));
        }
        let make = Arc::new(make);
        let stop = Arc::new(AtomicBool::new(false));
        let producers = config.producers as u64;
        let mut receivers = Vec::with_capacity(config.producers);
        let mut handles = Vec::with_capacity(config.producers);
        for p in 0..producers {
            let (tx, rx) = bounded::<Message<T>>(config.queue_batches);
            let make = Arc::clone(&make);
            let stop = Arc::clone(&stop);
            let handle = std::thread::Builder::new()
                .name(format!("taxposed-data-{p}"))
                .spawn(move || {
                    let mut step = first_step + p;
                    while step < end_step && !stop.load(Ordering::Relaxed) {
                        let mut rng = step_rng(seed, step);
                        let message = make(step, &mut rng).map_err(|e| e.to_string());
                        let failed = message.is_err();
                        if tx.send(message).is_err() || failed {
                            break;
                        }
                        step += producers;
                    }
                })
                .map_err(|e| PipelineError::Config(format!("cannot spawn producer thread: {e}")))?;
            receivers.push(rx);
            handles.push(handle);
        }
        Ok(Self {
            receivers,
            handles,
            stop,
            first_step,
            next_step: first_step,
            end_step,
            stats: WaitStats::default(),
        })
    }

    /// The batch of the next step, and that step. Blocks while it is not ready; the time blocked
    /// is added to [`Pipeline::stats`]. `None` after the last step.
    pub fn next_batch(&mut self) -> Option<Result<(u64, T), PipelineError>> {
        if self.next_step >= self.end_step {
            return None;
        }
        let step = self.next_step;
        let index = ((step - self.first_step) % self.receivers.len() as u64) as usize;
        let rx = &self.receivers[index];
        let message = match rx.try_recv() {
            Ok(m) => Ok(m),
            Err(TryRecvError::Disconnected) => Err(PipelineError::Disconnected { step }),
            Err(TryRecvError::Empty) => {
                let t0 = Instant::now();
                let m = rx.recv().map_err(|_| PipelineError::Disconnected { step });
                let waited = t0.elapsed().as_secs_f64();
                self.stats.waited_batches += 1;
                self.stats.wait_s += waited;
                self.stats.max_wait_s = self.stats.max_wait_s.max(waited);
                m
            }
        };
        self.stats.batches += 1;
        self.next_step += 1;
        Some(match message {
            Ok(Ok(batch)) => Ok((step, batch)),
            Ok(Err(message)) => Err(PipelineError::Producer { step, message }),
            Err(e) => Err(e),
        })
    }

    /// The wait statistics so far.
    pub fn stats(&self) -> WaitStats {
        self.stats
    }
}

impl<T> Drop for Pipeline<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Dropping the receivers makes blocked `send`s fail, so every producer ends.
        self.receivers.clear();
        for handle in self.handles.drain(..) {
            let _ = handle.join();
        }
    }
}

/// Measures how long `make` takes per batch on this thread: seconds per batch over `batches`
/// batches (steps `0..batches`). For the pipeline benchmark and `train --measure-data`.
pub fn time_producer<T, E>(
    seed: u64,
    batches: u64,
    make: impl Fn(u64, &mut StepRng) -> Result<T, E>,
) -> Result<f64, E> {
    let t0 = Instant::now();
    for step in 0..batches {
        let mut rng = step_rng(seed, step);
        let _ = make(step, &mut rng)?;
    }
    Ok(t0.elapsed().as_secs_f64() / batches.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;
    use std::time::Duration;

    fn make(step: u64, rng: &mut StepRng) -> Result<(u64, u64), String> {
        Ok((step, rng.random::<u64>()))
    }

    #[test]
    fn batches_come_in_step_order_and_depend_only_on_seed_and_step() {
        let cfg = PipelineConfig {
            producers: 3,
            queue_batches: 2,
        };
        let mut a = Pipeline::start(7, 0, 20, cfg, make).unwrap();
        let all: Vec<(u64, (u64, u64))> = std::iter::from_fn(|| a.next_batch())
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(all.len(), 20);
        for (i, (step, (made_for, _))) in all.iter().enumerate() {
            assert_eq!(*step, i as u64);
            assert_eq!(*made_for, i as u64);
        }
        // Resuming at step 11 with another producer count gives the same batches.
        let cfg1 = PipelineConfig {
            producers: 1,
            queue_batches: 1,
        };
        let mut b = Pipeline::start(7, 11, 20, cfg1, make).unwrap();
        let tail: Vec<_> = std::iter::from_fn(|| b.next_batch())
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(&all[11..], &tail[..]);
        // Another seed gives other data.
        let mut c = Pipeline::start(8, 0, 1, cfg1, make).unwrap();
        let (_, (_, other)) = c.next_batch().unwrap().unwrap();
        assert_ne!(other, all[0].1 .1);
        assert!(c.next_batch().is_none());
    }

    #[test]
    fn producer_error_names_the_step() {
        let cfg = PipelineConfig {
            producers: 2,
            queue_batches: 1,
        };
        let mut p = Pipeline::start(0, 0, 10, cfg, |step, _rng: &mut StepRng| {
            if step == 3 {
                Err(format!("bad sample {step}"))
            } else {
                Ok(step)
            }
        })
        .unwrap();
        for s in 0..3 {
            assert_eq!(p.next_batch().unwrap().unwrap().0, s);
        }
        let err = p.next_batch().unwrap().unwrap_err();
        assert!(err.to_string().contains("step 3"), "{err}");
        assert!(err.to_string().contains("bad sample 3"), "{err}");
    }

    #[test]
    fn slow_producers_show_up_as_wait_and_fast_ones_do_not() {
        let cfg = PipelineConfig {
            producers: 1,
            queue_batches: 1,
        };
        let mut slow = Pipeline::start(0, 0, 4, cfg, |step, _rng: &mut StepRng| {
            std::thread::sleep(Duration::from_millis(30));
            Ok::<_, String>(step)
        })
        .unwrap();
        while let Some(r) = slow.next_batch() {
            r.unwrap();
        }
        let s = slow.stats();
        assert_eq!(s.batches, 4);
        assert!(s.waited_batches >= 3, "{s:?}");
        assert!(s.wait_s >= 0.05, "{s:?}");

        let cfg = PipelineConfig {
            producers: 2,
            queue_batches: 4,
        };
        let mut fast = Pipeline::start(0, 0, 6, cfg, |step, _rng: &mut StepRng| {
            Ok::<_, String>(step)
        })
        .unwrap();
        // A consumer slower than the producers: after the first batches, nothing is waited for.
        std::thread::sleep(Duration::from_millis(50));
        while let Some(r) = fast.next_batch() {
            r.unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(fast.stats().waited_batches, 0, "{:?}", fast.stats());
    }

    #[test]
    fn dropping_early_stops_blocked_producers() {
        let cfg = PipelineConfig {
            producers: 2,
            queue_batches: 1,
        };
        let mut p = Pipeline::start(0, 0, u64::MAX, cfg, make).unwrap();
        p.next_batch().unwrap().unwrap();
        drop(p); // must return: the producers are blocked in `send` and must be released
    }

    #[test]
    fn zero_producers_is_an_error() {
        let cfg = PipelineConfig {
            producers: 0,
            queue_batches: 1,
        };
        assert!(Pipeline::start(0, 0, 1, cfg, make).is_err());
    }

    #[test]
    fn step_seeds_differ_per_step_and_stream() {
        let a = step_seed(1, 2, DATA_STREAM);
        assert_ne!(a, step_seed(1, 3, DATA_STREAM));
        assert_ne!(a, step_seed(1, 2, MODEL_STREAM));
        assert_ne!(a, step_seed(2, 2, DATA_STREAM));
        assert_eq!(a, step_seed(1, 2, DATA_STREAM));
    }
}
