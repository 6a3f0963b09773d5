#!/usr/bin/env python3
"""A GUI-Odyssey fixture in the release layout (no verbatim annotation file exists to copy; the
schema is `introduction.md` and `data/format_converter.py` of OpenGVLab/GUI-Odyssey, summarised in
shared/reference/datasets/gui_odyssey/PROVENANCE.md):

    data/annotations/<episode_id>.json     one JSON object per episode
    data/screenshots/<episode_id>_<n>.png  flat
    data/splits/random_split.json          {"train": [...file names], "test": [...]}

Two episodes (one train, one test) with every action the data uses: CLICK at a point, CLICK as
KEY_HOME / KEY_BACK, LONG_PRESS, SCROLL, TEXT, COMPLETE and INCOMPLETE; coordinates in 0-1000.
Standard library only (json, zlib for the PNGs).

    python3 scripts/make_gui_odyssey_fixture.py trainer/tests/fixtures/gui_odyssey
"""
import json
import os
import struct
import sys
import zlib

W, H = 108, 240  # a phone screen at 1/10 scale


def png(path, w, h, shade):
    raw = b"".join(b"\x00" + bytes([shade, shade, 255 - shade]) * w for _ in range(h))
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    body = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(body)


def step(episode, n, action, info, low, bbox=None, ps=""):
    return {"step": n, "screenshot": f"{episode}_{n}.png", "action": action, "info": info, "ps": ps,
            "description": "", "intention": "", "context": "", "low_level_instruction": low, "sam2_bbox": bbox or []}


def episode(eid, instruction, steps):
    return {"episode_id": eid,
            "device_info": {"product": "husky", "release_version": "14", "sdk_version": "34", "h": H * 10, "w": W * 10, "device_name": "Pixel 8 Pro"},
            "task_info": {"category": "Multi_Apps", "app": ["Clock", "Chrome"], "meta_task": instruction, "task": instruction, "instruction": instruction},
            "step_length": len(steps), "steps": steps}


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "trainer/tests/fixtures/gui_odyssey"
    for d in ("annotations", "screenshots", "splits"):
        os.makedirs(os.path.join(root, d), exist_ok=True)
    train = episode("1000001", "Set an alarm for 7:00 and search the weather in Chrome.", [
        step("1000001", 0, "CLICK", "KEY_HOME", "Go to the home screen."),
        step("1000001", 1, "CLICK", [[250, 500], [250, 500]], "Open Clock.", [200, 450, 300, 550], "[(250, 500)]"),
        step("1000001", 2, "LONG_PRESS", [[500, 300], [500, 300]], "Hold the alarm.", [400, 250, 600, 350]),
        step("1000001", 3, "SCROLL", [[500, 800], [500, 200]], "Scroll down the list."),
        step("1000001", 4, "TEXT", "weather", "Type weather."),
        step("1000001", 5, "CLICK", "KEY_BACK", "Go back."),
        step("1000001", 6, "COMPLETE", "", "Done."),
    ])
    test = episode("1000002", "Share a photo with Alice.", [
        step("1000002", 0, "CLICK", [[900, 100], [900, 100]], "Open Photos.", [850, 50, 950, 150]),
        step("1000002", 1, "INCOMPLETE", "", "Cannot find Alice.", ps="no contact named Alice"),
    ])
    for ep in (train, test):
        with open(os.path.join(root, "annotations", ep["episode_id"] + ".json"), "w") as f:
            json.dump(ep, f, indent=1)
        for s in ep["steps"]:
            png(os.path.join(root, "screenshots", s["screenshot"]), W, H, 40 * s["step"] % 256)
    with open(os.path.join(root, "splits", "random_split.json"), "w") as f:
        json.dump({"train": ["1000001.json"], "test": ["1000002.json"]}, f, indent=1)
    print(f"wrote {root}")


if __name__ == "__main__":
    main()
