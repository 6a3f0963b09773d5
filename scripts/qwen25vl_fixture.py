#!/usr/bin/env python3
"""Build a tiny random Qwen2.5-VL with HF transformers and dump what precritic's candle port is
checked against (critics/tests/data/qwen25vl_tiny/).

    python3 -m venv /tmp/hf && /tmp/hf/bin/pip install torch transformers==4.51.3 pillow tokenizers safetensors numpy
    /tmp/hf/bin/python scripts/qwen25vl_fixture.py critics/tests/data/qwen25vl_tiny
    /tmp/hf/bin/python scripts/qwen25vl_fixture.py --time critics/tests/data/qwen25vl_tiny   # HF tokens/s
    /tmp/hf/bin/python scripts/qwen25vl_fixture.py --resize-only critics/tests/data/qwen25vl_tiny

What it writes (a few hundred kB):
- config.json, model.safetensors, tokenizer.json, preprocessor_config.json, generation_config.json:
  the model as `save_pretrained` writes it (weights `model.*` / `visual.*`), with a byte-level BPE
  tokenizer trained here in Qwen2's format (the chat special tokens and the vision tokens included);
- image_0.png (RGB, landscape) and image_1.png (RGBA, portrait, with transparency);
- reference.safetensors: for each case k, `case{k}.pixel_values` (f32), `case{k}.image_grid_thw`,
  `case{k}.input_ids`, `case{k}.position_ids` ([3, 1, L]), `case{k}.rope_delta`,
  `case{k}.logits` (f32, prefill, [L, V]);
- reference.json: per case the rendered prompt, the greedy continuation (token ids), and the scoring
  case: p(Yes) at the verdict after a given critique prefix, with the token ids of " Yes" / " No".
- resize_reference.json (also alone with --resize-only): the processor's resampling on synthetic
  images of every resize direction (both sides grow, both shrink, one grows while the other
  shrinks) and of real screen sizes at OS-Oracle's bounds, as the SHA-256 of the 8-bit image
  recovered from its pixel_values, with the Pillow version that produced it (Pillow 13 changed
  the order of the two passes).

The architecture exercises what the port must get right: window attention with partial windows
(grids that are not multiples of the window), full attention at the configured blocks, M-RoPE
sections, GQA, two images of different shapes.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch
from PIL import Image, ImageDraw
from safetensors.torch import save_file
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
from transformers import (
    Qwen2_5_VLConfig,
    Qwen2TokenizerFast,
    Qwen2_5_VLForConditionalGeneration,
    Qwen2_5_VLProcessor,
    Qwen2VLImageProcessor,
)

SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>", "<|video_pad|>"]

CHAT_TEMPLATE = (
    "{% set image_count = namespace(value=0) %}{% set video_count = namespace(value=0) %}{% for message in messages %}"
    "{% if loop.first and message['role'] != 'system' %}<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n{% endif %}"
    "<|im_start|>{{ message['role'] }}\n{% if message['content'] is string %}{{ message['content'] }}<|im_end|>\n"
    "{% else %}{% for content in message['content'] %}{% if content['type'] == 'image' or 'image' in content or 'image_url' in content %}"
    "{% set image_count.value = image_count.value + 1 %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif content['type'] == 'video' or 'video' in content %}{% set video_count.value = video_count.value + 1 %}"
    "<|vision_start|><|video_pad|><|vision_end|>{% elif 'text' in content %}{{ content['text'] }}{% endif %}{% endfor %}<|im_end|>\n"
    "{% endif %}{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

CORPUS = [
    "You are a helpful assistant.",
    "You are a GUI critic. Judge whether the proposed action helps complete the task.",
    "Verification: Does this action contribute to the completion of the task? (Yes/No) Yes",
    "Verification: Does this action contribute to the completion of the task? (Yes/No) No",
    "The user query: open the settings and turn on wifi. Task progress: Step 1: click.",
    "The click lands on the Save button, which is what the task needs. Yes No Yes No",
    '{"name": "computer_use", "arguments": {"action": "left_click", "coordinate": [960, 540]}}',
    '{"name": "mobile_use", "arguments": {"action": "swipe", "coordinate": [540, 1800], "coordinate2": [540, 600]}}',
    "The screen's resolution is 1932x1092. Current action: type hello. History: None.",
]


def build_tokenizer():
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True)
    tok.decoder = decoders.ByteLevel()
    tok.post_processor = processors.ByteLevel(trim_offsets=False)
    trainer = trainers.BpeTrainer(vocab_size=420, special_tokens=[], initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator(CORPUS * 20, trainer)
    tok.add_special_tokens(SPECIAL)
    return tok


def special_token_ids(tok):
    """The Qwen2.5-VL config's token ids, from a tokenizer with SPECIAL added."""
    ids = {t: tok.token_to_id(t) for t in SPECIAL}
    return {
        "bos_token_id": ids["<|endoftext|>"],
        "eos_token_id": ids["<|im_end|>"],
        "pad_token_id": ids["<|endoftext|>"],
        "vision_start_token_id": ids["<|vision_start|>"],
        "vision_end_token_id": ids["<|vision_end|>"],
        "vision_token_id": ids["<|image_pad|>"],
        "image_token_id": ids["<|image_pad|>"],
        "video_token_id": ids["<|video_pad|>"],
    }


