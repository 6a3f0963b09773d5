#!/usr/bin/env python3
"""Goldens for precritic's native trainer, computed by the reference implementations themselves
(transformers, peft, verl from PyPI) on the tiny fixture model. `scripts/golden_native.sh` makes
the inputs (a LoRA adapter precritic trained, and precritic's merge of it) and calls this.

    python3 -m venv /tmp/hf && /tmp/hf/bin/pip install torch transformers==4.51.3 peft==0.15.2 accelerate safetensors "numpy<2" pillow tensordict
    /tmp/hf/bin/pip install --no-deps verl==0.9.1
    /tmp/hf/bin/python scripts/golden_native.py FIXTURE ADAPTER MERGED OUT

Writes OUT/native_parity.safetensors and OUT/native_parity.json:
- PEFT: `PeftModel.from_pretrained(base, ADAPTER)`; the adapter's tensor names against the ones
  PEFT's own `get_peft_model_state_dict` expects (missing / unexpected), the largest |lora_B|
  (a trained adapter has non-zero B), and the prefill logits of the fixture's two reference
  prompts through PEFT (`peft.case{k}.logits`) and through transformers loading precritic's
  merged checkpoint (`merged.case{k}.logits`);
- SFT: one padded batch of both prompts, the last LABELLED tokens of each trained (labels -100
  elsewhere and on padding), through PEFT in train mode: transformers' loss and every LoRA
  gradient (`grad.<PEFT name>`);
- verl (`verl.trainer.ppo.core_algos`): `compute_grpo_outcome_advantage`, `compute_policy_loss`
  (clip 0.2 / 0.3, dual 3.0, token-mean, passed explicitly) and `kl_penalty(..., "low_var_kl")` on
  fixed tensors (`verl.*`), with their inputs.
"""
import json
import sys

import numpy as np
import torch
from peft import PeftModel
from peft.utils import get_peft_model_state_dict
from safetensors.torch import load_file, save_file
from transformers import Qwen2_5_VLForConditionalGeneration

LABELLED = 12


