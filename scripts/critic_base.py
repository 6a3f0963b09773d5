#!/usr/bin/env python3
"""Build the random Qwen2.5-VL that `precritic train` starts from by default
(trainer/assets/critic_base/): shaped for a critic job on two CPU cores, not for parity tests.

Why not the tiny parity fixture (critics/tests/data/qwen25vl_tiny): its byte-level BPE was trained
on nine sentences (427 tokens), so one OS-Oracle critic sample — the paper's prompt with its
action-space block, the task, the history, the candidate, the critique — is ~3 600 tokens, and a
2-core machine trains one sample in ~0.9 s: the default run saw an eighth of its data. This base has
a byte-level BPE trained on the critic samples of a `precritic synth` corpus (the paper's prompts
as precritic renders them, the simulator's vocabulary, the template rationales), so the same sample
is a few hundred tokens; a decoder twice as wide; HF's own initialisation (std 0.02) rather than
the fixture's widened one; and the image bound in preprocessor_config.json at 64 image tokens.
The prompts, the data and the verdict line are untouched: only how text is cut into tokens differs.

    /tmp/hf/bin/python scripts/critic_base.py train/data trainer/assets/critic_base
    # train/data: what `precritic train loop` (or `train sft`) synthesizes before training.
    # The corpus is the training split of the default data: seeds 0-2 on the training side of
    # the template split, so nothing of the held-out templates' text shapes the vocabulary. The
    # same corpus gives the same files (byte for byte: seeded init, deterministic BPE trainer).
"""
import json
import os
import sys

import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration, Qwen2VLImageProcessor

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from qwen25vl_fixture import SPECIAL, special_token_ids  # noqa: E402

VOCAB = 4096
MAX_PIXELS = 64 * 28 * 28


def corpus(synth_dir):
    path = os.path.join(synth_dir, "llamafactory_train.jsonl")
    with open(path) as f:
        for line in f:
            row = json.loads(line)
            if row.get("system"):
                yield row["system"]
            for turn in row["conversations"]:
                yield turn["value"].replace("<image>", "")


def build_tokenizer(synth_dir):
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=True)
    tok.decoder = decoders.ByteLevel()
    tok.post_processor = processors.ByteLevel(trim_offsets=False)
    trainer = trainers.BpeTrainer(vocab_size=VOCAB, special_tokens=[], initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator(corpus(synth_dir), trainer)
    tok.add_special_tokens(SPECIAL)
    return tok


def main(synth_dir, out):
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    tok = build_tokenizer(synth_dir)
    tok.save(os.path.join(out, "tokenizer.json"))
    for verdict in (" Yes", " No"):
        assert len(tok.encode(verdict).ids) == 1, verdict
    config = Qwen2_5_VLConfig(
        vocab_size=tok.get_vocab_size(),
        hidden_size=128,
        intermediate_size=384,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=2,
        hidden_act="silu",
        max_position_embeddings=8192,
        rms_norm_eps=1e-6,
        rope_theta=1000000.0,
        rope_scaling={"type": "mrope", "mrope_section": [4, 6, 6]},
        tie_word_embeddings=False,
        **special_token_ids(tok),
        vision_config={
            "depth": 2,
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_heads": 2,
            "in_chans": 3,
            "out_hidden_size": 128,
            "patch_size": 14,
            "spatial_merge_size": 2,
            "spatial_patch_size": 14,
            "temporal_patch_size": 2,
            "window_size": 112,
            "fullatt_block_indexes": [1],
            "tokens_per_second": 2,
            "hidden_act": "silu",
        },
        torch_dtype="float32",
    )
    model = Qwen2_5_VLForConditionalGeneration(config)
    model.save_pretrained(out, safe_serialization=True)
    Qwen2VLImageProcessor(min_pixels=3136, max_pixels=MAX_PIXELS, patch_size=14, temporal_patch_size=2, merge_size=2).save_pretrained(out)
    lengths = sorted(len(tok.encode(t).ids) for t in corpus(synth_dir))
    print(f"{out}: vocabulary {tok.get_vocab_size()}, {sum(p.numel() for p in model.parameters())} parameters; "
          f"corpus turns {len(lengths)}, median {lengths[len(lengths) // 2]} tokens, longest {lengths[-1]}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
