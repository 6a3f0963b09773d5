#!/usr/bin/env bash
# The whole synthesis pipeline on a large simulator corpus: a run of the scripted agent over every
# task with SEEDS seeds (290 give about 100k executed steps), then `precritic synth` on it, printing
# rows/s and where the time went.
#
#     cargo build --release && scripts/bench_synth_pipeline.sh [SEEDS] [WORK_DIR]
set -euo pipefail
seeds="${1:-290}"
work="${2:-$(mktemp -d)}"
bin="$(dirname "$0")/../target/release/precritic"
start=$(date +%s.%N)
"$bin" -q run --critics none --seeds "$seeds" --run-dir "$work/run" --json > "$work/run.json"
ran=$(date +%s.%N)
"$bin" -q synth --from "run:$work/run" --out "$work/synth" --json > "$work/synth.json"
done_at=$(date +%s.%N)
python3 - "$work" "$start" "$ran" "$done_at" <<'PY'
import json, sys
work, start, ran, done = sys.argv[1], *map(float, sys.argv[2:])
report = json.load(open(f"{work}/synth.json"))
steps = sum(s["steps"] for s in report["stats"]["sources"].values())
samples = report["stats"]["samples"]
t = report["seconds"]
secs = done - ran
print(f"simulator run: {ran - start:.1f} s; synth: {steps} steps -> {samples} samples in {secs:.1f} s "
      f"= {samples / secs:.0f} rows/s, {steps / secs:.0f} steps/s")
print("where the time goes (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t.items()))
PY
