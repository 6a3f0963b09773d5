#!/usr/bin/env python3
"""An AndroidControl fixture in the release format, written with the format's own tooling: the
`tfrecord` package's TFRecordWriter (TFRecord framing + tf.train.Example), android_env's compiled
protos for the accessibility forests (`android_env.proto.a11y`), and gzip for the compression the
release uses (`tf.data.TFRecordDataset(..., compression_type='GZIP')` reads it). No verbatim record
of the release could be had (binary shards on GCS); the features are those of the official README,
summarised in shared/reference/datasets/android_control/PROVENANCE.md.

    python3 -m venv /tmp/acv && /tmp/acv/bin/pip install tfrecord protobuf numpy pillow
    /tmp/acv/bin/pip install --no-deps android-env          # only its generated *_pb2 modules are used
    /tmp/acv/bin/python scripts/make_android_control_fixture.py trainer/tests/fixtures/android_control

Writes `android_control-00000-of-00001` (three episodes: train, validation, test) and
`splits.json`. Screens are 1080x2400 devices stored at 1/10 scale (108x240), as the release's
`screenshot_widths/heights` state them; coordinates and a11y bounds are pixels of those screens.
"""
import gzip
import io
import json
import os
import sys
import tempfile

import tfrecord
from PIL import Image, ImageDraw
from android_env.proto.a11y import android_accessibility_forest_pb2 as forest_pb2

W, H = 108, 240


def screenshot(shade, boxes):
    img = Image.new("RGB", (W, H), (shade, shade, 255 - shade))
    d = ImageDraw.Draw(img)
    for (l, t, r, b) in boxes:
        d.rectangle([l, t, r - 1, b - 1], outline=(0, 0, 0), fill=(255, 255, 255))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def node(uid, rect, cls, text="", desc="", clickable=False, editable=False, visible=True, scrollable=False, actions=()):
    return dict(unique_id=uid, bounds_in_screen=dict(zip(("left", "top", "right", "bottom"), rect)), class_name=cls, text=text,
                content_description=desc, is_clickable=clickable, is_editable=editable, is_visible_to_user=visible,
                is_scrollable=scrollable, is_enabled=True, actions=[dict(id=a) for a in actions], package_name="com.example")


def forest(app_nodes, keyboard=False):
    f = forest_pb2.AndroidAccessibilityForest()
    w = f.windows.add(id=1, window_type=1, is_active=True, layer=1, title="app")
    w.bounds_in_screen.right, w.bounds_in_screen.bottom = W, H
    for n in app_nodes:
        w.tree.nodes.add(**{k: v for k, v in n.items() if k not in ("bounds_in_screen", "actions")})
        added = w.tree.nodes[-1]
        for k, v in n["bounds_in_screen"].items():
            setattr(added.bounds_in_screen, k, v)
        for a in n["actions"]:
            added.actions.add(id=a["id"])
    if keyboard:
        k = f.windows.add(id=2, window_type=2, layer=2, title="Gboard")
        k.tree.nodes.add(unique_id=100, class_name="android.widget.FrameLayout", is_visible_to_user=True, is_clickable=True, text="q")
        k.tree.nodes[-1].bounds_in_screen.left, k.tree.nodes[-1].bounds_in_screen.top = 0, 200
        k.tree.nodes[-1].bounds_in_screen.right, k.tree.nodes[-1].bounds_in_screen.bottom = 11, 215
    return f.SerializeToString()


SEARCH = (10, 20, 98, 34)
RESULT = (4, 60, 104, 80)
SETTINGS = (80, 210, 104, 234)
LIST = (0, 40, 108, 200)
home = [node(1, (0, 0, W, H), "android.widget.FrameLayout"),
        node(2, SEARCH, "android.widget.EditText", text="", desc="Search", clickable=True, editable=True),
        node(3, SETTINGS, "android.widget.ImageButton", desc="Settings", clickable=True),
        node(4, (10, 100, 98, 110), "android.widget.TextView", text="Just a label"),
        node(5, (10, 120, 98, 130), "android.widget.Button", text="Hidden", clickable=True, visible=False),
        node(6, LIST, "androidx.recyclerview.widget.RecyclerView", scrollable=True),
        node(7, RESULT, "android.view.ViewGroup", text="First result", actions=(16,))]


def episode(eid, goal, steps):
    """steps: (action dict, step instruction) per action; one more screen than actions."""
    shots = [screenshot(20 + 25 * i, [SEARCH, RESULT, SETTINGS]) for i in range(len(steps) + 1)]
    trees = [forest(home, keyboard=(i == 1)) for i in range(len(steps) + 1)]
    return {
        "episode_id": ([eid], "int"),
        "goal": ([goal.encode()], "byte"),
        "screenshots": (shots, "byte"),
        "accessibility_trees": (trees, "byte"),
        "screenshot_widths": ([W] * len(shots), "int"),
        "screenshot_heights": ([H] * len(shots), "int"),
        "actions": ([json.dumps(a).encode() for a, _ in steps], "byte"),
        "step_instructions": ([s.encode() for _, s in steps], "byte"),
    }


def main(out):
    os.makedirs(out, exist_ok=True)
    episodes = [
        episode(10001, "Search for pizza places and open the first one", [
            ({"action_type": "open_app", "app_name": "Maps"}, "Open the Maps app"),
            ({"action_type": "click", "x": 54, "y": 27}, "Tap the search box"),
            ({"action_type": "input_text", "text": "pizza"}, "Type pizza"),
            ({"action_type": "wait"}, "Wait for the results"),
            ({"action_type": "scroll", "direction": "down"}, "Scroll down the results"),
            ({"action_type": "long_press", "x": 54, "y": 70}, "Long press the first result"),
            ({"action_type": "navigate_back"}, "Go back"),
            ({"action_type": "click", "x": 54, "y": 70}, "Open the first result"),
        ]),
        episode(10002, "Open the settings and go home", [
            ({"action_type": "click", "x": 92, "y": 222}, "Open the settings"),
            ({"action_type": "navigate_home"}, "Go to the home screen"),
            ({"action_type": "type", "x": 54, "y": 27, "text": "cut here"}, "Type in the search box"),
            ({"action_type": "wait"}, "Wait"),
        ]),
        episode(10003, "A test-split episode the contamination guard leaves out", [
            ({"action_type": "click", "x": 92, "y": 222}, "Open the settings"),
        ]),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "raw.tfrecord")
        writer = tfrecord.TFRecordWriter(raw)
        for e in episodes:
            writer.write(e)
        writer.close()
        with open(raw, "rb") as f, gzip.GzipFile(os.path.join(out, "android_control-00000-of-00001"), "wb", mtime=0) as g:
            g.write(f.read())
    with open(os.path.join(out, "splits.json"), "w") as f:
        json.dump({"train": [10001], "validation": [10002], "test": [10003]}, f)
    # Read it back with the same tooling, as TensorFlow would: gzip stream, then TFRecord records.
    reader = tfrecord.tfrecord_loader(os.path.join(out, "android_control-00000-of-00001"), None,
                                      {"episode_id": "int", "goal": "byte"}, compression_type="gzip")
    ids = [int(r["episode_id"][0]) for r in reader]
    assert ids == [10001, 10002, 10003], ids


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "trainer/tests/fixtures/android_control")
