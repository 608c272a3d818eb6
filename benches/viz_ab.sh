#!/bin/bash
# Two viz binaries alternated on the example episode: wall time of each process and the report's
# stage times. Usage: benches/viz_ab.sh BEFORE_BIN AFTER_BIN [ROUNDS (default 7)]
# (e.g. a copy of target/release/viz built at the base commit, and the current one). Prints one
# line per run: the label, the wall time in ms, the report's timing_ms. Not a test: it reports.
set -euo pipefail
before=$1; after=$2; rounds=${3:-7}
cd "$(dirname "$0")/.."
dir=$(mktemp -d); trap 'rm -rf "$dir"' EXIT
for _ in $(seq "$rounds"); do
  for label in before after; do
    bin=$before; [ "$label" = after ] && bin=$after
    start=$(date +%s%N)
    "$bin" recordings/2racks.mcap --save "$dir/$label.rrd" --report "$dir/$label.json" 2>/dev/null
    end=$(date +%s%N)
    python3 -c "import json,sys; t=json.load(open(sys.argv[1]))['timing_ms']; print(sys.argv[2], ($end-$start)//1000000, {k: round(v) for k, v in t.items() if k != 'sweep'})" "$dir/$label.json" "$label"
  done
done
