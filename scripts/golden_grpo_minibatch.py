#!/usr/bin/env python3
"""verl's mini-batch policy update on a toy policy, as goldens
(trainer/tests/golden/grpo_minibatch.json) that trainer/tests/grpo_minibatch.rs replays through
precritic's `trainer::native::grpo::update_policy`, so CI needs no verl.

The policy: response token t of response i has logits X[i, t] @ W (X fixed features, W the
trainable matrix), so torch and candle compute the same log-probabilities. One rollout of two
prompts x four responses; verl's `compute_grpo_outcome_advantage` gives the advantages, old
log-probabilities come from W before any update (no gradient), the reference from a fixed W_ref.
Then the update as verl 0.9.1's trainer drives it (ray_trainer `_update_actor`:
ppo_mini_batch_size x n responses a mini-batch, `make_iterator` in order with shuffle false for
ppo_epochs): per micro-batch verl's `compute_policy_loss_vanilla` (dual clip) and `agg_loss` of
`kl_penalty(low_var_kl)`, both token-mean over the mini-batch's tokens (`batch_num_tokens`, as
`ppo_loss` sets it), summed with kl_loss_coef, backward; then `clip_grad_norm_` and one
`torch.optim.AdamW` step per mini-batch. The learning rate is large so the second mini-batch's
ratios leave the clip range: clipping and the dual clip both happen.

    /tmp/hf/bin/pip install --no-deps verl==0.9.1 && /tmp/hf/bin/pip install ray tensordict codetiming hydra-core orjson
    /tmp/hf/bin/python scripts/golden_grpo_minibatch.py trainer/tests/golden/grpo_minibatch.json
"""
import json
import sys

import numpy as np
import torch


class Cfg(dict):
    """The ActorConfig fields compute_policy_loss_vanilla reads, with attribute access."""

    __getattr__ = dict.__getitem__


def main(out):
    import verl
    from verl.trainer.ppo import core_algos

    gen = torch.Generator().manual_seed(7)
    rows, horizon, dim, vocab = 8, 6, 4, 5
    group_size, mini_batches, micro_batch, ppo_epochs = 4, 2, 2, 2
    clip_low, clip_high, clip_dual = 0.2, 0.3, 3.0
    kl_coef, lr, max_grad_norm = 0.5, 0.4, 1.0
    lengths = torch.tensor([5, 3, 6, 1, 4, 2, 6, 3])
    mask = (torch.arange(horizon)[None, :] < lengths[:, None]).float()
    features = torch.randn(rows, horizon, dim, generator=gen)
    tokens = torch.randint(0, vocab, (rows, horizon), generator=gen)
    w0 = torch.randn(dim, vocab, generator=gen) * 0.5
    w_ref = w0 + torch.randn(dim, vocab, generator=gen) * 0.3
    scores = torch.tensor([1.0, 0.0, 0.5, 1.0, 0.0, 0.05, 1.0, 0.2])
    index = np.array(["a"] * group_size + ["b"] * group_size, dtype=object)
    token_rewards = torch.zeros(rows, horizon)
    for i in range(rows):
        token_rewards[i, lengths[i] - 1] = scores[i]
    advantages, _ = core_algos.compute_grpo_outcome_advantage(token_rewards, mask, index, epsilon=1e-6, norm_adv_by_std_in_grpo=True)

    def log_probs(w, idx):
        logits = features[idx] @ w
        return torch.log_softmax(logits, dim=-1).gather(-1, tokens[idx].unsqueeze(-1)).squeeze(-1)

    all_rows = torch.arange(rows)
    with torch.no_grad():
        old = log_probs(w0, all_rows)
        ref = log_probs(w_ref, all_rows)

    w = torch.nn.Parameter(w0.clone())
    opt = torch.optim.AdamW([w], lr=lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)
    size = rows // mini_batches
    updates = []
    for epoch in range(ppo_epochs):
        for mini in range(mini_batches):
            members = list(range(mini * size, (mini + 1) * size))
            batch_tokens = int(mask[members].sum())
            config = Cfg(clip_ratio=clip_low, clip_ratio_low=clip_low, clip_ratio_high=clip_high, clip_ratio_c=clip_dual,
                         global_batch_info={"dp_size": 1, "batch_num_tokens": batch_tokens, "global_batch_size": None, "loss_scale_factor": None})
            opt.zero_grad()
            micro = []
            for k in range(0, size, micro_batch):
                idx = torch.tensor(members[k:k + micro_batch])
                logp = log_probs(w, idx)
                pg_loss, metrics = core_algos.compute_policy_loss_vanilla(
                    old[idx], logp, advantages[idx], mask[idx], loss_agg_mode="token-mean", config=config)
                kld = core_algos.kl_penalty(logprob=logp, ref_logprob=ref[idx], kl_penalty="low_var_kl")
                kl_loss = core_algos.agg_loss(loss_mat=kld, loss_mask=mask[idx], loss_agg_mode="token-mean", **config.global_batch_info)
                (pg_loss + kl_loss * kl_coef).backward()
                micro.append({"rows": idx.tolist(), "pg_loss": pg_loss.item(), "kl": kl_loss.item(),
                              "clip_fraction": metrics["actor/pg_clipfrac"], "ppo_kl": metrics["actor/ppo_kl"],
                              "clip_fraction_lower": metrics["actor/pg_clipfrac_lower"]})
            grad_norm = torch.nn.utils.clip_grad_norm_([w], max_grad_norm).item()
            opt.step()
            updates.append({"epoch": epoch, "grad_norm": grad_norm, "micro": micro, "w": w.detach().flatten().tolist()})

    golden = {
        "what": "verl 0.9.1's GRPO policy update over two mini-batches of one rollout, two epochs, on a toy linear-softmax policy (scripts/golden_grpo_minibatch.py)",
        "versions": {"verl": verl.__version__, "torch": torch.__version__},
        "shape": {"rows": rows, "horizon": horizon, "dim": dim, "vocab": vocab},
        "settings": {"group_size": group_size, "mini_batches": mini_batches, "micro_batch": micro_batch, "ppo_epochs": ppo_epochs,
                     "clip_low": clip_low, "clip_high": clip_high, "clip_dual": clip_dual, "kl_coef": kl_coef, "lr": lr,
                     "max_grad_norm": max_grad_norm, "kl_estimator": "low_var_kl"},
        "lengths": lengths.tolist(),
        "features": features.flatten().tolist(),
        "tokens": tokens.flatten().tolist(),
        "w0": w0.flatten().tolist(),
        "w_ref": w_ref.flatten().tolist(),
        "scores": scores.tolist(),
        "advantages": [advantages[i, 0].item() for i in range(rows)],
        "old_log_prob": [old[i, : lengths[i]].tolist() for i in range(rows)],
        "ref_log_prob": [ref[i, : lengths[i]].tolist() for i in range(rows)],
        "updates": updates,
    }
    with open(out, "w") as f:
        json.dump(golden, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main(sys.argv[1])
