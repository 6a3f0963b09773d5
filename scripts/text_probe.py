#!/usr/bin/env python3
"""How far do shallow features of a sample go on the held-out sim benches? Logistic regressions
(scikit-learn) fit on the training split of the default data and scored on a bench, with growing
feature sets:

  0  platform, action type, whether the action repeats the last one, history length, last action type
  1  + the instruction's words
  2  + the click's coordinates in 100-pixel cells
  3  + the id of the clickable element under the click (from the accessibility tree: what a
       critic would have to read off the screenshot)

It puts the trained critics' figures in context: the action-type baseline `train` reports is
feature set 0 reduced to one feature; set 3 is a ceiling for anything that reads no more than
"which element was hit". README ("Where the native trainer stands") quotes its output.

    /tmp/hf/bin/pip install scikit-learn
    /tmp/hf/bin/python scripts/text_probe.py train/data train/heldout-bench train/heldout-templates-bench
"""
import json
import re
import sys

from sklearn.feature_extraction.text import CountVectorizer
from sklearn.linear_model import LogisticRegression

PLATFORMS = ["desktop", "mobile", "web"]


def read(directory, training_only):
    rows = []
    for platform in PLATFORMS:
        with open(f"{directory}/{platform}.jsonl") as f:
            rows += [r for r in map(json.loads, f) if not (training_only and r.get("split") == "validation")]
    return rows


def features(row, level):
    action = json.loads(row["current_action"])["arguments"]
    history = row["history_actions"]
    parts = [f"platform_{row['domain']}", f"type_{action.get('action')}", f"history_{min(len(history), 6)}"]
    parts.append("repeat" if history and history[-1] == row["current_action"] else "new")
    if history:
        parts.append("last_" + str(json.loads(history[-1])["arguments"].get("action")))
    if level >= 1:
        parts += re.findall(r"[a-z]+", row["instruction"].lower())
    if level >= 2 and "coordinate" in action:
        x, y = action["coordinate"]
        parts.append(f"cell_{x // 100}_{y // 100}")
    if level >= 3 and "coordinate" in action:
        # The candidate's coordinates are in the critic's frame; the elements in screen pixels.
        x, y = action["coordinate"]
        sx, sy = row["image_width"] / row["resized_image_width"], row["image_height"] / row["resized_image_height"]
        px, py = x * sx, y * sy
        hit = [e for e in (row.get("ui_elements") or []) if e["clickable"]
               and e["bounds"]["left"] <= px <= e["bounds"]["right"] and e["bounds"]["top"] <= py <= e["bounds"]["bottom"]]
        parts += ["hit_" + e["id"].replace(".", "_") for e in hit[-1:]]
    return " ".join(parts)


def main(data, benches):
    train = read(data, True)
    labels = [r["pred_label"] for r in train]
    for bench in benches:
        test = read(bench, False)
        print(f"{bench}: {len(test)} rows, fit on {len(train)} training rows")
        for level in range(4):
            vec = CountVectorizer(token_pattern=r"\S+")
            model = LogisticRegression(max_iter=2000).fit(vec.fit_transform([features(r, level) for r in train]), labels)
            def accuracy(rows):
                return (model.predict(vec.transform([features(r, level) for r in rows])) == [r["pred_label"] for r in rows]).mean()
            per = ", ".join(f"{p} {accuracy([r for r in test if r['domain'] == p]) * 100:.1f}%" for p in PLATFORMS)
            print(f"  features {level}: {accuracy(test) * 100:.1f}% ({per})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
