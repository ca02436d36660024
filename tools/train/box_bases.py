#!/usr/bin/env python3
"""Do the obstacle detector's floor-obstacle boxes that stand on nothing but floor hold real objects?

    python3 tools/train/box_bases.py --data DATA/unseen_worlds [--split test]

The navigator places a furniture, dustbin or plant-pot box's feet on its
bottom edge only in columns where the sweep segmenter sees something other
than floor there (`obstacle_feet` in navigator/src/navigator.rs: a doorway
taken for furniture stands on nothing). A box with no such column gives no
feet at all, unless the `baseless_box` obstacle source is declared
(`[navigator.free_space.sources]`, on in the monocular profile).
This script runs both shipped networks (ONNX Runtime, no PyTorch) on a
split, applies the same column test to every floor-obstacle box at the
detector's threshold, and prints, for boxes with and without a standing
column, how many match a labelled box of their class (IoU > 0.5) or overlap
any labelled floor obstacle (IoU > 0.3).
"""
import argparse
import json
import os

import numpy as np
import onnxruntime as ort

import data
import det
from frame_scores import anchor_boxes, iou

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"))
    ap.add_argument("--segmenter", default="wall_floor_fcn_doorways", help="the sweeps' segmenter")
    args = ap.parse_args()
    man = json.load(open(os.path.join(args.models, "manifest.json")))
    spec = {m["name"]: m for m in man["models"]}
    wo = spec["wall_objects_ssd"]
    thr = wo["score_threshold"]
    _, _, h, w = wo["input"]["shape"]
    anchors = anchor_boxes(wo["anchors"])
    cpu = ["CPUExecutionProvider"]
    s_det = ort.InferenceSession(os.path.join(args.models, wo["file"]), providers=cpu)
    seg = spec[args.segmenter]
    s_seg = ort.InferenceSession(os.path.join(args.models, seg["file"]), providers=cpu)
    floor_class = seg["classes"].index("floor")
    split = data.Split(args.data, args.split)
    furniture = data.WALL_CLASSES.index("furniture")
    pot = data.WALL_CLASSES.index("dustbin_plant_pot")
    # The navigator's column test at the camera's size (here the networks' 160x120).
    step = max(w // 50, 1)
    half = (step + 1) // 2
    rise = max(h // 30, 2)
    rows = []
    for i in range(len(split)):
        x = np.ascontiguousarray(split.rgb[i].astype(np.float32).transpose(2, 0, 1)[None] / 255.0)
        c, b = s_det.run(None, {wo["input"]["name"]: x})
        dets = det.postprocess(c[0].astype(np.float64), b[0].astype(np.float64), anchors, thr, width=w, height=h)
        floor = s_seg.run(None, {seg["input"]["name"]: x})[0][0].argmax(0) == floor_class
        gt = split.wall[i]
        for (x0, y0, x1, y1, score, k) in dets:
            if k not in (furniture, pot):
                continue
            v = int(min(y1, h - 0.5))
            standing = 0
            u = max(x0, 0.0)
            while u <= x1:
                uu = int(u)
                patch = floor[max(v - rise, 0):v + 1, max(uu - half, 0):min(uu + half, w - 1) + 1]
                standing += int((~patch).any())
                u += step
            same = max([iou((x0, y0, x1, y1), g[:4]) for g in gt if int(g[4]) == k] + [0.0])
            near = max([iou((x0, y0, x1, y1), g[:4]) for g in gt if int(g[4]) in (furniture, pot)] + [0.0])
            rows.append((k, score, standing, same, near))
    rows = np.array(rows, dtype=float).reshape(-1, 5)
    print(f"{len(split)} frames of {args.data} {args.split}, {len(rows)} floor-obstacle boxes at score >= {thr:g}\n")
    print("| bottom edge | class | boxes | IoU > 0.5 with its class | IoU > 0.3 with a floor obstacle |")
    print("|---|---|---|---|---|")
    for name, sel in (("something stands", rows[:, 2] > 0), ("only floor", rows[:, 2] == 0)):
        for cls, k in (("furniture", furniture), ("dustbin_plant_pot", pot)):
            q = rows[sel & (rows[:, 0] == k)]
            if len(q) == 0:
                print(f"| {name} | {cls} | 0 | - | - |")
                continue
            print(f"| {name} | {cls} | {len(q)} | {(q[:, 3] > 0.5).mean():.2f} | {(q[:, 4] > 0.3).mean():.2f} |")


if __name__ == "__main__":
    main()
