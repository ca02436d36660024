#!/usr/bin/env python3
"""How often a segmenter calls an obstacle's base floor, by obstacle class.

    python3 tools/train/seg_bases.py --data DATA/train_v3 [--split test]
        [--model assets/models/wall_floor_fcn_doorways.onnx] [--against OTHER.onnx]

The sweeps' navigator puts an obstacle where the segmented floor ends below
something standing on it (its floor-edge points). A leg or a post the
segmenter labels floor leaves no such point, and only depth can then hold
it. Pixel accuracy hardly sees this: obstacle bases are a few hundred
pixels per frame at most. For every floor obstacle in view (the frame's
`meta` lists each with its instance id and semantic class; `instance/`
gives its pixels) this counts:

- `pixels`: all of the obstacle's pixels;
- `thin`: those in a horizontal run of at most 4 of its pixels (legs, posts
  and edges seen from afar);
- `base`: those with ground-truth floor in one of the two rows below, where
  the floor-edge points come from;

and reports the share of each that the network labels floor (lower is
better). Without PyTorch: numpy, Pillow, ONNX Runtime.
"""
import argparse
import json
import os
import sys

import numpy as np
import onnxruntime as ort
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
OBSTACLES = ["chair", "rack", "shoe_rack", "dustbin", "plant_pot", "box"]
KINDS = ["pixels", "thin", "base"]


def score(model, root, split, limit):
    s = data.Split(root, split)
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    counts = {c: {k: [0, 0] for k in KINDS} for c in OBSTACLES}
    frames = 0
    for i, fid in enumerate(s.ids[:limit]):
        with open(os.path.join(root, split, "meta", fid + ".json")) as f:
            meta = json.load(f)
        objs = [(o[1]["instance"], o[1]["semantic"]) for o in meta.get("wall_objects", [])
                if o[1].get("semantic") in OBSTACLES]
        if not objs:
            continue
        frames += 1
        inst = np.asarray(Image.open(os.path.join(root, split, "instance", fid + ".png")), dtype=np.int64)
        x = np.ascontiguousarray(s.rgb[i:i + 1].astype(np.float32).transpose(0, 3, 1, 2) / 255.0)
        floor = sess.run(None, {"image": x})[0][0].argmax(0) == 2
        below = data.floor_below(s.seg[i])
        for iid, cls in objs:
            m = inst == iid
            for k, mk in (("pixels", m), ("thin", data.thin_runs(m)), ("base", m & below)):
                counts[cls][k][0] += int(mk.sum())
                counts[cls][k][1] += int((mk & floor).sum())
    return frames, counts


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", default=os.path.join(REPO, "assets", "models", "wall_floor_fcn_doorways.onnx"))
    ap.add_argument("--against", default=None, help="a second segmenter, scored on the same frames")
    ap.add_argument("--limit", type=int, default=None, help="the first N frames only")
    args = ap.parse_args()
    runs = [(args.model, *score(args.model, args.data, args.split, args.limit))]
    if args.against:
        runs.append((args.against, *score(args.against, args.data, args.split, args.limit)))
    print(f"{args.data} ({args.split}, {runs[0][1]} frames with floor obstacles): share labelled floor")
    head = "| class | " + " | ".join(f"{k} ({os.path.basename(m)})" for m, _, _ in runs for k in KINDS) + " |"
    print(head)
    print("|" + "---|" * (1 + len(KINDS) * len(runs)))
    for cls in OBSTACLES + ["all"]:
        cells = []
        for _, _, c in runs:
            for k in KINDS:
                tot, fl = ((sum(c[o][k][0] for o in OBSTACLES), sum(c[o][k][1] for o in OBSTACLES))
                           if cls == "all" else c[cls][k])
                cells.append(f"{fl / tot:.3f} of {tot}" if tot else "-")
        print(f"| {cls} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
