#!/usr/bin/env bash
# Writes the committed seeds under fuzz/seeds/<target>/: one episode written by `taxposed gen`,
# and a tiny trained network's weights and checkpoint (packed as `taxposed::packed_files`
# records). Then assembles the fuzzer's input directories fuzz/corpus/<target>/ (not committed)
# from those seeds, the reader fixtures in tests/fixtures/ (written by Python's mcap, numpy and a
# PLY writer) and the crash files in tests/fixtures/fuzz/. Run after `cargo build --release`
# (the main crate) and `cargo afl build --release` here (for fuzz/target/release/unchunk);
# `--corpus-only` skips regenerating the seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
TAXPOSED=target/release/taxposed
# pack OUT NAME=PATH…: the records of taxposed::packed_files::pack.
pack() {
    python3 - "$@" <<'PY'
import struct, sys
out, files = sys.argv[1], sys.argv[2:]
with open(out, "wb") as f:
    for spec in files:
        name, path = spec.split("=", 1)
        data = open(path, "rb").read()
        f.write(bytes([len(name)]) + name.encode() + struct.pack("<I", len(data)) + data)
PY
}
S=fuzz/seeds
C=fuzz/corpus
assemble() {
    rm -rf "$C"
    mkdir -p "$C"/{mcap,ply,npz,weights,checkpoint,viz}
    cp tests/fixtures/*.mcap "$C/mcap/"
    cp tests/fixtures/*.ply "$C/ply/"
    cp tests/fixtures/*.npz "$C/npz/"
    cp "$S/mcap/gen-2racks.mcap" "$C/viz/"
    for t in mcap ply npz weights checkpoint viz; do
        for d in "$S/$t" "tests/fixtures/fuzz/$t"; do
            if [ -d "$d" ] && [ -n "$(ls -A "$d")" ]; then cp "$d"/* "$C/$t/"; fi
        done
    done
    du -sh "$C"/*
}
if [ "${1:-}" = "--corpus-only" ]; then assemble; exit 0; fi
rm -rf "$S"
mkdir -p "$S"/{mcap,weights,checkpoint,viz}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$TAXPOSED" gen --racks 2 --episodes 1 --seed 7 --out "$work/gen" >/dev/null
cp "$work/gen/"*.mcap "$S/mcap/gen-2racks.mcap"
# The viz target's seeds: episodes without chunks (a chunk's CRC stops nearly every mutation
# inside it at the reader), so mutations reach the model, the oracle and the logging.
for f in "$S/mcap/gen-2racks.mcap" tests/fixtures/{json_zstd,proto_lz4,ros2_none,scene_points}.mcap; do
    fuzz/target/release/unchunk "$f" "$S/viz/$(basename "$f" .mcap)-unchunked.mcap"
done
# A network as small as the config allows (fuzz/micro.json), trained 2 steps: real weights, a
# real checkpoint.
"$TAXPOSED" train --config fuzz/micro.json --steps 2 --stage1-steps 1 --out "$work/run" --quiet >/dev/null
pack "$S/weights/micro" "w.bpk=$work/run/taxposed.bpk" "w.json=$work/run/taxposed.json"
ck=$(ls -d "$work/run/checkpoints/step-"*)
sed "s/$(basename "$ck")/step-000000001/" "$work/run/checkpoints/latest.json" > "$work/latest.json"
pack "$S/checkpoint/micro" "latest.json=$work/latest.json" \
    "manifest.json=$ck/manifest.json" "model.bpk=$ck/model.bpk" "model.json=$ck/model.json" \
    "optim.bpk=$ck/optim.bpk"
assemble
