#!/usr/bin/env bash
# Run both peer codes at dp = 0.02 and 0.01, REPEAT times each (interleaved), and
# append the JSON lines to $OUT (default $PEERS_DIR/results.jsonl).  Take the
# best run per (code, dp): the machine may be shared, and contention only ever
# makes a run slower.
#   PEERS_DIR=/tmp/peers REPEAT=3 bash benchmarks/peers/run_all.sh
set -euo pipefail
PEERS_DIR="${PEERS_DIR:-/tmp/peers}"
OUT="${OUT:-$PEERS_DIR/results.jsonl}"
REPEAT="${REPEAT:-3}"
HERE="$(cd "$(dirname "$0")" && pwd)"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
for r in $(seq 1 "$REPEAT"); do
  "$PEERS_DIR/pysph-venv/bin/python" "$HERE/run_pysph.py" --dp 0.02 --steps 2000 2>/dev/null | tail -1 >> "$OUT"
  "$PEERS_DIR/pysph-venv/bin/python" "$HERE/run_pysph.py" --dp 0.01 --steps 1000 2>/dev/null | tail -1 >> "$OUT"
  "$PEERS_DIR/jaxsph-venv/bin/python" "$HERE/run_jaxsph.py" --dp 0.02 --steps 200 2>/dev/null | tail -1 >> "$OUT"
  "$PEERS_DIR/jaxsph-venv/bin/python" "$HERE/run_jaxsph.py" --dp 0.01 --steps 60 2>/dev/null | tail -1 >> "$OUT"
done
"$PEERS_DIR/pysph-venv/bin/python" - "$OUT" <<'PY'
import json, sys
best = {}
for line in open(sys.argv[1]):
    line = line.strip()
    if not line.startswith("{"):
        continue
    d = json.loads(line)
    k = (d["code"], d["dp"])
    if k not in best or d["particle_steps_per_s"] > best[k]["particle_steps_per_s"]:
        best[k] = d
print("%-8s %5s %8s %7s %6s %8s %14s %6s" % ("code", "dp", "N", "N_fluid", "steps", "wall_s", "part-steps/s", "other_cpu_s"))
for (c, dp), d in sorted(best.items()):
    print("%-8s %5g %8d %7d %6d %8.2f %14.0f %6.2f" % (c, dp, d["n_particles"], d["n_fluid"], d["steps"], d["wall_s"], d["particle_steps_per_s"], d.get("other_cpu_s", float("nan"))))
PY
