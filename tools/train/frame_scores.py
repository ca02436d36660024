#!/usr/bin/env python3
"""A detector's best score on each ground-truth object of a run's raw frame dumps.

    sim run SCENARIO --learned --frames window:T0-T1 --raw-frames --out RUN
    python3 tools/train/frame_scores.py RUN/frames [--instances 23,30] [--model litter_ssd]
                                        [--min-iou 0.3] [--csv OUT.csv]

For every `frame_N_camera.png` (the camera image the navigator got) the
network runs once on the image resampled to its input by area averaging (as
`navigator/src/learned/preprocess.rs` does), with candidates down to score
0.01, and each ground-truth box of `frame_N_truth.json` (the litter classes,
or the instances given) is matched with the highest-scoring candidate that
overlaps it by at least `--min-iou`. One row per object and frame: its size
in pixels of the network's input, the best score and class, and whether the
score clears the manifest's threshold. It answers "did the network miss this
item, or did the navigator?" without PyTorch (numpy, Pillow and ONNX Runtime
from requirements.txt).
"""
import argparse
import glob
import json
import os

import numpy as np
import onnxruntime as ort
from PIL import Image

import det

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


anchor_boxes = det.anchor_boxes_np


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - ix * iy
    return ix * iy / union if union > 0 else 0.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("frames", help="a run's frames/ folder, written with --raw-frames")
    ap.add_argument("--model", default="litter_ssd", help="a detector's name in the manifest")
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"), help="model folder")
    ap.add_argument("--instances", default=None, help="comma-separated instance ids (default: every litter object)")
    ap.add_argument("--min-iou", type=float, default=0.3)
    ap.add_argument("--csv", default=None, help="also write the rows here")
    args = ap.parse_args()
    man = json.load(open(os.path.join(args.models, "manifest.json")))
    spec = next((m for m in man["models"] if m["name"] == args.model), None)
    if spec is None or "anchors" not in spec:
        raise SystemExit(f"{args.models}/manifest.json: no detector named `{args.model}`")
    _, _, in_h, in_w = spec["input"]["shape"]
    thr = spec.get("score_threshold", 0.5)
    anchors = anchor_boxes(spec["anchors"])
    sess = ort.InferenceSession(os.path.join(args.models, spec["file"]), providers=["CPUExecutionProvider"])
    wanted = None if args.instances is None else {int(i) for i in args.instances.split(",")}
    cameras = sorted(glob.glob(os.path.join(args.frames, "frame_*_camera.png")))
    if not cameras:
        raise SystemExit(f"{args.frames}: no frame_*_camera.png (run `sim run ... --raw-frames`)")
    rows = []
    for path in cameras:
        seq = int(os.path.basename(path).split("_")[1])
        img = Image.open(path).convert("RGB")
        w, h = img.size
        x = np.asarray(img.resize((in_w, in_h), Image.BOX) if (w, h) != (in_w, in_h) else img)
        x = np.ascontiguousarray(x.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)
        cls, box = sess.run(None, {spec["input"]["name"]: x})
        cands = det.postprocess(cls[0].astype(np.float64), box[0].astype(np.float64), anchors, 0.01,
                                width=in_w, height=in_h)
        sx, sy = in_w / w, in_h / h
        for t in json.load(open(path.replace("_camera.png", "_truth.json"))):
            if wanted is not None and t["instance"] not in wanted:
                continue
            if wanted is None and t["class"] not in spec["classes"]:
                continue
            g = (t["x_min"] * sx, t["y_min"] * sy, (t["x_max"] + 1) * sx, (t["y_max"] + 1) * sy)
            best = max(((c[4], spec["classes"][c[5]], iou(c[:4], g)) for c in cands if iou(c[:4], g) >= args.min_iou),
                       default=(0.0, "-", 0.0))
            side = float(np.sqrt((g[2] - g[0]) * (g[3] - g[1])))
            rows.append((seq, t["instance"], t["class"], t["pixel_count"], side, t["truncated"], *best))
    print(f"{args.model} (score threshold {thr:g}) on {len(cameras)} frames of {args.frames}\n")
    print("| frame | instance | class | pixels | side (input px) | cut off | best score | as | IoU | found |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.1f} | {'yes' if r[5] else 'no'} | {r[6]:.3f} | {r[7]} | "
              f"{r[8]:.2f} | {'yes' if r[6] >= thr else 'no'} |")
    if args.csv:
        with open(args.csv, "w") as f:
            f.write("frame,instance,class,pixels,side_px,truncated,best_score,best_class,iou\n")
            for r in rows:
                f.write(",".join(str(v) for v in r) + "\n")


if __name__ == "__main__":
    main()
