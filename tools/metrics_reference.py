#!/usr/bin/env python3
"""Reference numbers for the detection metrics of ``sim::metrics::detection``.

Writes two files (defaults under ``tests/data/metrics/``):

``detection_fixture.json``
    A small, deterministic detection data set: 3 litter classes (paper, peel,
    rubbish), 14 images (8 hand-made, 6 random), ground-truth boxes and
    scored detections. Boxes are in continuous pixel coordinates ``x_min,
    y_min, x_max, y_max`` (min inclusive, max exclusive, the convention of
    ``navigator::perception::BoundingBox``). Every coordinate is a multiple
    of 0.25, exact in both ``f32`` (Rust) and ``f64`` (NumPy), so IoUs
    computed on either side agree to the last bit; scores have 4 decimals
    and are all distinct, so their order survives the trip to ``f32``. The
    set contains, on purpose:

    - several ground truths per image and class, and missed ground truths;
    - duplicate detections of one object (the second one is a false positive);
    - low-score false positives, detections in images without ground truth of
      their class, an image with nothing at all;
    - a class (``rubbish``) with ground truth but no detections (AP 0);
    - boxes at IoU exactly 0.5 and 0.75 and a hair either side (VOC counts a
      match only for IoU > 0.5, COCO for IoU >= t);
    - a detection whose best-IoU ground truth is already taken (VOC: false
      positive; COCO: matched to the next-best free ground truth);
    - one image with 105 detections of one class, so COCO's ``maxDets = 100``
      cut matters;
    - no two detections of a class share a score (NumPy's default argsort in
      ``voc_eval`` is not stable, so ties would make the reference itself
      ambiguous); the script checks this.

``detection_expected.json``
    What the real reference code computes on that set:

    - COCO: ``pycocotools.cocoeval.COCOeval`` (``iouType="bbox"``, default
      parameters: IoU thresholds .50:.05:.95, 101 recall points, maxDets
      [1, 10, 100], area range "all") -> ``stats[0:3]`` (AP, AP50, AP75) and
      the per-class means of ``eval["precision"]`` for all / 0.5 / 0.75; the
      exact IoU and recall thresholds are recorded too.
    - Pascal VOC at IoU 0.5: the matching loop and ``voc_ap`` of
      py-faster-rcnn's ``lib/datasets/voc_eval.py`` (copied below), per class,
      VOC2007 11-point and VOC2010+ all-point, and their means (mAP over
      classes with at least one ground truth).

Box convention. pycocotools takes ``[x, y, w, h]`` with ``w = x_max - x_min``
and no "+1". ``voc_eval`` works on inclusive integer pixel indices and adds 1
to every width and height; a continuous box ``[x_min, x_max)`` covers the
inclusive pixel indices ``x_min .. x_max - 1``, so the script hands
``voc_eval`` the box ``(x_min, y_min, x_max - 1, y_max - 1)`` and keeps its
"+1": the IoU it computes is then exactly the continuous IoU (no "+1") that
the Rust code uses for both VOC and COCO.

Deterministic: the random part uses ``numpy.random.default_rng(--seed)``;
the same seed and versions give byte-identical files.

Usage::

    pip install -r tools/requirements-metrics.txt
    python3 tools/metrics_reference.py            # writes tests/data/metrics/*.json

Exit status: 0 on success, 3 when NumPy or pycocotools is missing.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import io
import json
import platform
import sys
from pathlib import Path

INSTALL_HINT = "pip install -r tools/requirements-metrics.txt"
CLASSES = ["paper", "peel", "rubbish"]
IMAGE_W, IMAGE_H = 640, 480
ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Generate the detection-metrics fixture and its reference numbers "
        "(pycocotools COCOeval, py-faster-rcnn voc_eval).",
        epilog=f"Requirements: {INSTALL_HINT}",
    )
    p.add_argument(
        "--out-dir",
        type=Path,
        default=ROOT / "tests" / "data" / "metrics",
        help="where detection_fixture.json and detection_expected.json go (default: tests/data/metrics)",
    )
    p.add_argument("--seed", type=int, default=20240611, help="seed of the random images (default: %(default)s)")
    p.add_argument("--random-images", type=int, default=6, help="number of random images (default: %(default)s)")
    return p.parse_args(argv)


# ---------------------------------------------------------------------------
# The fixture
# ---------------------------------------------------------------------------


def box(x0: float, y0: float, x1: float, y1: float) -> dict:
    return {"x_min": float(x0), "y_min": float(y0), "x_max": float(x1), "y_max": float(y1)}


def q(v: float) -> float:
    """Snap to the 0.25 px grid (exact in f32 and f64)."""
    return round(v * 4.0) / 4.0


def handmade_images() -> list[dict]:
    """Edge cases; scores are placeholders ranked later (higher = more confident)."""
    P, E, R = 0, 1, 2  # paper, peel, rubbish
    imgs = []

    # 1: two papers, a peel; a clean hit, a duplicate, a missed GT.
    imgs.append(
        {
            "gt": [(box(100, 100, 200, 200), P), (box(300, 120, 380, 220), P), (box(400, 300, 460, 340), E)],
            "dt": [
                (box(102, 98, 202, 198), P, 0.95),  # TP (IoU ~0.92)
                (box(104, 104, 198, 204), P, 0.62),  # duplicate -> FP
                (box(401, 302, 461, 341), E, 0.88),  # TP
            ],
        }
    )
    # 2: IoU exactly 0.5 (VOC: FP since it needs > 0.5; COCO: TP at t = 0.5),
    # just above and just below 0.5.
    imgs.append(
        {
            "gt": [(box(10, 10, 110, 110), P), (box(200, 10, 300, 110), P), (box(400, 10, 500, 110), P)],
            "dt": [
                (box(10, 10, 110, 60), P, 0.91),  # IoU 0.5 exactly
                (box(200, 10, 300, 60.25), P, 0.81),  # IoU 0.5025
                (box(400, 10, 500, 59.75), P, 0.71),  # IoU 0.4975
            ],
        }
    )
    # 3: IoU exactly 0.75, just above and below (COCO AP75 boundary).
    imgs.append(
        {
            "gt": [(box(10, 200, 110, 300), E), (box(200, 200, 300, 300), E), (box(400, 200, 500, 300), E)],
            "dt": [
                (box(10, 200, 110, 275), E, 0.93),  # IoU 0.75 exactly
                (box(200, 200, 300, 275.25), E, 0.83),  # IoU 0.7525
                (box(400, 200, 500, 274.75), E, 0.73),  # IoU 0.7475
            ],
        }
    )
    # 4: a detection whose best GT is taken. GT A = [100, 200) and B = [120, 220)
    # in x overlap; the first detection is A exactly (IoU with B 0.667), the
    # second overlaps A best (0.905, taken) and B by 0.739: VOC counts it a
    # false positive, COCO matches it to B for t <= 0.70.
    imgs.append(
        {
            "gt": [(box(100, 100, 200, 200), P), (box(120, 100, 220, 200), P)],
            "dt": [
                (box(100, 100, 200, 200), P, 0.97),
                (box(105, 100, 205, 200), P, 0.77),
            ],
        }
    )
    # 5: GT only (two rubbish, one peel): all missed.
    imgs.append(
        {
            "gt": [(box(50, 50, 90, 80), R), (box(500, 400, 540, 450), R), (box(300, 300, 330, 340), E)],
            "dt": [],
        }
    )
    # 6: detections without any GT of their class (FPs), low scores.
    imgs.append(
        {
            "gt": [],
            "dt": [
                (box(20, 20, 60, 60), P, 0.15),
                (box(100, 20, 150, 70), E, 0.12),
                (box(200, 20, 260, 80), E, 0.55),
            ],
        }
    )
    # 7: nothing at all.
    imgs.append({"gt": [], "dt": []})
    # 8: 105 peel detections on one image (maxDets = 100 matters): 6 GTs hit
    # by 6 detections of various scores, the rest scattered low-score FPs,
    # two of which are among the 5 lowest and would be TPs if kept.
    gt8 = [(box(40 + 100 * i, 40, 100 + 100 * i, 100), E) for i in range(6)]
    dt8 = []
    for i in range(6):
        dt8.append((box(41 + 100 * i, 41, 101 + 100 * i, 101), E, 0.60 - 0.05 * i))
    for k in range(97):
        x = 20 + (k % 16) * 38
        y = 150 + (k // 16) * 50
        dt8.append((box(x, y, x + 30, y + 30), E, 0.30 - 0.002 * k))
    # Lowest two: duplicates-free hits on GTs that have no other detection.
    gt8.append((box(40, 420, 100, 470), E))
    gt8.append((box(200, 420, 260, 470), E))
    dt8.append((box(40, 420, 100, 470), E, 0.05))
    dt8.append((box(200, 420, 260, 470), E, 0.04))
    imgs.append({"gt": gt8, "dt": dt8})
    return imgs


def random_images(rng, count: int) -> list[dict]:
    """Cluttered images: jittered true positives, duplicates, misses, FPs."""
    imgs = []
    for _ in range(count):
        gt, dt = [], []
        for cls in (0, 1):  # rubbish never gets detections
            for _ in range(int(rng.integers(0, 4))):
                w = float(rng.uniform(20, 120))
                h = float(rng.uniform(20, 120))
                x0 = float(rng.uniform(0, IMAGE_W - w))
                y0 = float(rng.uniform(0, IMAGE_H - h))
                g = box(q(x0), q(y0), q(x0 + w), q(y0 + h))
                gt.append((g, cls))
                if rng.uniform() < 0.8:  # detected, with box noise
                    s = 0.25 * w
                    d = box(
                        q(x0 + rng.normal(0, 0.08 * s)),
                        q(y0 + rng.normal(0, 0.08 * s)),
                        q(x0 + w + rng.normal(0, 0.08 * s)),
                        q(y0 + h + rng.normal(0, 0.08 * s)),
                    )
                    dt.append((d, cls, float(rng.uniform(0.3, 1.0))))
                    if rng.uniform() < 0.25:  # duplicate
                        d2 = box(d["x_min"] + 2, d["y_min"] + 1.5, d["x_max"] + 2.25, d["y_max"] - 1)
                        dt.append((d2, cls, float(rng.uniform(0.1, 0.9))))
            for _ in range(int(rng.integers(0, 3))):  # background false positives
                w = float(rng.uniform(15, 80))
                h = float(rng.uniform(15, 80))
                x0 = float(rng.uniform(0, IMAGE_W - w))
                y0 = float(rng.uniform(0, IMAGE_H - h))
                dt.append((box(q(x0), q(y0), q(x0 + w), q(y0 + h)), cls, float(rng.uniform(0.0, 0.6))))
        if rng.uniform() < 0.7:  # some rubbish ground truth
            x0 = q(float(rng.uniform(0, IMAGE_W - 40)))
            y0 = q(float(rng.uniform(0, IMAGE_H - 40)))
            gt.append((box(x0, y0, x0 + 30, y0 + 25), 2))
        imgs.append({"gt": gt, "dt": dt})
    return imgs


def assign_unique_scores(images: list[dict], rng) -> None:
    """Replace the raw scores by distinct 4-decimal scores with the same order.

    Ranks all detections by raw score (ties broken by position), draws as many
    distinct values from {0.0001, ..., 0.9999} and hands them out in order, so
    every score is unique in the whole set and exact enough in f32.
    """
    flat = [(d[2], i, j) for i, im in enumerate(images) for j, d in enumerate(im["dt"])]
    flat.sort(key=lambda t: (t[0], t[1], t[2]))
    values = sorted(rng.choice(9999, size=len(flat), replace=False) + 1)
    for (_, i, j), v in zip(flat, values):
        b, c, _ = images[i]["dt"][j]
        images[i]["dt"][j] = (b, c, round(int(v) / 10000.0, 4))


def build_fixture(seed: int, n_random: int, np) -> dict:
    rng = np.random.default_rng(seed)
    images = handmade_images() + random_images(rng, n_random)
    assign_unique_scores(images, rng)
    out = []
    for k, im in enumerate(images):
        out.append(
            {
                "id": k + 1,
                "width": IMAGE_W,
                "height": IMAGE_H,
                "ground_truth": [{"bbox": b, "class": c} for b, c in im["gt"]],
                "detections": [{"bbox": b, "class": c, "score": s} for b, c, s in im["dt"]],
            }
        )
    scores = [d["score"] for im in out for d in im["detections"]]
    if len(set(scores)) != len(scores):
        raise SystemExit("internal error: duplicate scores in the fixture")
    for im in out:
        for a in im["ground_truth"] + im["detections"]:
            b = a["bbox"]
            if not (b["x_min"] < b["x_max"] and b["y_min"] < b["y_max"]):
                raise SystemExit(f"internal error: degenerate box {b}")
    return {
        "description": "Detection metrics fixture written by tools/metrics_reference.py; do not edit by hand.",
        "seed": seed,
        "box_convention": "continuous pixel coordinates, min inclusive, max exclusive; IoU without +1",
        "classes": CLASSES,
        "images": out,
    }


# ---------------------------------------------------------------------------
# Pascal VOC: copied from py-faster-rcnn, lib/datasets/voc_eval.py
# (Copyright (c) 2015 Microsoft, Licensed under The MIT License, written by
# Bharath Hariharan). voc_ap is verbatim; the matching loop of voc_eval is
# verbatim (up to formatting) from "# sort by confidence" on, with the file
# reading replaced by in-memory records (no "difficult" objects here).
# ---------------------------------------------------------------------------


def voc_ap(rec, prec, use_07_metric=False):
    """ap = voc_ap(rec, prec, [use_07_metric])
    Compute VOC AP given precision and recall.
    If use_07_metric is true, uses the
    VOC 07 11 point method (default:False).
    """
    import numpy as np

    if use_07_metric:
        # 11 point metric
        ap = 0.0
        for t in np.arange(0.0, 1.1, 0.1):
            if np.sum(rec >= t) == 0:
                p = 0
            else:
                p = np.max(prec[rec >= t])
            ap = ap + p / 11.0
    else:
        # correct AP calculation
        # first append sentinel values at the end
        mrec = np.concatenate(([0.0], rec, [1.0]))
        mpre = np.concatenate(([0.0], prec, [0.0]))

        # compute the precision envelope
        for i in range(mpre.size - 1, 0, -1):
            mpre[i - 1] = np.maximum(mpre[i - 1], mpre[i])

        # to calculate area under PR curve, look for points
        # where X axis (recall) changes value
        i = np.where(mrec[1:] != mrec[:-1])[0]

        # and sum (\Delta recall) * prec
        ap = np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1])
    return ap


def voc_eval_class(fixture: dict, cls: int, ovthresh=0.5, use_07_metric=False):
    """voc_eval's matching for one class on the in-memory fixture.

    Boxes go in as inclusive pixel indices (x_max - 1, y_max - 1), see the
    module docstring, so voc_eval's "+1" gives the continuous IoU.
    """
    import numpy as np

    class_recs = {}
    npos = 0
    for im in fixture["images"]:
        R = [g for g in im["ground_truth"] if g["class"] == cls]
        bbox = np.array(
            [[g["bbox"]["x_min"], g["bbox"]["y_min"], g["bbox"]["x_max"] - 1, g["bbox"]["y_max"] - 1] for g in R]
        ).reshape(-1, 4)
        difficult = np.array([False for _ in R]).astype(bool)
        det = [False] * len(R)
        npos = npos + sum(~difficult)
        class_recs[im["id"]] = {"bbox": bbox, "difficult": difficult, "det": det}

    # read dets (in the original: from the detection file, one line per box)
    image_ids = []
    confidence = []
    BB = []
    for im in fixture["images"]:
        for d in im["detections"]:
            if d["class"] != cls:
                continue
            image_ids.append(im["id"])
            confidence.append(d["score"])
            b = d["bbox"]
            BB.append([b["x_min"], b["y_min"], b["x_max"] - 1, b["y_max"] - 1])
    confidence = np.array(confidence, dtype=float)
    BB = np.array(BB, dtype=float).reshape(-1, 4)

    # sort by confidence
    sorted_ind = np.argsort(-confidence)
    BB = BB[sorted_ind, :]
    image_ids = [image_ids[x] for x in sorted_ind]

    # go down dets and mark TPs and FPs
    nd = len(image_ids)
    tp = np.zeros(nd)
    fp = np.zeros(nd)
    for d in range(nd):
        R = class_recs[image_ids[d]]
        bb = BB[d, :].astype(float)
        ovmax = -np.inf
        BBGT = R["bbox"].astype(float)

        if BBGT.size > 0:
            # compute overlaps
            # intersection
            ixmin = np.maximum(BBGT[:, 0], bb[0])
            iymin = np.maximum(BBGT[:, 1], bb[1])
            ixmax = np.minimum(BBGT[:, 2], bb[2])
            iymax = np.minimum(BBGT[:, 3], bb[3])
            iw = np.maximum(ixmax - ixmin + 1.0, 0.0)
            ih = np.maximum(iymax - iymin + 1.0, 0.0)
            inters = iw * ih

            # union
            uni = (
                (bb[2] - bb[0] + 1.0) * (bb[3] - bb[1] + 1.0)
                + (BBGT[:, 2] - BBGT[:, 0] + 1.0) * (BBGT[:, 3] - BBGT[:, 1] + 1.0)
                - inters
            )

            overlaps = inters / uni
            ovmax = np.max(overlaps)
            jmax = np.argmax(overlaps)

        if ovmax > ovthresh:
            if not R["difficult"][jmax]:
                if not R["det"][jmax]:
                    tp[d] = 1.0
                    R["det"][jmax] = 1
                else:
                    fp[d] = 1.0
        else:
            fp[d] = 1.0

    # compute precision recall
    fp = np.cumsum(fp)
    tp = np.cumsum(tp)
    rec = tp / float(npos)
    # avoid divide by zero in case the first detection matches a difficult
    # ground truth
    prec = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    ap = voc_ap(rec, prec, use_07_metric)
    return rec, prec, ap, int(npos)


# ---------------------------------------------------------------------------
# COCO
# ---------------------------------------------------------------------------


def coco_reference(fixture: dict, np, COCO, COCOeval) -> dict:
    images, annotations, results = [], [], []
    ann_id = 1  # pycocotools treats id 0 as "unmatched": ids start at 1
    for im in fixture["images"]:
        images.append({"id": im["id"], "width": im["width"], "height": im["height"]})
        for g in im["ground_truth"]:
            b = g["bbox"]
            w, h = b["x_max"] - b["x_min"], b["y_max"] - b["y_min"]
            annotations.append(
                {
                    "id": ann_id,
                    "image_id": im["id"],
                    "category_id": g["class"] + 1,
                    "bbox": [b["x_min"], b["y_min"], w, h],
                    "area": w * h,
                    "iscrowd": 0,
                }
            )
            ann_id += 1
        for d in im["detections"]:
            b = d["bbox"]
            results.append(
                {
                    "image_id": im["id"],
                    "category_id": d["class"] + 1,
                    "bbox": [b["x_min"], b["y_min"], b["x_max"] - b["x_min"], b["y_max"] - b["y_min"]],
                    "score": d["score"],
                }
            )
    gt = COCO()
    gt.dataset = {
        "images": images,
        "annotations": annotations,
        "categories": [{"id": k + 1, "name": n} for k, n in enumerate(fixture["classes"])],
    }
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        gt.createIndex()
        dt = gt.loadRes(results)
        ev = COCOeval(gt, dt, iouType="bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    p = ev.params
    prec = ev.eval["precision"]  # [T, R, K, A, M]
    a_all = 0  # areaRng "all"
    m_100 = list(p.maxDets).index(100)

    def mean_valid(x):
        x = x[x > -1]
        return float(np.mean(x)) if x.size else None

    t50 = int(np.where(p.iouThrs == 0.5)[0][0])
    t75 = int(np.where(p.iouThrs == 0.75)[0][0])
    per_class = []
    for k, name in enumerate(fixture["classes"]):
        per_class.append(
            {
                "class": name,
                "ap": mean_valid(prec[:, :, k, a_all, m_100]),
                "ap50": mean_valid(prec[t50, :, k, a_all, m_100]),
                "ap75": mean_valid(prec[t75, :, k, a_all, m_100]),
            }
        )
    return {
        "ap": float(ev.stats[0]),
        "ap50": float(ev.stats[1]),
        "ap75": float(ev.stats[2]),
        "stats": [float(s) for s in ev.stats],
        "per_class": per_class,
        "iou_thresholds": [float(t) for t in p.iouThrs],
        "recall_thresholds": [float(r) for r in p.recThrs],
        # The same as shortest round-trip strings: JSON readers that are not
        # correctly rounded (serde_json's default) may be 1 ulp off on the
        # numbers above, and the thresholds are compared bit for bit.
        "iou_thresholds_repr": [repr(float(t)) for t in p.iouThrs],
        "recall_thresholds_repr": [repr(float(r)) for r in p.recThrs],
        "max_dets": [int(m) for m in p.maxDets],
        "summary": log.getvalue().splitlines()[-12:],
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        import numpy as np
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError as e:
        print(f"metrics_reference: {e}; install with `{INSTALL_HINT}`", file=sys.stderr)
        return 3

    fixture = build_fixture(args.seed, args.random_images, np)

    voc = []
    for k, name in enumerate(fixture["classes"]):
        _, _, ap07, npos = voc_eval_class(fixture, k, 0.5, use_07_metric=True)
        rec, prec, ap, _ = voc_eval_class(fixture, k, 0.5, use_07_metric=False)
        voc.append(
            {
                "class": name,
                "gt_count": npos,
                "det_count": int(len(rec)),
                # voc_eval gives nan for a class without ground truth; such a
                # class is left out of the mean.
                "ap_voc07": float(ap07) if npos > 0 else None,
                "ap_voc": float(ap) if npos > 0 else None,
            }
        )
    valid = [r for r in voc if r["gt_count"] > 0]
    expected = {
        "description": "Reference numbers for detection_fixture.json, written by tools/metrics_reference.py.",
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "pycocotools": importlib.metadata.version("pycocotools"),
        },
        "voc": {
            "iou_threshold": 0.5,
            "per_class": voc,
            "map_voc07": float(np.mean([r["ap_voc07"] for r in valid])),
            "map_voc": float(np.mean([r["ap_voc"] for r in valid])),
        },
        "coco": coco_reference(fixture, np, COCO, COCOeval),
    }

    args.out_dir.mkdir(parents=True, exist_ok=True)
    for name, obj in (("detection_fixture.json", fixture), ("detection_expected.json", expected)):
        path = args.out_dir / name
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(obj, indent=1) + "\n")
        tmp.replace(path)
        print(f"wrote {path}")
    print(
        f"VOC mAP 11-point {expected['voc']['map_voc07']:.6f}, all-point {expected['voc']['map_voc']:.6f}; "
        f"COCO AP {expected['coco']['ap']:.6f}, AP50 {expected['coco']['ap50']:.6f}, "
        f"AP75 {expected['coco']['ap75']:.6f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
