#!/bin/sh
# Regenerate the native trainer's goldens (trainer/tests/data/lora_tiny/ and
# trainer/tests/golden/native_parity.*): precritic trains a LoRA adapter on the tiny fixture for a
# few steps (so lora_B is non-zero) and merges it; scripts/golden_native.py then runs PEFT,
# transformers and verl on them. Needs the Python of scripts/golden_native.py's docstring:
#   PY=/tmp/hf/bin/python scripts/golden_native.sh
set -eu
cd "$(dirname "$0")/.."
PY=${PY:-/tmp/hf/bin/python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cargo build -q
bin=target/debug/precritic
$bin -q synth --out "$tmp/data" --sim-seeds 1 >/dev/null
$bin -q train sft --model critics/tests/data/qwen25vl_tiny --data "$tmp/data" --out "$tmp/sft" \
    --max-steps 3 --max-samples 12 --lr 0.02 --max-pixels 50176 --eval-samples 2 --eval-max-new-tokens 4 --json >/dev/null
adapter=trainer/tests/data/lora_tiny
rm -rf "$adapter" && mkdir -p "$adapter"
cp "$tmp/sft/adapter_model.safetensors" "$tmp/sft/adapter_config.json" "$adapter/"
# The base, relative to the adapter directory (precritic resolves it there; PEFT is given it).
sed -i 's#"base_model_name_or_path": ".*"#"base_model_name_or_path": "../../../../critics/tests/data/qwen25vl_tiny"#' "$adapter/adapter_config.json"
$bin -q train merge --adapter "$adapter" --base critics/tests/data/qwen25vl_tiny --out "$tmp/merged" >/dev/null
mkdir -p trainer/tests/golden
"$PY" scripts/golden_native.py critics/tests/data/qwen25vl_tiny "$adapter" "$tmp/merged" trainer/tests/golden
