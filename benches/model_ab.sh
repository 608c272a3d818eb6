#!/bin/bash
# Two model-bench binaries alternated on one case: the median and minimum of each run.
# Usage: benches/model_ab.sh BEFORE_BIN AFTER_BIN ROUNDS CASE CONFIG ARG
# (BEFORE_BIN, e.g., a copy of target/release/deps/model-* built at the base commit; CASE as
# `cargo bench --bench model -- case CASE CONFIG ARG`). One thread (RAYON_NUM_THREADS=1).
# Prints one line per run, then each side's median of the run medians. Not a test: it reports.
set -euo pipefail
before=$1; after=$2; rounds=$3; shift 3
out=$(mktemp); trap 'rm -f "$out"' EXIT
for _ in $(seq "$rounds"); do
  for label in before after; do
    bin=$before; [ "$label" = after ] && bin=$after
    line=$(RAYON_NUM_THREADS=1 "$bin" case "$@" 2>/dev/null | grep '^RESULT')
    echo "$label $line" | tee -a "$out"
  done
done
python3 - "$out" <<'PY'
import re, statistics, sys
runs = {}
for line in open(sys.argv[1]):
    label = line.split()[0]
    runs.setdefault(label, []).append(float(re.search(r"median_ms=([0-9.]+)", line).group(1)))
for label in ("before", "after"):
    v = runs.get(label, [])
    print(f"{label}: median of {len(v)} run medians {statistics.median(v):.1f} ms (range {min(v):.1f}-{max(v):.1f})")
b, a = statistics.median(runs["before"]), statistics.median(runs["after"])
print(f"speed-up {b / a:.2f}x")
PY
