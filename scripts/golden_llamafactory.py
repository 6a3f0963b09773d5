#!/usr/bin/env python3
"""LLaMA-Factory's own data pipeline on precritic's flywheel export, as goldens
(trainer/tests/golden/llamafactory_sft.json) for trainer/tests/llamafactory_parity.rs.

It makes a small simulator run and exports it with `precritic flywheel filter` in both agent
formats (ui-tars: multi-turn with screenshot history; qwen2.5-vl: one turn), then loads each
export through LLaMA-Factory's `get_dataset` (its dataset_info.json, ShareGPT converter, qwen2_vl
template, Qwen2-VL mm plugin, supervised processor with mask_history) with the tiny Qwen2.5-VL
tokenizer and image processor of critics/tests/data/qwen25vl_tiny, and writes for every sample:
the exported row, the sizes of its images, and LLaMA-Factory's input_ids and labels.

    python3 -m venv /tmp/hf && /tmp/hf/bin/pip install torch transformers==4.51.3 pillow
    /tmp/hf/bin/pip install --no-deps llamafactory==0.9.3
    /tmp/hf/bin/pip install "datasets<=3.6.0" "peft<=0.15.2" "trl<=0.9.6" "accelerate<=1.7.0" omegaconf av \
        librosa einops sentencepiece tiktoken "tyro<0.9.0" fire "pydantic<=2.10.6" pandas matplotlib scipy
    cargo build && /tmp/hf/bin/python scripts/golden_llamafactory.py target/debug/precritic \
        trainer/tests/golden/llamafactory_sft.json
"""
import json
import os
import subprocess
import sys
import tempfile

from PIL import Image

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURE = os.path.join(ROOT, "critics/tests/data/qwen25vl_tiny")
# The run the goldens come from; tests/flywheel.rs re-exports it and compares the rows.
RUN = ["run", "--tasks", "clock.timer,files.rename", "--seeds", "1", "--critics", "none", "--run-dir"]
# Image bounds written into the exported configs (the agents' own); LLaMA-Factory pre-resizes
# with them, then the fixture's processor (max 200704 pixels) resizes again.
BOUNDS = {"ui-tars": (100 * 28 * 28, 16384 * 28 * 28), "qwen2.5-vl": (4 * 28 * 28, 16384 * 28 * 28)}


def llamafactory_rows(export_dir, dataset, bounds, work):
    from transformers import Seq2SeqTrainingArguments
    from llamafactory.data import get_dataset, get_template_and_fix_tokenizer
    from llamafactory.hparams import DataArguments, ModelArguments
    from llamafactory.model import load_tokenizer

    model_args = ModelArguments(model_name_or_path=FIXTURE, image_min_pixels=bounds[0], image_max_pixels=bounds[1])
    data_args = DataArguments(template="qwen2_vl", dataset=dataset, dataset_dir=export_dir, cutoff_len=32768,
                              mask_history=True, overwrite_cache=True)
    training_args = Seq2SeqTrainingArguments(output_dir=os.path.join(work, "out"), do_train=True, report_to=[])
    tok = load_tokenizer(model_args)
    template = get_template_and_fix_tokenizer(tok["tokenizer"], data_args)
    ds = get_dataset(template, model_args, data_args, training_args, stage="sft", **tok)["train_dataset"]
    return [(list(r["input_ids"]), list(r["labels"])) for r in ds]


def main(precritic, out):
    import llamafactory
    cases = []
    with tempfile.TemporaryDirectory() as work:
        subprocess.run([precritic, "-q", *RUN, os.path.join(work, "r")], check=True)
        # The configs' bounds, and once LLaMA-Factory's pre-resize below the processor's bound
        # (so that step of its pipeline is exercised too).
        for fmt, bounds in [("ui-tars", BOUNDS["ui-tars"]), ("qwen2.5-vl", BOUNDS["qwen2.5-vl"]), ("qwen2.5-vl", (3136, 100000))]:
            export = os.path.join(work, fmt)
            if not os.path.isdir(export):
                subprocess.run([precritic, "-q", "flywheel", "filter", os.path.join(work, "r"), "--format", fmt, "--out", export], check=True)
            info = json.load(open(os.path.join(export, "dataset_info.json")))
            rows = [json.loads(l) for l in open(os.path.join(export, info["flywheel_recorded_steps"]["file_name"]))]
            got = llamafactory_rows(export, "flywheel_recorded_steps", bounds, work)
            assert len(got) == len(rows), f"{fmt}: LLaMA-Factory kept {len(got)} of {len(rows)} rows"
            for row, (ids, labels) in zip(rows, got):
                sizes = [list(Image.open(os.path.join(export, p)).size) for p in row["images"]]
                cases.append({"format": fmt, "row": row, "image_sizes": sizes, "image_bounds": list(bounds),
                              "input_ids": ids, "labels": labels})
    doc = {
        "llamafactory": llamafactory.__version__,
        "config_bounds": BOUNDS,
        "tokenizer": "critics/tests/data/qwen25vl_tiny",
        "processor_bounds": [3136, 200704],
        "run": RUN,
        "cases": cases,
    }
    with open(out, "w") as f:
        json.dump(doc, f, indent=None, separators=(",", ":"))
        f.write("\n")
    print(f"{len(cases)} cases, llamafactory {llamafactory.__version__}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
