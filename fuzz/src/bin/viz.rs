//! `viz EPISODE.mcap` end to end on one fuzzed episode: the MCAP reader, the shipped model
//! (`assets/taxposed.bpk`, K = 2 samples, the push included), q(z|Y) where the episode has a
//! demo, the physics oracle on every placement where it has meshes, the analysis, and the Rerun
//! logging, encoded to `.rrd` bytes in memory. A panic, or an input past AFL's `-t` limit, is a
//! finding: every stage must finish in bounded time on any episode the reader accepts.
//!
//! The network loads on the first input, after AFL's fork server has forked (threads made
//! before the fork would not survive into the child), and is reused in the persistent loop.
use std::sync::OnceLock;
use taxposed::episode::{read_episode, ReadOptions};
use taxposed::infer::Predictor;
use taxposed::viz::analysis::EpisodeAnalysis;
use taxposed::viz::judge::{episode_oracle, judge_samples};
use taxposed::viz::log::{log_episode, log_static};

/// Samples per episode: fewer than `viz`'s 16, for executions per second; the stages are the same.
const SAMPLES_K: usize = 2;

fn main() {
    let dir = taxposed_fuzz::scratch();
    let opts = ReadOptions::default();
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/taxposed.bpk");
    // A panic ends the process (AFL counts it as the crash), so no state outlives one.
    let predictor = std::panic::AssertUnwindSafe(OnceLock::<Predictor>::new());
    afl::fuzz!(|data: &[u8]| {
        let predictor = predictor.get_or_init(|| {
            Predictor::load(&weights).expect("the viz fuzz target needs the shipped weights")
        });
        let path = taxposed_fuzz::put(&dir, "input.mcap", data);
        let Ok(episode) = read_episode(&path, &opts) else {
            return;
        };
        let Ok(mut prediction) = predictor.predict(&episode.observation, SAMPLES_K, 0) else {
            return;
        };
        if let Some(demo) = &episode.demo {
            prediction.posterior = predictor.posterior(demo).ok();
        }
        let verdicts = match episode_oracle(&episode) {
            Some(Ok(oracle)) => judge_samples(&oracle, &prediction.samples),
            None | Some(Err(_)) => Vec::new(),
        };
        let analysis = EpisodeAnalysis::new(&episode, &prediction, &verdicts);
        let (rec, storage) = rerun::RecordingStreamBuilder::new("taxposed_fuzz")
            .memory()
            .expect("an in-memory recording");
        if log_static(&rec).is_ok() {
            let _ = log_episode(&rec, 0, &episode, &prediction, &analysis);
        }
        rec.flush_blocking().ok();
        let _ = storage.drain_as_bytes();
        // Without this, rerun 0.36.3 keeps a dropped memory recording's two threads alive (the
        // storage and the sink hold each other): over thousands of inputs in AFL's persistent
        // loop they exhausted the 4 GB address-space limit and aborted.
        rec.disconnect();
    });
}
