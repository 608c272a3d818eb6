//! The weights loader (`viz --weights W.bpk`): `W.bpk` plus its config `W.json`, packed as
//! `taxposed_fuzz::unpack` records named `w.bpk` and `w.json`.
fn main() {
    let dir = taxposed_fuzz::scratch();
    afl::fuzz!(|data: &[u8]| {
        taxposed_fuzz::clear(&dir);
        for (name, bytes) in taxposed_fuzz::unpack(data) {
            if name == "w.bpk" || name == "w.json" {
                taxposed_fuzz::put(&dir, &name, bytes);
            }
        }
        let _ = taxposed::infer::Predictor::load(&dir.join("w.bpk"));
    });
}
