#!/usr/bin/env python3
"""Write a small CUARewardBench checkout in its release layout for precritic's tests.

    python3 scripts/make_cua_reward_bench_fixture.py [OUT]   # default tests/fixtures/cua_reward_bench

The layout is the one CUARewardBench's README and dataset card describe (see
../shared/reference/critic-benchmarks.md): data/annotations/cuarewardbench-v0.4.json (a JSON array
of items with model_setting, task_type, task_id, instruction, result "1"/"0", step_num and the
step lists, any of which may be absent) and
data/trajectories/osworld_verified/<model_setting>/<task_type>/<task_id>/ with traj.jsonl (line N
is step N, OSWorld's fields, `action` a pyautogui string or an object with `command`) and
step_N.png (the screen after step N). The trajectories are made up — the release does not
redistribute its screenshots — and the screens are small flat images (256x160), not real
desktops. What they exercise: every step list, absent lists, redundant steps, an annotated first
step, object actions, and success and failure in several task types and model settings.
Standard library only (the PNGs are written with zlib).
"""

import json
import os
import struct
import sys
import zlib

ITEMS = [
    dict(model_setting="agent-a", task_type="chrome", task_id="0d8b7de3-0001", result="1",
         instruction="Open the bookmarks manager in Chrome.",
         actions=["pyautogui.click(120, 40)", "pyautogui.hotkey('ctrl', 'shift', 'o')", "DONE"],
         lists=dict(key_good_in_success=[2, 3], redundant_in_success=[1])),
    dict(model_setting="agent-a", task_type="libreoffice_calc", task_id="1a2b3c4d-0002", result="0",
         instruction="Sum column B into cell B10.",
         actions=["pyautogui.click(300, 200)", "pyautogui.click(300, 380)", "pyautogui.typewrite('=SUM(C1:C9)')", "FAIL"],
         lists=dict(key_bad_in_fail=[3], key_good_before_bad_in_fail=[1, 2])),
    dict(model_setting="agent-b", task_type="chrome", task_id="0d8b7de3-0001", result="1",
         instruction="Open the bookmarks manager in Chrome.",
         actions=[{"command": "pyautogui.click(500, 40)"}, {"command": "pyautogui.click(130, 42)"}, "DONE"],
         lists=dict(key_bad_in_success=[1], key_good_after_bad_in_success=[2])),
    dict(model_setting="agent-b", task_type="vs_code", task_id="5e6f7a8b-0004", result="0",
         instruction="Change the editor font size to 16 in VS Code settings.",
         actions=["pyautogui.click(40, 300)", "DONE"],
         lists=dict()),
    dict(model_setting="agent-b", task_type="libreoffice_calc", task_id="9c0d1e2f-0005", result="1",
         instruction="Type Total in cell A10.",
         actions=["pyautogui.typewrite('Total')", "DONE"],
         lists=dict(key_good_in_success=[])),
    dict(model_setting="agent-a", task_type="vs_code", task_id="5e6f7a8b-0004", result="0",
         instruction="Change the editor font size to 16 in VS Code settings (ambiguous).",
         actions=["pyautogui.scroll(-3)", "pyautogui.click(200, 220)", "WAIT"],
         lists=dict(key_bad_in_fail=[2])),
]


def png(width, height, rgb, bar):
    rows = []
    for y in range(height):
        row = bytearray([0])
        for x in range(width):
            row += bytes(bar[:3]) if 20 <= y < 36 and x < 20 + 40 * bar[3] else bytes(rgb)
        rows.append(bytes(row))
    raw = b"".join(rows)

    def chunk(kind, data):
        c = kind + data
        return struct.pack(">I", len(data)) + c + struct.pack(">I", zlib.crc32(c) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "cua_reward_bench")
    annotations = []
    for i, item in enumerate(ITEMS):
        record = {k: item[k] for k in ("model_setting", "task_type", "task_id", "instruction", "result")}
        record["step_num"] = len(item["actions"])
        record["comments"] = ""
        record.update(item["lists"])
        annotations.append(record)
        d = os.path.join(out, "data", "trajectories", "osworld_verified", item["model_setting"], item["task_type"], item["task_id"])
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "traj.jsonl"), "w") as f:
            for n, action in enumerate(item["actions"], 1):
                line = {"step_num": n, "action_timestamp": f"20250101@00{n:02d}00", "action": action, "reward": 0,
                        "done": n == len(item["actions"]), "info": {}, "screenshot_file": f"step_{n}.png"}
                f.write(json.dumps(line) + "\n")
        for n in range(1, len(item["actions"]) + 1):
            shade = (40 * i + 30 * n) % 200 + 30
            with open(os.path.join(d, f"step_{n}.png"), "wb") as f:
                f.write(png(256, 160, (shade, 240 - shade, 128), (250, 250, 250, n)))
        with open(os.path.join(d, "result.txt"), "w") as f:
            f.write(item["result"] + "\n")
    os.makedirs(os.path.join(out, "data", "annotations"), exist_ok=True)
    with open(os.path.join(out, "data", "annotations", "cuarewardbench-v0.4.json"), "w") as f:
        json.dump(annotations, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    main()
