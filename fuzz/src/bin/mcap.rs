//! The MCAP episode reader (`viz EPISODE.mcap`, `taxposed info`): foxglove JSON and protobuf,
//! ROS 2 CDR PointCloud2, `/scene/points` with classes, chunk compression, summary.
fn main() {
    let dir = taxposed_fuzz::scratch();
    let opts = taxposed::episode::ReadOptions::default();
    afl::fuzz!(|data: &[u8]| {
        let path = taxposed_fuzz::put(&dir, "input.mcap", data);
        let _ = taxposed::episode::read_episode(&path, &opts);
    });
}
