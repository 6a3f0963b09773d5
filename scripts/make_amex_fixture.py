#!/usr/bin/env python3
"""An AMEX fixture in the release layout. No verbatim AMEX record could be had (the HF `sample/`
files are not in the stored pages); the schema is the one third-party consumers read, summarised in
shared/reference/datasets/amex/PROVENANCE.md:

    instruction_anno/<episode>.json   {"episode_id", "instruction", "steps": [{"step_id", "image_path",
                                       "action", "touch_coord", "lift_coord", "type_text",
                                       "device_dim", "package_name", ...}]}
    element_anno/<screenshot stem>.json {"image_path", "page_caption", "clickable_elements": [{"bbox",
                                       "functionality", "xml_desc"}], "scrollable_elements": [...]}
    screenshot/<image_path>

Coordinates are device pixels (`device_dim` 1080x2400); the screenshots are stored at 1/10 of
that, so the reader's scaling is exercised. Two episodes: every action AMEX uses (TAP, SWIPE,
TYPE, PRESS_BACK, PRESS_HOME, PRESS_ENTER, TASK_COMPLETE, TASK_IMPOSSIBLE). Standard library only.

    python3 scripts/make_amex_fixture.py trainer/tests/fixtures/amex
"""
import json
import os
import struct
import sys
import zlib

DEVICE = [1080, 2400]
W, H = 108, 240  # stored at 1/10 of the device


def png(path, shade):
    raw = b"".join(b"\x00" + bytes([shade, 255 - shade, shade // 2]) * W for _ in range(H))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", W, H, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def step(n, image, action, touch=(-1, -1), lift=(-1, -1), text=""):
    return {"step_id": n, "image_path": image, "action": action, "touch_coord": list(touch), "lift_coord": list(lift),
            "type_text": text, "device_dim": DEVICE, "package_name": "com.android.chrome",
            "interest_region": [[0, 0], [0, 0]], "need_human_check": False}


def main(out):
    for d in ("instruction_anno", "element_anno", "screenshot"):
        os.makedirs(os.path.join(out, d), exist_ok=True)
    # Episode 1: search in Chrome and finish.
    e1 = "2024_5_14_15_19_a33e893f15bb4ad69a903291f954bf64"
    shots1 = [f"{e1}_{i}.png" for i in range(6)]
    steps1 = [
        step(0, shots1[0], "TAP", (540, 1200), (540, 1200)),          # the search box, centre of its bbox
        step(1, shots1[1], "TYPE", text="weather in Paris"),
        step(2, shots1[2], "PRESS_ENTER"),
        step(3, shots1[3], "SWIPE", (540, 1800), (540, 600)),         # finger up: scroll the results
        step(4, shots1[4], "TAP", (300, 700), (300, 700)),            # the first result
        step(5, shots1[5], "TASK_COMPLETE"),
    ]
    elements = {
        shots1[0]: {"clickable_elements": [
            {"bbox": [100, 1100, 980, 1300], "functionality": "Search or type web address", "xml_desc": ["Search or type web address", "android.widget.EditText"]},
            {"bbox": [900, 100, 1060, 260], "functionality": "Open the tab switcher", "xml_desc": ["", "Switch or close tabs"]},
        ], "scrollable_elements": [{"bbox": [0, 300, 1080, 2300], "functionality": "The new tab page", "xml_desc": []}]},
        shots1[4]: {"clickable_elements": [
            {"bbox": [40, 620, 1040, 780], "functionality": "Open the result 'Paris weather'", "xml_desc": ["Paris weather - 10 day forecast"]},
            {"bbox": [40, 820, 1040, 980], "functionality": "Open the second result", "xml_desc": ["Weather Paris"]},
        ], "scrollable_elements": []},
    }
    # Episode 2: back, home, then the task is impossible.
    e2 = "2024_6_2_9_41_0b7e7f0e5a1c4a4fb53e1f2c9d1d2e3f"
    shots2 = [f"{e2}_{i}.png" for i in range(3)]
    steps2 = [step(0, shots2[0], "PRESS_BACK"), step(1, shots2[1], "PRESS_HOME"), step(2, shots2[2], "TASK_IMPOSSIBLE")]
    for i, s in enumerate(shots1 + shots2):
        png(os.path.join(out, "screenshot", s), 20 + 25 * i)
    for image, els in elements.items():
        stem = os.path.splitext(image)[0]
        doc = {"image_path": image, "page_caption": "A Chrome screen.", **els}
        with open(os.path.join(out, "element_anno", f"{stem}.json"), "w") as f:
            json.dump(doc, f, indent=1)
    for eid, instruction, steps in [(e1, "Search the weather in Paris in Chrome and open the first result", steps1),
                                    (e2, "Cancel my subscription in the Gmail app", steps2)]:
        with open(os.path.join(out, "instruction_anno", f"{eid}.json"), "w") as f:
            json.dump({"episode_id": eid, "instruction": instruction, "steps": steps}, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "trainer/tests/fixtures/amex")
