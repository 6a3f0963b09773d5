#!/usr/bin/env python3
"""Write AgentRewardBench trajectories in the release layout for precritic's tests.

    python3 scripts/make_agent_reward_bench_fixture.py ../shared/reference/datasets/agent-reward-bench/annotations.csv [OUT]
    # OUT defaults to tests/fixtures/agent_reward_bench

The trajectory files of the release (HF McGill-NLP/agent-reward-bench) are not in this project's
reference samples, only its annotations.csv. This writes made-up trajectories for real annotated
(benchmark, model_name, task_id) triples, so that judgments of them join the real annotations:
trajectories/cleaned/<benchmark>/<model_name>/<exp_name>/<task_id>.json with `goal`, `benchmark`,
`agent`, `valid`, `summary_info.cum_reward` and `steps[]` (`url`, `action`, `reasoning`,
`screenshot_path`, `axtree`, `axtree_pruned`; the last step, the final observation, has no
action), and screenshots/<benchmark>/<model_name>/<task_id>/screenshot_step_N.png (small flat
images, 320x200). Picked: the first three annotated trajectories of each benchmark in file order,
plus three WorkArena++ ones (`l2` in the id), each trajectory once. Every other trajectory ends
with send_msg_to_user (a claim of success); every third trajectory leaves its steps'
screenshot_path empty, so the screenshots/ layout is what finds its screens.
Standard library only.
"""

import csv
import json
import os
import struct
import sys
import zlib


def png(width, height, rgb):
    raw = b"".join(b"\x00" + bytes(rgb) * width for _ in range(height))

    def chunk(kind, data):
        c = kind + data
        return struct.pack(">I", len(data)) + c + struct.pack(">I", zlib.crc32(c) & 0xFFFFFFFF)

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def main():
    annotations = sys.argv[1]
    out = sys.argv[2] if len(sys.argv) > 2 else os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "agent_reward_bench")
    rows = list(csv.DictReader(open(annotations, newline="", encoding="utf-8")))
    picked, seen = [], set()
    for group in ("assistantbench", "webarena", "visualwebarena", "workarena", "workarena++"):
        n = 0
        for r in rows:
            key = (r["benchmark"], r["model_name"], r["task_id"])
            is_l2 = "l2" in r["task_id"]
            if key in seen or n == 3:
                continue
            if group == "workarena++":
                if r["benchmark"] != "workarena" or not is_l2:
                    continue
            elif r["benchmark"] != group or (group == "workarena" and is_l2):
                continue
            seen.add(key)
            picked.append(r)
            n += 1
    for j, r in enumerate(picked):
        bench, agent, task = r["benchmark"], r["model_name"], r["task_id"]
        exp = r["exp_name"] or f"{agent}_on_{bench}"
        claims = j % 2 == 0
        actions = [f"click('a{10 + j}')", "fill('b7', 'query')", 'send_msg_to_user("Done: the answer is 42.")' if claims else "scroll(0, 300)"]
        shots = os.path.join("screenshots", bench, agent, task)
        os.makedirs(os.path.join(out, shots), exist_ok=True)
        steps = []
        for n in range(len(actions) + 1):
            with open(os.path.join(out, shots, f"screenshot_step_{n}.png"), "wb") as f:
                f.write(png(320, 200, ((40 * j + 50 * n) % 220, 120, (30 * n) % 250)))
            steps.append({
                "url": f"http://localhost/{bench}/{n}",
                "action": actions[n] if n < len(actions) else None,
                "reasoning": f"Step {n} of a made-up trajectory.",
                "screenshot_path": "" if j % 3 == 2 else os.path.join(shots, f"screenshot_step_{n}.png"),
                "axtree": "",
                "axtree_pruned": "",
            })
        trajectory = {
            "goal": f"Made-up goal {j} for {task}.",
            "benchmark": bench,
            "agent": agent,
            "valid": True,
            "summary_info": {"cum_reward": 1.0 if j % 4 == 0 else 0.0, "n_steps": len(actions)},
            "steps": steps,
        }
        d = os.path.join(out, "trajectories", "cleaned", bench, agent, exp)
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, f"{task}.json"), "w") as f:
            json.dump(trajectory, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