def images(out):
    a = Image.new("RGB", (300, 220), (240, 240, 245))
    d = ImageDraw.Draw(a)
    for i in range(0, 300, 12):
        d.line([(i, 0), (300 - i, 220)], fill=(i % 255, 80, 200 - i % 200), width=3)
    d.rectangle([40, 30, 140, 90], fill=(30, 120, 220))
    d.ellipse([180, 120, 280, 200], fill=(220, 60, 40))
    b = Image.new("RGBA", (130, 390), (0, 0, 0, 0))
    d = ImageDraw.Draw(b)
    for y in range(0, 390, 6):
        d.line([(0, y), (130, y)], fill=(y % 256, 200, 90, (y * 2) % 256), width=2)
    d.rectangle([20, 40, 110, 120], fill=(10, 10, 10, 255))
    a.save(os.path.join(out, "image_0.png"))
    b.save(os.path.join(out, "image_1.png"))
    return [a, b]


def build(out):
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    tok = build_tokenizer()
    tok.save(os.path.join(out, "tokenizer.json"))
    vocab = tok.get_vocab_size()
    config = Qwen2_5_VLConfig(
        vocab_size=vocab,
        hidden_size=64,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=2,
        hidden_act="silu",
        max_position_embeddings=4096,
        rms_norm_eps=1e-6,
        rope_theta=1000000.0,
        rope_scaling={"type": "mrope", "mrope_section": [2, 3, 3]},
        tie_word_embeddings=False,
        **special_token_ids(tok),
        vision_config={
            "depth": 4,
            "hidden_size": 32,
            "intermediate_size": 48,
            "num_heads": 2,
            "in_chans": 3,
            "out_hidden_size": 64,
            "patch_size": 14,
            "spatial_merge_size": 2,
            "spatial_patch_size": 14,
            "temporal_patch_size": 2,
            "window_size": 112,
            "fullatt_block_indexes": [1, 3],
            "tokens_per_second": 2,
            "hidden_act": "silu",
        },
        torch_dtype="float32",
    )
    config._attn_implementation = "eager"
    model = Qwen2_5_VLForConditionalGeneration(config).eval()
    with torch.no_grad():
        # Random init is small; widen it so that the logits are not all alike.
        for name, p in model.named_parameters():
            if p.dim() >= 2:
                p.normal_(0.0, 0.08)
            elif "norm" in name or "ln_q" in name:
                p.uniform_(0.8, 1.2)
            else:
                p.normal_(0.0, 0.02)
    model.save_pretrained(out, safe_serialization=True)
    fast = Qwen2TokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>", unk_token=None, bos_token=None)
    fast.chat_template = CHAT_TEMPLATE
    image_processor = Qwen2VLImageProcessor(min_pixels=3136, max_pixels=200704, patch_size=14, temporal_patch_size=2, merge_size=2)
    processor = Qwen2_5_VLProcessor(image_processor=image_processor, tokenizer=fast, chat_template=CHAT_TEMPLATE)
    image_processor.save_pretrained(out)
    imgs = images(out)
    prompts = [
        "Is the click on the blue box right? Answer with a critique.",
        "Judge the swipe on this phone screen.",
    ]
    yes_id = tok.encode(" Yes").ids
    no_id = tok.encode(" No").ids
    assert len(yes_id) == 1 and len(no_id) == 1, (yes_id, no_id)
    tensors, cases = {}, []
    for k, (img, text) in enumerate(zip(imgs, prompts)):
        # OS-Oracle's evaluation loads images through qwen-vl-utils (0.0.14), whose `to_rgb`
        # pastes RGBA on white with the alpha as mask before the processor sees them (the
        # processor alone, in transformers 4.51, would drop the alpha).
        if img.mode == "RGBA":
            white = Image.new("RGB", img.size, (255, 255, 255))
            white.paste(img, mask=img.split()[3])
            img = white
        messages = [
            {"role": "system", "content": [{"type": "text", "text": "You are a helpful assistant."}]},
            {"role": "user", "content": [{"type": "image"}, {"type": "text", "text": text}]},
        ]
        rendered = processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
        inputs = processor(text=[rendered], images=[img], return_tensors="pt")
        with torch.no_grad():
            position_ids, rope_delta = model.model.get_rope_index(inputs["input_ids"], inputs["image_grid_thw"], None, inputs["attention_mask"]) if hasattr(model, "model") and hasattr(model.model, "get_rope_index") else model.get_rope_index(inputs["input_ids"], inputs["image_grid_thw"], None, inputs["attention_mask"])
            out_f = model(**inputs)
            gen = model.generate(**inputs, max_new_tokens=12, do_sample=False)
            # Scoring: the prompt, then a critique prefix ending at the verdict question.
            prefix = "The click lands on the Save button.\nVerification: Does this action contribute to the completion of the task? (Yes/No)"
            scored = processor(text=[rendered + prefix], images=[img], return_tensors="pt")
            last = model(**scored).logits[0, -1].float()
            probs = torch.softmax(last, dim=-1)
            p_yes = float(probs[yes_id[0]] / (probs[yes_id[0]] + probs[no_id[0]]))
        L = inputs["input_ids"].shape[1]
        tensors[f"case{k}.pixel_values"] = inputs["pixel_values"].float().contiguous()
        tensors[f"case{k}.image_grid_thw"] = inputs["image_grid_thw"].long().contiguous()
        tensors[f"case{k}.input_ids"] = inputs["input_ids"][0].long().contiguous()
        tensors[f"case{k}.position_ids"] = position_ids.long().contiguous()
        tensors[f"case{k}.rope_delta"] = rope_delta.long().reshape(-1).contiguous()
        tensors[f"case{k}.logits"] = out_f.logits[0].float().contiguous()
        tensors[f"case{k}.scored_input_ids"] = scored["input_ids"][0].long().contiguous()
        cases.append({
            "image": f"image_{k}.png",
            "prompt_text": text,
            "rendered": rendered,
            "prompt_tokens": L,
            "greedy": gen[0, L:].tolist(),
            "score_prefix": prefix,
            "p_yes": p_yes,
            "yes_id": yes_id[0],
            "no_id": no_id[0],
        })
    save_file(tensors, os.path.join(out, "reference.safetensors"))
    import transformers

    meta = {"transformers": transformers.__version__, "torch": torch.__version__, "min_pixels": 3136, "max_pixels": 200704, "cases": cases}
    with open(os.path.join(out, "reference.json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(f"wrote {out}: vocab {vocab}, cases {[c['prompt_tokens'] for c in cases]} tokens")
    resize_cases(out)


def synthetic(w, h, rgba):
    """The image both sides build from a formula (no file to ship): noisy, so every rounding
    difference shows. Mirrored in critics/tests/local_parity.rs."""
    y, x = np.mgrid[0:h, 0:w].astype(np.uint64)
    chans = []
    for c in range(3):
        c = np.uint64(c)
        v = (x * (np.uint64(7) + np.uint64(4) * c) + y * (np.uint64(13) + np.uint64(2) * c) + ((x * y) >> (np.uint64(2) + c))) ^ (x >> np.uint64(3)) ^ (y << np.uint64(1))
        chans.append((v & np.uint64(255)).astype(np.uint8))
    if rgba:
        chans.append(((x * np.uint64(3) + y * np.uint64(5)) & np.uint64(255)).astype(np.uint8))
    return Image.fromarray(np.stack(chans, axis=-1), "RGBA" if rgba else "RGB")


# (width, height, RGBA?, min_pixels, max_pixels): the fixture's bounds, then OS-Oracle's.
RESIZE_CASES = [
    (216, 480, False, 3136, 200704),  # width grows, height shrinks
    (77, 400, True, 3136, 200704),  # the same, with alpha
    (480, 216, False, 3136, 200704),  # width shrinks, height grows
    (600, 450, False, 3136, 200704),  # both shrink
    (300, 220, False, 3136, 200704),  # both grow
    (130, 390, True, 3136, 200704),  # both grow, alpha
    (1366, 768, False, 3136, 2007040),
    (1024, 768, False, 3136, 2007040),
    (720, 1600, False, 3136, 2007040),
    (768, 1366, False, 3136, 2007040),
    (1920, 1080, False, 3136, 2007040),
    (1080, 2400, True, 3136, 2007040),
    (2560, 1440, False, 3136, 2007040),
]


def resize_cases(out):
    import hashlib

    import PIL

    mean = np.array([0.48145466, 0.4578275, 0.40821073], dtype=np.float64)
    std = np.array([0.26862954, 0.26130258, 0.27577711], dtype=np.float64)
    cases = []
    for w, h, rgba, lo, hi in RESIZE_CASES:
        img = synthetic(w, h, rgba)
        if rgba:  # qwen-vl-utils' to_rgb, as in build()
            white = Image.new("RGB", img.size, (255, 255, 255))
            white.paste(img, mask=img.split()[3])
            img = white
        proc = Qwen2VLImageProcessor(min_pixels=lo, max_pixels=hi, patch_size=14, temporal_patch_size=2, merge_size=2)
        r = proc(images=[img], return_tensors="np")
        t, gh, gw = (int(v) for v in r["image_grid_thw"][0])
        m, p, T = 2, 14, 2
        pv = r["pixel_values"].astype(np.float64).reshape(t, gh // m, gw // m, m, m, 3, T, p, p)
        # Undo the flattening: (t, bh, bw, ih, iw, c, tt, py, px) -> (t, tt, c, bh, ih, py, bw, iw, px).
        x = pv.transpose(0, 6, 5, 1, 3, 7, 2, 4, 8).reshape(t * T, 3, gh * p, gw * p)[0]
        x = (x * std[:, None, None] + mean[:, None, None]) * 255.0
        rounded = np.rint(x)
        recovery_error = float(np.abs(x - rounded).max())
        assert recovery_error < 1e-3, recovery_error
        rgb = np.clip(rounded, 0, 255).astype(np.uint8).transpose(1, 2, 0)
        cases.append({
            "width": w, "height": h, "rgba": rgba, "min_pixels": lo, "max_pixels": hi,
            "resized": [gw * p, gh * p],
            "sha256": hashlib.sha256(rgb.tobytes()).hexdigest(),
            "recovery_error": recovery_error,
        })
        print(f"{w}x{h} -> {gw * p}x{gh * p}")
    import transformers

    meta = {"transformers": transformers.__version__, "pillow": PIL.__version__, "cases": cases}
    with open(os.path.join(out, "resize_reference.json"), "w") as f:
        json.dump(meta, f, indent=1)


def timing(out):
    """HF's prefill and decode speed on this machine for the fixture model (all cores, eager
    attention, f32), measured as the Rust bench measures precritic."""
    torch.set_num_threads(os.cpu_count() or 1)
    model = Qwen2_5_VLForConditionalGeneration.from_pretrained(out, torch_dtype=torch.float32, attn_implementation="eager").eval()
    processor = Qwen2_5_VLProcessor.from_pretrained(out) if os.path.exists(os.path.join(out, "processor_config.json")) else None
    ref = json.load(open(os.path.join(out, "reference.json")))
    from safetensors.torch import load_file

    t = load_file(os.path.join(out, "reference.safetensors"))
    inputs = {"input_ids": t["case0.input_ids"][None], "attention_mask": torch.ones_like(t["case0.input_ids"][None]), "pixel_values": t["case0.pixel_values"], "image_grid_thw": t["case0.image_grid_thw"]}
    L = inputs["input_ids"].shape[1]
    with torch.no_grad():
        model(**inputs)
        n = 20
        t0 = time.perf_counter()
        for _ in range(n):
            model(**inputs)
        prefill = n * L / (time.perf_counter() - t0)
        new = 64
        t0 = time.perf_counter()
        model.generate(**inputs, max_new_tokens=new, min_new_tokens=new, do_sample=False)
        total = time.perf_counter() - t0
        decode = new / max(total - L / prefill, 1e-9)
    print(json.dumps({"hf_prefill_tokens_per_s": prefill, "hf_decode_tokens_per_s": decode, "prompt_tokens": L}))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--time", action="store_true")
    ap.add_argument("--resize-only", action="store_true", help="only rewrite resize_reference.json")
    a = ap.parse_args()
    if a.time:
        timing(a.out)
    elif a.resize_only:
        resize_cases(a.out)
    else:
        build(a.out)
