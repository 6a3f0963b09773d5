#!/usr/bin/env python3
"""A Multimodal-Mind2Web fixture in the release format, written with pyarrow: Parquet shards named
like the release's (`train-00000-of-00001.parquet`, `test_task-00000-of-00001.parquet`), the
columns and types of the HF card's `dataset_info.features` (shared/reference/datasets/
multimodal_mind2web/PROVENANCE.md), the screenshot as the `datasets` Image feature stores it
(struct<bytes: binary, path: string>, a full-page JPEG), candidates as lists of JSON strings whose
`attributes` is itself a JSON string with `bounding_box_rect` = "x,y,width,height" in page pixels.
Snappy compression and small row groups, so the reader crosses row-group boundaries. No verbatim
row exists to copy (each carries MBs of HTML and an inline page image).

    python3 -m venv /tmp/acv && /tmp/acv/bin/pip install pyarrow pillow
    /tmp/acv/bin/python scripts/make_mind2web_fixture.py trainer/tests/fixtures/mind2web

Pages are 320 px wide and 1600 tall (a quarter of the release's 1280 width); the tests crop them
with viewport=400.
"""
import io
import json
import os
import sys

import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image, ImageDraw

PAGE_W, PAGE_H = 320, 1600


def page(shade, boxes):
    img = Image.new("RGB", (PAGE_W, PAGE_H), (250, 250, 250))
    d = ImageDraw.Draw(img)
    for i in range(0, PAGE_H, 100):
        d.rectangle([0, i, PAGE_W - 1, i + 4], fill=(shade, 120, 255 - shade))
    for (x, y, w, h) in boxes:
        d.rectangle([x, y, x + w - 1, y + h - 1], outline=(0, 0, 0), fill=(200, 220, 255))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def cand(node_id, tag, box, **attrs):
    rect = "-1,-1,-1,-1" if box is None else ",".join(str(v) for v in box)
    attributes = {"backend_node_id": str(node_id), "bounding_box_rect": rect, "class": "c", **attrs}
    return json.dumps({"tag": tag, "attributes": json.dumps(attributes), "backend_node_id": str(node_id),
                       "is_original_target": True, "is_top_level_target": True})


SEARCH = (40, 60, 240, 30)        # near the top
DEPART = (40, 1100, 120, 30)      # far down the page: the crop moves
SUBMIT = (180, 1500, 100, 40)     # near the bottom: the crop clamps to the page
OTHER = [cand(900, "a", (10, 10, 60, 20), text="Home"), cand(901, "button", (250, 1100, 60, 30), aria_label="Swap"),
         cand(902, "div", None)]


def row(task, index, op, value, pos, neg, shade, reprs, website="united"):
    boxes = [json.loads(json.loads(c)["attributes"])["bounding_box_rect"] for c in pos + neg]
    boxes = [tuple(int(v) for v in b.split(",")) for b in boxes if not b.startswith("-1")]
    return {
        "action_uid": f"{task}-{index}",
        "raw_html": "<html><body>" + "x" * 2000 + "</body></html>",
        "cleaned_html": "<html><body>cleaned</body></html>",
        "operation": json.dumps({"original_op": op if op != "CLICK" or index % 2 == 0 else "HOVER", "value": value, "op": op}),
        "pos_candidates": pos,
        "neg_candidates": neg,
        "website": website,
        "domain": "Travel",
        "subdomain": "Airlines",
        "annotation_id": task,
        "confirmed_task": {"t1": "Find one-way flights from New York to Paris", "t2": "Choose economy class on a flight search",
                           "t3": "Test-split task the guard leaves out"}[task.split("-")[0]],
        "screenshot": {"bytes": page(shade, boxes), "path": None},
        "action_reprs": reprs,
        "target_action_index": str(index),
        "target_action_reprs": reprs[index],
    }


def main(out):
    os.makedirs(out, exist_ok=True)
    t1, t2, t3 = "t1-0f4e2c", "t2-9a7b1d", "t3-5c3e8a"
    r1 = ["[textbox]  From -> TYPE: New York", "[button]  Depart -> CLICK", "[button]  Search -> CLICK"]
    r2 = ["[link]  Flights -> CLICK", "[combobox]  Cabin -> SELECT: Economy", "[button]  Search -> CLICK"]
    train = [
        row(t1, 0, "TYPE", "New York", [cand(11, "input", SEARCH, aria_label="From")], OTHER, 10, r1),
        # Rows of one task out of order in the file: the reader orders them by target_action_index.
        row(t1, 2, "CLICK", "", [cand(13, "button", SUBMIT, text="Search")], OTHER, 90, r1),
        row(t1, 1, "CLICK", "", [cand(12, "button", DEPART, text="Depart")], OTHER, 50, r1),
        row(t2, 0, "CLICK", "", [cand(21, "a", SEARCH, text="Flights")], OTHER, 130, r2),
        row(t2, 1, "SELECT", "Economy", [cand(22, "select", DEPART, aria_label="Cabin")], OTHER, 170, r2),
        row(t2, 2, "CLICK", "", [cand(23, "button", SUBMIT, text="Search")], OTHER, 210, r2),
    ]
    test = [row(t3, 0, "CLICK", "", [cand(31, "button", SEARCH, text="Go")], OTHER, 240, ["[button]  Go -> CLICK"])]
    schema = pa.schema([
        ("action_uid", pa.string()), ("raw_html", pa.string()), ("cleaned_html", pa.string()), ("operation", pa.string()),
        ("pos_candidates", pa.list_(pa.string())), ("neg_candidates", pa.list_(pa.string())), ("website", pa.string()),
        ("domain", pa.string()), ("subdomain", pa.string()), ("annotation_id", pa.string()), ("confirmed_task", pa.string()),
        ("screenshot", pa.struct([("bytes", pa.binary()), ("path", pa.string())])), ("action_reprs", pa.list_(pa.string())),
        ("target_action_index", pa.string()), ("target_action_reprs", pa.string()),
    ])
    for name, rows in [("train-00000-of-00001.parquet", train), ("test_task-00000-of-00001.parquet", test)]:
        table = pa.Table.from_pylist(rows, schema=schema)
        pq.write_table(table, os.path.join(out, name), compression="snappy", row_group_size=2)
        back = pq.read_table(os.path.join(out, name), columns=["annotation_id", "target_action_index"]).to_pylist()
        assert [(r["annotation_id"], r["target_action_index"]) for r in back] == [(r["annotation_id"], r["target_action_index"]) for r in rows]


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "trainer/tests/fixtures/mind2web")
