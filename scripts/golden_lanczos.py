#!/usr/bin/env python3
"""Goldens for precritic's screenshot preparation: what Pillow's LANCZOS resize (OS-Oracle's API
path, `inferencer.OaiInferencer`) makes of the same screens.

    python3 -m venv /tmp/pil && /tmp/pil/bin/pip install pillow numpy
    /tmp/pil/bin/python scripts/golden_lanczos.py harness/tests/data/lanczos

For each case it smart-resizes (factor 28, 4*28*28 to 2560*28*28 pixels, Python's round) as
OS-Oracle's critic path does, resizes with `Image.resize(size, Image.LANCZOS)` and writes the
result as `<name>.png`, with `cases.json` listing the source, the target size and the Pillow
version. Sources: three of the shipped simulator screenshots (one per platform, read from
bench/sim/images) and a synthetic noise image built from a formula that
harness/tests/image_parity.rs builds too (noise shows every filter difference; screens are what
precritic sends). `harness/tests/image_parity.rs` measures precritic's difference to these.
"""
import io
import json
import math
import os
import sys

import numpy as np
from PIL import Image

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCREENS = [
    ("mobile", "bench/sim/images/clock/0a9a65c0a3a35a54.png"),
    ("desktop", "bench/sim/images/mail/4689772a30aad122.png"),
    ("web", "bench/sim/images/shop/82d00e6109e7090d.png"),
]
FACTOR, MIN_PIXELS, MAX_PIXELS = 28, 4 * 28 * 28, 2560 * 28 * 28


def smart_resize(h, w):
    h_bar = max(FACTOR, round(h / FACTOR) * FACTOR)
    w_bar = max(FACTOR, round(w / FACTOR) * FACTOR)
    if h_bar * w_bar > MAX_PIXELS:
        beta = math.sqrt((h * w) / MAX_PIXELS)
        h_bar = math.floor(h / beta / FACTOR) * FACTOR
        w_bar = math.floor(w / beta / FACTOR) * FACTOR
    elif h_bar * w_bar < MIN_PIXELS:
        beta = math.sqrt(MIN_PIXELS / (h * w))
        h_bar = math.ceil(h * beta / FACTOR) * FACTOR
        w_bar = math.ceil(w * beta / FACTOR) * FACTOR
    return h_bar, w_bar


def noise(w, h):
    """Mirrored in harness/tests/image_parity.rs (`noise`)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.uint64)
    chans = []
    for c in range(3):
        c = np.uint64(c)
        v = (x * (np.uint64(7) + np.uint64(4) * c) + y * (np.uint64(13) + np.uint64(2) * c) + ((x * y) >> (np.uint64(2) + c))) ^ (x >> np.uint64(3)) ^ (y << np.uint64(1))
        chans.append((v & np.uint64(255)).astype(np.uint8))
    return Image.fromarray(np.stack(chans, axis=-1), "RGB")


def main(out):
    import PIL

    os.makedirs(out, exist_ok=True)
    sources = [(name, Image.open(os.path.join(ROOT, path)).convert("RGB"), path) for name, path in SCREENS]
    sources.append(("noise", noise(360, 250), "noise(360, 250)"))
    cases = []
    for name, img, source in sources:
        h, w = smart_resize(img.height, img.width)
        resized = img.resize((w, h), Image.LANCZOS)
        resized.save(os.path.join(out, f"{name}.png"), optimize=True)
        # What Pillow's own JPEG at quality 95 loses, and weighs: the encoder's yardstick.
        buf = io.BytesIO()
        resized.save(buf, "JPEG", quality=95)
        back = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"), dtype=np.int16)
        loss = float(np.abs(back - np.asarray(resized, dtype=np.int16)).mean())
        cases.append({"name": name, "source": source, "width": img.width, "height": img.height, "resized": [w, h],
                      "pillow_jpeg95_mean_loss": loss, "pillow_jpeg95_bytes": len(buf.getvalue())})
        print(f"{name}: {img.width}x{img.height} -> {w}x{h}")
    with open(os.path.join(out, "cases.json"), "w") as f:
        json.dump({"pillow": PIL.__version__, "filter": "LANCZOS", "cases": cases}, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "harness/tests/data/lanczos"))
