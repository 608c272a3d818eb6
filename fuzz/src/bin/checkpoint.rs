//! The training checkpoint reader (`train --resume`): `latest.json` and one checkpoint
//! directory (`manifest.json`, `model.bpk`, `model.json`, `optim.bpk`), packed as
//! `taxposed_fuzz::unpack` records; `latest.json` is written at the root, the rest into
//! `step-000000001/`.
fn main() {
    let dir = taxposed_fuzz::scratch();
    let device = taxposed::infer::inference_device();
    afl::fuzz!(|data: &[u8]| {
        taxposed_fuzz::clear(&dir);
        let ckpt = dir.join("step-000000001");
        std::fs::create_dir_all(&ckpt).expect("checkpoint dir");
        for (name, bytes) in taxposed_fuzz::unpack(data) {
            let at = if name == "latest.json" { &dir } else { &ckpt };
            taxposed_fuzz::put(at, &name, bytes);
        }
        let _ = taxposed::train::run::load_latest_checkpoint(&dir, &device);
    });
}
