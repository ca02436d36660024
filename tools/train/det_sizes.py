#!/usr/bin/env python3
"""A shipped detector's AP and recall by object size (COCO-style size ranges).

    python3 tools/train/det_sizes.py litter|wall_objects [--data DATA/train_v3 --split test]
                                     [--model assets/models/litter_ssd.onnx] [--threshold T]

Objects are binned by box side sqrt(w h) in pixels of the 160x120 input;
inside a bin the other objects are ignored (see det.evaluate's size_range).
Prints one Markdown row per bin: objects, mAP@0.5 and mean recall at the
manifest's score threshold.
"""
import argparse
import json
import os
import types

import common
import data
import det
import train as T

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
# (row label, size range or None for every object)
BINS = [("all", None), ("0-8", (0, 8)), ("8-12", (8, 12)), ("12-20", (12, 20)), (">= 20", (20, float("inf")))]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("detector", choices=["litter", "wall_objects"])
    ap.add_argument("--data", default="/work/data/train_v3")
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", default=None, help="ONNX file beside its manifest.json (default: the shipped one)")
    ap.add_argument("--threshold", type=float, default=None, help="score threshold (default: the manifest's)")
    args = ap.parse_args()
    cfg = T.CONFIGS[args.detector]
    model = args.model or os.path.join(REPO, "assets", "models", cfg["file"])
    # The score threshold and anchors of the file being scored: its folder's manifest.
    man = json.load(open(os.path.join(os.path.dirname(os.path.abspath(model)), "manifest.json")))
    entry = next(m for m in man["models"] if m["file"] == os.path.basename(model))
    thr = entry["score_threshold"] if args.threshold is None else args.threshold
    task = T.DetTask(types.SimpleNamespace(model=args.detector, seed=0), cfg)
    task.anchors = entry["anchors"]
    task.anchors_np = det.anchor_boxes_np(entry["anchors"])
    split = data.Split(args.data, args.split)
    sess = common.ort_session(model, threads=1)
    cls, box = task.onnx_raw(sess, split)
    dets = task.detections(cls, box, 0.01)
    gts = task.gts(split)
    print(f"{os.path.basename(model)} on {args.data} {args.split} ({len(split)} frames), score threshold {thr:g}\n")
    print("| box side (px) | objects | mAP@0.5 | mean recall@thr | " + " | ".join(f"{c} AP" for c in task.classes) + " |")
    print("|---|---|---|---|" + "---|" * len(task.classes))
    for name, size_range in BINS:
        r = det.evaluate(dets, gts, task.classes, (thr,), size_range=size_range)
        n = sum(v["gt"] for v in r["classes"].values())
        rec = r["at_threshold"][f"{thr:g}"]["mean_recall"]
        per = " | ".join("-" if v.get("ap_voc") is None else f"{100 * v['ap_voc']:.1f} ({v['gt']})" for v in r["classes"].values())
        print(f"| {name} | {n} | {100 * r['map_voc']:.2f} | {100 * (rec or 0):.2f} | {per} |")


if __name__ == "__main__":
    main()
