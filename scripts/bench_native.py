#!/usr/bin/env python3
"""HF transformers (+ peft) side of `cargo bench -p precritic-trainer --bench native_train`, on the
same checkpoint and the same inputs precritic used (an `inputs.safetensors` the bench writes:
`input_ids` [L], `pixel_values`, `image_grid_thw`, `labels_from` = first trained position).

    python3 scripts/bench_native.py build-realistic DIR   # random Qwen2.5-VL, 0.5B-class decoder
    python3 scripts/bench_native.py sft CKPT INPUTS STEPS # LoRA SFT step tokens/s (peft, AdamW)
    python3 scripts/bench_native.py infer CKPT INPUTS NEW # prefill tokens/s, decode tokens/s

The realistic shape is the one the issue names: decoder hidden 896, 24 layers, 14 query / 2
key-value heads, intermediate 4864, vocabulary 151 936 (Qwen2.5-0.5B's); vision tower of 8 blocks,
1280 wide, 16 heads, intermediate 3420, full attention at blocks 3 and 7. Weights are random
(seed 0), written at bench time and never committed. Threads: all cores; eager attention and
SDPA are both timed for the SFT step (the faster is reported); f32.
"""
import json
import os
import shutil
import sys
import time

import torch


def build_realistic(out):
    from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration

    tiny = os.path.join(os.path.dirname(__file__), "..", "critics", "tests", "data", "qwen25vl_tiny")
    tiny_cfg = json.load(open(os.path.join(tiny, "config.json")))
    torch.manual_seed(0)
    cfg = Qwen2_5_VLConfig(
        vocab_size=151936,
        hidden_size=896,
        intermediate_size=4864,
        num_hidden_layers=24,
        num_attention_heads=14,
        num_key_value_heads=2,
        hidden_act="silu",
        max_position_embeddings=32768,
        rms_norm_eps=1e-6,
        rope_theta=1000000.0,
        rope_scaling={"type": "mrope", "mrope_section": [8, 12, 12]},  # head_dim 64
        tie_word_embeddings=True,
        bos_token_id=tiny_cfg["bos_token_id"],
        eos_token_id=tiny_cfg["eos_token_id"],
        pad_token_id=tiny_cfg["pad_token_id"],
        vision_start_token_id=tiny_cfg["vision_start_token_id"],
        vision_end_token_id=tiny_cfg["vision_end_token_id"],
        vision_token_id=tiny_cfg["image_token_id"],
        image_token_id=tiny_cfg["image_token_id"],
        video_token_id=tiny_cfg["video_token_id"],
        vision_config={
            "depth": 8,
            "hidden_size": 1280,
            "intermediate_size": 3420,
            "num_heads": 16,
            "in_chans": 3,
            "out_hidden_size": 896,
            "patch_size": 14,
            "spatial_merge_size": 2,
            "spatial_patch_size": 14,
            "temporal_patch_size": 2,
            "window_size": 112,
            "fullatt_block_indexes": [3, 7],
            "tokens_per_second": 2,
        },
        torch_dtype="float32",
    )
    model = Qwen2_5_VLForConditionalGeneration(cfg).eval()
    model.save_pretrained(out, safe_serialization=True, max_shard_size="20GB")
    for f in ["tokenizer.json", "preprocessor_config.json", "generation_config.json"]:
        shutil.copy(os.path.join(tiny, f), os.path.join(out, f))
    print(json.dumps({"parameters": sum(p.numel() for p in model.parameters())}))


def load_inputs(path):
    from safetensors.torch import load_file

    t = load_file(path)
    ids = t["input_ids"].long()[None]
    return {
        "input_ids": ids,
        "attention_mask": torch.ones_like(ids),
        "pixel_values": t["pixel_values"].float(),
        "image_grid_thw": t["image_grid_thw"].long().reshape(1, 3),
    }, int(t["labels_from"].item())


def sft(ckpt, inputs_path, steps):
    from peft import LoraConfig, get_peft_model
    from transformers import Qwen2_5_VLForConditionalGeneration

    torch.set_num_threads(os.cpu_count() or 1)
    inputs, start = load_inputs(inputs_path)
    labels = inputs["input_ids"].clone()
    labels[:, :start] = -100
    best = {}
    for attn in ["eager", "sdpa"]:
        base = Qwen2_5_VLForConditionalGeneration.from_pretrained(ckpt, torch_dtype=torch.float32, attn_implementation=attn)
        model = get_peft_model(
            base,
            LoraConfig(r=8, lora_alpha=16, lora_dropout=0.0, target_modules=["q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"], exclude_modules=".*visual.*"),
        ).train()
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
        times = []
        for i in range(steps + 1):
            t0 = time.perf_counter()
            loss = model(**inputs, labels=labels).loss
            loss.backward()
            torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], 1.0)
            opt.step()
            opt.zero_grad()
            if i > 0:
                times.append(time.perf_counter() - t0)
        best[attn] = inputs["input_ids"].shape[1] * len(times) / sum(times)
        del model, base, opt
    print(json.dumps({"hf_sft_tokens_per_s": max(best.values()), "by_attention": best}))


def infer(ckpt, inputs_path, new):
    from transformers import Qwen2_5_VLForConditionalGeneration

    torch.set_num_threads(os.cpu_count() or 1)
    inputs, _ = load_inputs(inputs_path)
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(ckpt, torch_dtype=torch.float32, attn_implementation="sdpa").eval()
    L = inputs["input_ids"].shape[1]
    with torch.no_grad():
        model(**inputs)
        t0 = time.perf_counter()
        model(**inputs)
        prefill_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        model.generate(**inputs, max_new_tokens=new, min_new_tokens=new, do_sample=False)
        total = time.perf_counter() - t0
    print(json.dumps({"hf_prefill_tokens_per_s": L / prefill_s, "hf_decode_tokens_per_s": new / max(total - prefill_s, 1e-9)}))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "build-realistic":
        build_realistic(sys.argv[2])
    elif cmd == "sft":
        sft(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    elif cmd == "infer":
        infer(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    else:
        sys.exit(f"unknown command {cmd}")
