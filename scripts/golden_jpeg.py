#!/usr/bin/env python3
"""Goldens for precritic's JPEG encoder: the bytes Pillow writes for `img.save(buf, "JPEG",
quality=Q)` — OS-Oracle's API path (`inferencer.OaiInferencer`) sends every screenshot so, at 95.

    python3 -m venv /tmp/pil && /tmp/pil/bin/pip install pillow numpy
    /tmp/pil/bin/python scripts/golden_jpeg.py harness/tests/data/jpeg [--dump DIR]

Inputs: the Lanczos goldens of `scripts/golden_lanczos.py` (`harness/tests/data/lanczos/*.png`,
the very pixels Pillow encodes on that path), one of them at other qualities, and crops of the
noise image of `harness/tests/data/image_parity.rs` at sizes that exercise every edge case of
4:2:0 (odd sides, sides that leave a partial MCU, one-pixel images). For each case `cases.json`
records the source, quality, length and SHA-256 of Pillow's output (the JPEGs themselves are not
committed; `--dump DIR` writes them, for comparing byte by byte).
"""
import hashlib
import io
import json
import os
import sys

import numpy as np
from PIL import Image, features

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
from golden_lanczos import noise  # noqa: E402  (the formula image, mirrored in Rust)

SCREENS = ["mobile", "desktop", "web", "noise"]
QUALITIES = [1, 10, 50, 75, 90, 100]
SIZES = [(1, 1), (2, 2), (7, 5), (8, 8), (16, 16), (17, 9), (24, 40), (40, 18), (33, 47), (100, 7), (1, 33)]


def main(out, dump):
    import PIL

    os.makedirs(out, exist_ok=True)
    cases = []

    def case(name, source, img, quality):
        buf = io.BytesIO()
        img.save(buf, "JPEG", quality=quality)
        data = buf.getvalue()
        cases.append({"name": name, "source": source, "width": img.width, "height": img.height, "quality": quality,
                      "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()})
        if dump:
            os.makedirs(dump, exist_ok=True)
            with open(os.path.join(dump, f"{name}.jpg"), "wb") as f:
                f.write(data)

    for screen in SCREENS:
        path = f"harness/tests/data/lanczos/{screen}.png"
        img = Image.open(os.path.join(ROOT, path)).convert("RGB")
        case(f"{screen}-q95", path, img, 95)
        if screen == "desktop":
            for q in QUALITIES:
                case(f"{screen}-q{q}", path, img, q)
    for w, h in SIZES:
        case(f"noise-{w}x{h}-q95", f"noise({w}, {h})", noise(w, h), 95)
    big = noise(1932, 1092)
    case("noise-1932x1092-q95", "noise(1932, 1092)", big, 95)
    with open(os.path.join(out, "cases.json"), "w") as f:
        json.dump({"pillow": PIL.__version__, "libjpeg_turbo": features.version("libjpeg_turbo"), "cases": cases}, f, indent=1)
    print(f"{len(cases)} cases, Pillow {PIL.__version__}, libjpeg-turbo {features.version('libjpeg_turbo')}")


if __name__ == "__main__":
    args = sys.argv[1:]
    dump = None
    if "--dump" in args:
        i = args.index("--dump")
        dump = args[i + 1]
        del args[i:i + 2]
    main(args[0] if args else os.path.join(ROOT, "harness/tests/data/jpeg"), dump)
