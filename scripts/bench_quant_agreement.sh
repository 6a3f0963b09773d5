#!/bin/sh
# The verdicts and p(Yes) of a quantized `local:` critic against the same critic in f32, row by row
# on the simulator bench (`bench/sim`): `bench run` with `quant=q8_0`, `quant=q4k` and without,
# greedy, the verdict forced by p(Yes) where the critique has none (`force_verdict=true`), then the
# share of rows whose verdict is unchanged and the largest and mean |Δ p(Yes)|.
#   scripts/bench_quant_agreement.sh [CHECKPOINT] [ROWS_PER_PLATFORM] [EXTRA_PARAMS]
# (PRECRITIC_BIN picks the binary; release by default. The tiny fixture and all 100 rows a
# platform by default.)
set -eu
cd "$(dirname "$0")/.."
bin=${PRECRITIC_BIN:-target/release/precritic}
ckpt=${1:-critics/tests/data/qwen25vl_tiny}
rows=${2:-100}
extra=${3:-"max_new_tokens=16, max_pixels=200704"}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$tmp/data"
for f in mobile desktop web; do head -n "$rows" "bench/sim/$f.jsonl" > "$tmp/data/$f.jsonl"; done
ln -s "$(pwd)/bench/sim/images" "$tmp/data/images"
for q in f32 q8_0 q4k; do
    case $q in f32) p="";; *) p=", quant=$q";; esac
    start=$(date +%s)
    "$bin" -q bench run --data "$tmp/data" --critics "local:$ckpt(force_verdict=true, $extra$p)" --out "$tmp/$q" --jobs 2 >/dev/null
    echo "$q: $(( $(date +%s) - start )) s"
done
python3 - "$tmp" <<'PY'
import glob, json, sys
tmp = sys.argv[1]
def rows(q):
    [path] = glob.glob(f"{tmp}/{q}/*/critic_merged.jsonl")
    out = {}
    for line in open(path):
        r = json.loads(line)
        out[(r["source"]["file"], r["source"]["line"])] = r
    return out
base = rows("f32")
for q in ["q8_0", "q4k"]:
    other = rows(q)
    keys = sorted(set(base) & set(other))
    same = sum(base[k]["verdict"] == other[k]["verdict"] for k in keys)
    text = sum(base[k]["critic_output"] == other[k]["critic_output"] for k in keys)
    dp = [abs(base[k]["p_yes"] - other[k]["p_yes"]) for k in keys if base[k].get("p_yes") is not None and other[k].get("p_yes") is not None]
    # Where the critique's text is unchanged, p(Yes) moved only by the quantized read itself.
    dp_same = [abs(base[k]["p_yes"] - other[k]["p_yes"]) for k in keys if base[k]["critic_output"] == other[k]["critic_output"] and base[k].get("p_yes") is not None]
    print(f"{q}: {len(keys)} rows, verdict unchanged on {same} ({100 * same / len(keys):.1f} %), critique text unchanged on {text}; "
          f"|dp(Yes)| max {max(dp):.4f}, mean {sum(dp) / len(dp):.4f} over {len(dp)} rows with p(Yes); "
          f"over the rows with the same critique: max {max(dp_same, default=0):.4f}")
PY