def main():
    fixture, adapter, merged, out = sys.argv[1:5]
    torch.manual_seed(0)
    ref = load_file(f"{fixture}/reference.safetensors")
    cases = []
    for k in range(2):
        cases.append(
            {
                "ids": ref[f"case{k}.input_ids"].long(),
                "pv": ref[f"case{k}.pixel_values"].float(),
                "grid": ref[f"case{k}.image_grid_thw"].long().reshape(1, 3),
            }
        )
    tensors = {}
    meta = {"labelled": LABELLED}

    base = Qwen2_5_VLForConditionalGeneration.from_pretrained(fixture, torch_dtype=torch.float32, attn_implementation="eager").eval()
    model = PeftModel.from_pretrained(base, adapter).eval()
    file_keys = set(load_file(f"{adapter}/adapter_model.safetensors").keys())
    model_keys = set(get_peft_model_state_dict(model).keys())
    meta["missing_keys"] = sorted(model_keys - file_keys)
    meta["unexpected_keys"] = sorted(file_keys - model_keys)
    meta["adapter_tensors"] = len(file_keys)
    meta["max_abs_lora_b"] = max(float(t.abs().max()) for n, t in load_file(f"{adapter}/adapter_model.safetensors").items() if "lora_B" in n)
    hf_merged = Qwen2_5_VLForConditionalGeneration.from_pretrained(merged, torch_dtype=torch.float32, attn_implementation="eager").eval()
    with torch.no_grad():
        for k, c in enumerate(cases):
            kw = dict(input_ids=c["ids"][None], pixel_values=c["pv"], image_grid_thw=c["grid"])
            tensors[f"peft.case{k}.logits"] = model(**kw).logits[0].float().contiguous()
            tensors[f"merged.case{k}.logits"] = hf_merged(**kw).logits[0].float().contiguous()
    meta["peft_vs_merged_max_abs"] = max(float((tensors[f"peft.case{k}.logits"] - tensors[f"merged.case{k}.logits"]).abs().max()) for k in range(2))

    # SFT: a right-padded batch of both prompts, the last LABELLED tokens of each trained.
    base2 = Qwen2_5_VLForConditionalGeneration.from_pretrained(fixture, torch_dtype=torch.float32, attn_implementation="eager")
    train_model = PeftModel.from_pretrained(base2, adapter, is_trainable=True).train()
    pad = int(json.load(open(f"{fixture}/config.json"))["pad_token_id"])
    length = max(len(c["ids"]) for c in cases)
    ids = torch.full((2, length), pad, dtype=torch.long)
    mask = torch.zeros((2, length), dtype=torch.long)
    labels = torch.full((2, length), -100, dtype=torch.long)
    for k, c in enumerate(cases):
        n = len(c["ids"])
        ids[k, :n] = c["ids"]
        mask[k, :n] = 1
        labels[k, n - LABELLED : n] = c["ids"][n - LABELLED :]
    outputs = train_model(
        input_ids=ids,
        attention_mask=mask,
        pixel_values=torch.cat([c["pv"] for c in cases]),
        image_grid_thw=torch.cat([c["grid"] for c in cases]),
        labels=labels,
    )
    outputs.loss.backward()
    tensors["sft.loss"] = outputs.loss.detach().reshape(1).float()
    grads = 0
    for name, p in train_model.named_parameters():
        if p.requires_grad:
            saved = name.replace(".default.", ".")
            tensors[f"grad.{saved}"] = p.grad.detach().float().contiguous()
            grads += 1
    meta["lora_gradients"] = grads

    # verl's GRPO functions on fixed tensors.
    from verl.trainer.ppo import core_algos

    gen = torch.Generator().manual_seed(1)
    bs, t = 7, 6
    lengths = torch.tensor([6, 3, 5, 1, 6, 4, 2])
    response_mask = (torch.arange(t)[None, :] < lengths[:, None]).float()
    index = np.array(["a", "a", "a", "b", "b", "b", "c"], dtype=object)
    scores = torch.tensor([0.95, 0.05, 1.0, 0.9, 0.9, 0.9, 0.5])
    token_level_rewards = torch.zeros(bs, t)
    for i in range(bs):
        token_level_rewards[i, lengths[i] - 1] = scores[i]
    adv, _ = core_algos.compute_grpo_outcome_advantage(token_level_rewards, response_mask, index, epsilon=1e-6, norm_adv_by_std_in_grpo=True)
    old = -torch.rand(bs, t, generator=gen) * 3
    logp = old + (torch.rand(bs, t, generator=gen) - 0.5) * 1.2
    logp[0, 1] = old[0, 1] + 25.0  # past the ±20 clamp
    logp[1, 0] = old[1, 0] - 25.0
    ref_logp = logp + (torch.rand(bs, t, generator=gen) - 0.5) * 0.8
    ref_logp[2, 2] = logp[2, 2] + 30.0
    pg_loss, clipfrac, _, _ = core_algos.compute_policy_loss(
        old, logp, adv, response_mask, cliprange=0.2, cliprange_low=0.2, cliprange_high=0.3, clip_ratio_c=3.0, loss_agg_mode="token-mean"
    )
    kl = core_algos.kl_penalty(logp, ref_logp, "low_var_kl")
    kl_mean = core_algos.agg_loss(loss_mat=kl, loss_mask=response_mask, loss_agg_mode="token-mean")
    for name, x in [
        ("response_mask", response_mask),
        ("scores", scores),
        ("advantages", adv),
        ("old_log_prob", old),
        ("log_prob", logp),
        ("ref_log_prob", ref_logp),
        ("pg_loss", pg_loss.reshape(1)),
        ("pg_clipfrac", clipfrac.reshape(1)),
        ("kl", kl),
        ("kl_token_mean", kl_mean.reshape(1)),
    ]:
        tensors[f"verl.{name}"] = x.float().contiguous()
    meta["verl_index"] = list(index)

    import peft
    import transformers
    import verl

    meta["versions"] = {"torch": torch.__version__, "transformers": transformers.__version__, "peft": peft.__version__, "verl": verl.__version__}
    save_file(tensors, f"{out}/native_parity.safetensors")
    with open(f"{out}/native_parity.json", "w") as f:
        json.dump(meta, f, indent=1)
        f.write("\n")
    print(json.dumps(meta))


if __name__ == "__main__":
    main()
