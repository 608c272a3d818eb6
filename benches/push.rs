//! The collision-aware push and the ranking's probe push on the example episode:
//! `recordings/2racks.mcap`, the shipped weights' K = 16 network poses (push off), then
//! `push_out_all` with the yardstick's push (6 mm, 20 iterations, also the probe) and the
//! shipped one (`PushOutConfig::wide`: 14 mm, 60 iterations). Median of `--repeats N`
//! (default 20) wall times, on however many cores are free. Equal poses (equal latent draws)
//! are pushed once since session 13; the line says how many of the K are distinct.
//!
//! `cargo bench --bench push [-- --repeats N]`. Not a test: it reports, it does not fail.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use taxposed::episode::{read_episode, ReadOptions};
use taxposed::geometry::distinct::distinct_poses;
use taxposed::geometry::push_out::push_out_all;
use taxposed::infer::Predictor;
use taxposed::model::config::PushOutConfig;

fn main() {
    let repeats = common::Flags::from_env().get("--repeats", 20).max(1) as usize;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let episode = read_episode(
        &root.join("recordings/2racks.mcap"),
        &ReadOptions::default(),
    )
    .expect("the example episode reads");
    let shipped = Predictor::load(&Predictor::default_weights()).expect("the shipped weights load");
    let mut config = shipped.config().clone();
    config.push_out = None;
    let network = Predictor::from_network(shipped.network().clone(), config);
    let prediction = network
        .predict(&episode.observation, 16, 0)
        .expect("the model predicts");
    let poses: Vec<_> = prediction.samples.iter().map(|s| s.transform).collect();
    let obs = &episode.observation;
    println!(
        "push of K = {} poses ({} distinct), {} action and {} anchor points, median of {repeats}:",
        poses.len(),
        distinct_poses(&poses).1.len(),
        obs.action.len(),
        obs.anchor.len()
    );
    for (name, cfg) in [
        (
            "6 mm, 20 iterations (yardstick; the probe)",
            PushOutConfig::default(),
        ),
        ("14 mm, 60 iterations (shipped)", PushOutConfig::wide()),
    ] {
        let mut ms = Vec::with_capacity(repeats);
        let mut iterations = 0;
        for _ in 0..repeats {
            let t = Instant::now();
            let pushes = push_out_all(&obs.action.points_m, &obs.anchor.points_m, &poses, &cfg);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            iterations = pushes.iter().map(|p| p.iterations).sum::<usize>();
        }
        ms.sort_by(f64::total_cmp);
        println!(
            "  {name}: {:.1} ms ({iterations} iterations over the K poses)",
            ms[ms.len() / 2]
        );
    }
}
