#!/usr/bin/env python3
"""Markdown tables from assets/models/manifest.json (the training script's own evaluation).

    python3 tools/train/report.py [assets/models/manifest.json]
"""
import json
import os
import sys

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def pct(v):
    return "-" if v is None else f"{100 * v:.2f}"


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(REPO, "assets", "models", "manifest.json")
    man = json.load(open(path))
    ms = {m["name"]: m for m in man["models"]}
    print("| model | params | epochs (best) | train time | ONNX bytes | ORT 1-thread ms |")
    print("|---|---|---|---|---|---|")
    for m in man["models"]:
        t = m["training"]
        print(f"| {m['name']} | {m['params']:,} | {t['epochs']} ({t['best_epoch']}) | {t['seconds'] / 60:.1f} min | "
              f"{m['onnx']['bytes']:,} | {m['ort_ms_1thread']:.2f} |")
    print()
    seg = [ms[n] for n in ("wall_floor_fcn", "wall_floor_noskip", "wall_floor_fcn_doorways") if n in ms]
    if seg:
        print("Segmentation (pixel-weighted over the split, %):\n")
        print("| model | split | pixel acc | wall IoU | floor IoU | other IoU | mean IoU | mean F1 |")
        print("|---|---|---|---|---|---|---|---|")
        for m in seg:
            for s in ("test", "unseen_worlds"):
                e = m["eval"].get(s)
                if e:
                    print(f"| {m['name']} | {s} | {pct(e['pixel_acc'])} | {pct(e['wall_iou'])} | {pct(e['floor_iou'])} | "
                          f"{pct(e['iou']['other'])} | {pct(e['mean_iou'])} | {pct(e['mean_f1'])} |")
        print()
    dep = [ms[n] for n in ("depth_rgb", "depth_rgbd") if n in ms]
    if dep:
        print("Depth (valid pixels, cap 10 m, pixel-weighted):\n")
        print("| model | split | d<1.25 | d<1.25^2 | d<1.25^3 | RMS (m) | AbsRel | log10 | valid px |")
        print("|---|---|---|---|---|---|---|---|---|")
        for m in dep:
            for s in ("test", "unseen_worlds"):
                e = m["eval"].get(s)
                if e:
                    print(f"| {m['name']} | {s} | {e['d1']:.3f} | {e['d2']:.3f} | {e['d3']:.3f} | {e['rms']:.3f} | "
                          f"{e['absrel']:.3f} | {e['log10']:.3f} | {e['valid_pixels']:,} |")
        print()
    for n in ("litter_ssd", "wall_objects_ssd"):
        if n not in ms:
            continue
        m = ms[n]
        thr = m["score_threshold"]
        print(f"{n} (score threshold {thr}, IoU > 0.5; mAP = VOC all-point, %):\n")
        print("| split | mAP (score >= 0.01) | mAP (score >= thr) | mean P@thr | mean R@thr | mean F1@thr | mean F1@0.5 |")
        print("|---|---|---|---|---|---|---|")
        for s in ("test", "unseen_worlds"):
            e = m["eval"].get(s)
            if e:
                a = e["at_score_threshold"]
                print(f"| {s} | {pct(e['map_voc'])} | {pct(e['map_voc_above_score_threshold'])} | {pct(a['mean_precision'])} | "
                      f"{pct(a['mean_recall'])} | {pct(a['mean_f1'])} | {pct(e['at_0.5']['mean_f1'])} |")
        print()
        print("| class | test GT | test AP | test F1@thr | unseen GT | unseen AP | unseen F1@thr |")
        print("|---|---|---|---|---|---|---|")
        for c in m["classes"]:
            row = [c]
            for s in ("test", "unseen_worlds"):
                e = m["eval"].get(s, {}).get("per_class", {}).get(c, {})
                f = e.get(f"at_{thr:g}", {}).get("f1")
                row += [str(e.get("gt", "-")), pct(e.get("ap_voc")), pct(f)]
            print("| " + " | ".join(row) + " |")
        print()


if __name__ == "__main__":
    main()
