#!/usr/bin/env python3
"""Goldens for precritic's perceptual hash: what `imagehash.phash` (the library the field uses for
screenshot similarity) makes of the shipped simulator screenshots.

    python3 -m venv /tmp/pil && /tmp/pil/bin/pip install pillow numpy scipy imagehash
    /tmp/pil/bin/python scripts/golden_phash.py trainer/tests/golden/phash.json

For every PNG under bench/sim/images (255 screens of the three platforms, sorted by path) it writes
`str(imagehash.phash(Image.open(path)))`, with the library versions. trainer/tests/phash_parity.rs
checks precritic's `phash` against them.
"""
import json
import os
import sys

import imagehash
import numpy
import PIL
import scipy
from PIL import Image

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "trainer/tests/golden/phash.json"
    images = []
    base = os.path.join(ROOT, "bench", "sim", "images")
    for dirpath, _, files in os.walk(base):
        for f in files:
            if f.endswith(".png"):
                images.append(os.path.relpath(os.path.join(dirpath, f), ROOT))
    images.sort()
    hashes = {p: str(imagehash.phash(Image.open(os.path.join(ROOT, p)))) for p in images}
    doc = {
        "made_by": "scripts/golden_phash.py",
        "imagehash": imagehash.__version__,
        "pillow": PIL.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "hashes": hashes,
    }
    with open(os.path.join(ROOT, out), "w") as f:
        json.dump(doc, f, indent=1, sort_keys=True)
        f.write("\n")
    print(f"{len(hashes)} hashes -> {out}")


if __name__ == "__main__":
    main()
