//! The TAX-Pose/NDF `.npz` reader (`viz DEMO.npz`), stored and deflated members.
fn main() {
    let dir = taxposed_fuzz::scratch();
    let opts = taxposed::episode::ReadOptions::default();
    afl::fuzz!(|data: &[u8]| {
        let path = taxposed_fuzz::put(&dir, "input.npz", data);
        let _ = taxposed::episode::read_episode(&path, &opts);
    });
}
