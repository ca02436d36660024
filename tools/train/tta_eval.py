#!/usr/bin/env python3
"""Test-time augmentation for a detector, measured offline (not used by the navigator).

    python3 tools/train/tta_eval.py --data DATA/train_v3 [--split test] [--n N] [--tiles]
                                    [--model litter_ssd|wall_objects_ssd]

Scores a shipped detector (the litter detector by default) (ONNX Runtime, no PyTorch) on a dataset
split three or four ways, with the evaluation of det.evaluate (VOC all-point
mAP@0.5 at candidates of score >= 0.01, mean F1 at the manifest's threshold):

- single: the network once, as the navigator runs it;
- flip-nms: also on the horizontally mirrored frame, both passes' candidates
  pooled and suppressed class-wise (IoU 0.45);
- flip-wbf: the same two passes fused instead: a candidate and the other
  pass's best overlapping one (IoU > 0.55, same class) become one box, their
  coordinates averaged by score, scored the mean of the two (a box only one
  pass found keeps half its score);
- tiles (--tiles): the frame upsampled 2x and cut into nine overlapping
  input-sized tiles, so small items look twice as large; tile candidates
  under 12 px (at the original scale) not cut by a tile edge join the single
  pass's, then class-wise suppression.
"""
import argparse
import json
import os

import numpy as np
import onnxruntime as ort
from PIL import Image

import data
import det
from frame_scores import anchor_boxes

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def suppress(dets, classes):
    out = []
    for c in range(classes):
        d = [x for x in dets if x[5] == c]
        if d:
            keep = det.nms_np(np.array([x[:4] for x in d]), np.array([x[4] for x in d]))
            out += [d[k] for k in keep]
    return sorted(out, key=lambda x: -x[4])[:det.MAX_DETS]


def fuse(a, b, classes, iou_thr=0.55):
    """Weighted box fusion of two passes (lists of (x0, y0, x1, y1, score, class))."""
    out = []
    for c in range(classes):
        d = sorted([(x, 0) for x in a if x[5] == c] + [(x, 1) for x in b if x[5] == c], key=lambda p: -p[0][4])
        used = [False] * len(d)
        for i, (x, src) in enumerate(d):
            if used[i]:
                continue
            used[i] = True
            group = [x]
            for j in range(i + 1, len(d)):
                y, src_y = d[j]
                if used[j] or src_y == src:
                    continue
                ix = max(0, min(x[2], y[2]) - max(x[0], y[0]))
                iy = max(0, min(x[3], y[3]) - max(x[1], y[1]))
                union = (x[2] - x[0]) * (x[3] - x[1]) + (y[2] - y[0]) * (y[3] - y[1]) - ix * iy
                if union > 0 and ix * iy / union > iou_thr:
                    group.append(y)
                    used[j] = True
                    break
            w = np.array([g[4] for g in group])
            box = (np.array([g[:4] for g in group]) * w[:, None]).sum(0) / w.sum()
            out.append((*box, w.sum() / 2, c))
    return sorted(out, key=lambda x: -x[4])[:det.MAX_DETS]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"))
    ap.add_argument("--model", default="litter_ssd", choices=["litter_ssd", "wall_objects_ssd"])
    ap.add_argument("--n", type=int, default=0, help="only the first N frames")
    ap.add_argument("--tiles", action="store_true", help="also the 2x tiled variant (ten passes per frame)")
    args = ap.parse_args()
    man = json.load(open(os.path.join(args.models, "manifest.json")))
    spec = next(m for m in man["models"] if m["name"] == args.model)
    thr = spec["score_threshold"]
    _, _, h, w = spec["input"]["shape"]
    anchors = anchor_boxes(spec["anchors"])
    k = len(spec["classes"])
    sess = ort.InferenceSession(os.path.join(args.models, spec["file"]), providers=["CPUExecutionProvider"])

    def run(img):
        x = np.ascontiguousarray(img.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)
        c, b = sess.run(None, {spec["input"]["name"]: x})
        return det.postprocess(c[0].astype(np.float64), b[0].astype(np.float64), anchors, 0.01, width=w, height=h)

    split = data.Split(args.data, args.split)
    n = len(split) if not args.n else min(args.n, len(split))
    variants = {"single": [], "flip-nms": [], "flip-wbf": []}
    if args.tiles:
        variants["tiles"] = []
    tiles = [(x, y) for y in (0, h // 2, h) for x in (0, w // 2, w)]
    for i in range(n):
        img = split.rgb[i]
        one = run(img)
        mirrored = [(w - x1, y0, w - x0, y1, s, c) for (x0, y0, x1, y1, s, c) in run(np.ascontiguousarray(img[:, ::-1]))]
        variants["single"].append(one)
        variants["flip-nms"].append(suppress(one + mirrored, k))
        variants["flip-wbf"].append(fuse(one, mirrored, k))
        if args.tiles:
            up = np.asarray(Image.fromarray(img).resize((2 * w, 2 * h), Image.BILINEAR))
            extra = []
            for tx, ty in tiles:
                for (x0, y0, x1, y1, s, c) in run(np.ascontiguousarray(up[ty:ty + h, tx:tx + w])):
                    if (x0 <= 1 and tx > 0) or (y0 <= 1 and ty > 0) or (x1 >= w - 1 and tx < w) or (y1 >= h - 1 and ty < h):
                        continue
                    b = ((x0 + tx) / 2, (y0 + ty) / 2, (x1 + tx) / 2, (y1 + ty) / 2)
                    if np.sqrt((b[2] - b[0]) * (b[3] - b[1])) <= 12:
                        extra.append((*b, s, c))
            variants["tiles"].append(suppress(one + extra, k))
    litter = args.model == "litter_ssd"
    gts = (split.litter if litter else split.wall)[:n]
    classes = data.LITTER_CLASSES if litter else data.WALL_CLASSES
    print(f"{args.model} on {args.data} {args.split} ({n} frames), score threshold {thr:g}\n")
    print("| variant | passes | mAP@0.5 | mean F1@thr | mAP, items under 8 px |")
    print("|---|---|---|---|---|")
    for name, dets in variants.items():
        r = det.evaluate(dets, gts, classes, (thr,))
        small = det.evaluate(dets, gts, classes, (thr,), size_range=(0, 8))
        passes = {"single": 1, "tiles": 10}.get(name, 2)
        print(f"| {name} | {passes} | {r['map_voc']:.4f} | {r['at_threshold'][f'{thr:g}']['mean_f1']:.4f} | "
              f"{small['map_voc']:.4f} |")


if __name__ == "__main__":
    main()
