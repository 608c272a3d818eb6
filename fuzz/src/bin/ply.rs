//! The PLY reader (`viz --action A.ply --anchor B.ply`), ASCII and binary.
fn main() {
    let dir = taxposed_fuzz::scratch();
    afl::fuzz!(|data: &[u8]| {
        let path = taxposed_fuzz::put(&dir, "input.ply", data);
        let _ = taxposed::episode::ply::read_ply_cloud(&path);
    });
}
