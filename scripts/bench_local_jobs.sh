#!/bin/sh
# `precritic run` with a `local:` critic at --jobs 8 against --jobs 1: the same tasks, seeds and
# critic, wall time of each and the speed-up. With --jobs 8 the concurrent judges' sequences are
# decoded together by the critic's batching thread; with --jobs 1 one at a time.
#   scripts/bench_local_jobs.sh [CRITIC_SPEC]      (PRECRITIC_BIN picks the binary; release by default)
set -eu
cd "$(dirname "$0")/.."
bin=${PRECRITIC_BIN:-target/release/precritic}
critic=${1:-"local:critics/tests/data/qwen25vl_tiny(max_new_tokens=48, max_pixels=50176)"}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for j in 1 8; do
    start=$(date +%s.%N)
    "$bin" -q run --tasks 'contacts.*,clock.*,settings.*' --seeds 2 --max-steps 4 --critics "$critic" --jobs "$j" --run-dir "$tmp/r$j" --no-cache >/dev/null
    end=$(date +%s.%N)
    secs=$(echo "$end - $start" | bc)
    calls=$(grep -c '"event":"attempt"' "$tmp/r$j/journal.jsonl" || true)
    echo "jobs $j: $secs s for $calls judged attempts"
    eval "t$j=$secs"
done
echo "speed-up of --jobs 8 over --jobs 1: $(echo "scale=2; $t1 / $t8" | bc)x"
