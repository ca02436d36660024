#!/usr/bin/env python3
"""Places the shipped networks on the axes of the perception-sensitivity study.

Some perturbations are the networks' own metrics (recall, false boxes per
frame: read off the model cards). The others are not, so this script scores
the perturbed oracle with `sim eval` on the same frames as the networks, at
several levels, and finds the level at which the oracle scores what the
networks score:

- seg_boundary_px   by wall/floor pixel accuracy,
- depth_noise_rel   by depth AbsRel,
- box_jitter_px     by localisation, AP@0.75 / AP@0.5 of the litter boxes
                    (1 for exact boxes; misses and false boxes cancel out).

It prints a table and writes JSON (default docs/studies/calibration.json).

    python3 tools/calibrate_perturbations.py [--sim target/release/sim] [--data DIR]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

LEVELS = {
    "seg_boundary_px": [0, 2, 4, 8, 16, 32],
    "depth_noise_rel": [0, 0.1, 0.2, 0.4, 0.8],
    "box_jitter_px": [0, 1, 2, 5, 10],
}


def metric(report, axis):
    if axis == "seg_boundary_px":
        return report["segmentation"]["pixel_accuracy"]
    if axis == "depth_noise_rel":
        return report["depth"]["pixel_weighted"]["abs_rel"]
    if axis == "box_jitter_px":
        d = report["litter_detection"]
        return d["coco_ap75"] / d["coco_ap50"] if d["coco_ap50"] else 0.0
    raise KeyError(axis)


METRIC_NAME = {
    "seg_boundary_px": "pixel accuracy",
    "depth_noise_rel": "AbsRel",
    "box_jitter_px": "AP75 / AP50 (litter)",
}


def evaluate(sim, data, perception, out):
    subprocess.run(
        [sim, "eval", data, "--perception", perception, "--split", "test", "--out", out, "--quiet"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    with open(out) as f:
        return json.load(f)


def crossing(levels, values, target):
    """The level at which the piecewise-linear curve through (levels, values)
    first reaches `target`, or None when it never does."""
    for (l0, v0), (l1, v1) in zip(zip(levels, values), zip(levels[1:], values[1:])):
        if (v0 - target) * (v1 - target) <= 0 and v0 != v1:
            return l0 + (target - v0) / (v1 - v0) * (l1 - l0)
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim", default="target/release/sim")
    ap.add_argument("--data", default="data/calibration_320", help="dataset folder (generated when missing)")
    ap.add_argument("--spec", default="assets/datasets/calibration_320.toml")
    ap.add_argument("--out", default="docs/studies/calibration.json")
    args = ap.parse_args()
    if not os.path.exists(os.path.join(args.data, "dataset.json")):
        subprocess.run([args.sim, "dataset", args.spec, "--out", args.data, "--quiet"], check=True)
    tmp = tempfile.mkdtemp(prefix="calibrate-")
    learned = evaluate(args.sim, args.data, "learned", os.path.join(tmp, "learned.json"))
    result = {"dataset": args.spec, "frames": learned["frames"], "axes": {}}
    print(f"{learned['frames']} frames of {args.spec}")
    print(f"| perturbation | metric | shipped networks | {' | '.join('level ' + str(i) for i in range(6))} | equivalent level |")
    for axis, levels in LEVELS.items():
        values = []
        for level in levels:
            r = evaluate(args.sim, args.data, f"perturbed:{axis}={level}", os.path.join(tmp, f"{axis}_{level}.json"))
            values.append(metric(r, axis))
        target = metric(learned, axis)
        level = crossing(levels, values, target)
        result["axes"][axis] = {
            "metric": METRIC_NAME[axis],
            "networks": target,
            "levels": levels,
            "perturbed": values,
            "equivalent_level": level,
        }
        cells = " | ".join(f"{l}: {v:.3f}" for l, v in zip(levels, values))
        eq = "beyond the levels tried" if level is None else f"{level:.2f}"
        print(f"| {axis} | {METRIC_NAME[axis]} | {target:.3f} | {cells} | {eq} |")
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
    print(f"written {args.out}")


if __name__ == "__main__":
    sys.exit(main())
