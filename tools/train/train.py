#!/usr/bin/env python3
"""Train, export and evaluate the learned perception networks (see CONTRACT.md).

    python3 tools/train/train.py MODEL --data DATA/train_v1 --unseen DATA/unseen_worlds --ckpt DATA/ckpt \
        --out assets/models [--epochs N] [--resume]

MODEL is one of litter, wall_objects, segmenter, segmenter_noskip, segmenter_fine, depth_rgb,
depth_rgbd (the commands that made the shipped files: tools/train/README.md).
Checkpoints (every epoch, resumable) go to <ckpt>/<MODEL>/ (default /work/data/ckpt); at the end
the best-on-validation weights are exported to ONNX, checked against PyTorch
with onnxruntime, evaluated (through onnxruntime) on the test split and on
--unseen, and recorded in <out>/manifest.json with a training-curve PNG.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
import data  # noqa: E402
import det  # noqa: E402
import models  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

# Anchors (pixels of the 160x120 input), from k-means of the training boxes
# (IoU distance) split over the levels; see README.md.
LITTER_ANCHORS = [
    {"stride": 4, "fm_h": 30, "fm_w": 40, "sizes": [[6, 4], [9, 6], [12, 8], [8, 8]]},
    {"stride": 8, "fm_h": 15, "fm_w": 20, "sizes": [[16, 10], [20, 13], [14, 14]]},
    {"stride": 16, "fm_h": 8, "fm_w": 10, "sizes": [[26, 17], [24, 24]]},
]
WALL_ANCHORS = [
    {"stride": 4, "fm_h": 30, "fm_w": 40, "sizes": [[8, 9], [7, 22], [14, 16]]},
    {"stride": 8, "fm_h": 15, "fm_w": 20, "sizes": [[25, 9], [8, 49], [15, 28], [33, 22]]},
    {"stride": 16, "fm_h": 8, "fm_w": 10, "sizes": [[17, 56], [26, 37], [49, 41], [34, 63]]},
    {"stride": 32, "fm_h": 4, "fm_w": 5, "sizes": [[20, 116], [70, 67], [50, 101], [103, 120]]},
]

# The same sizes with the stride-4 level's anchors on a grid of twice its
# density: 2 x 2 sub-positions per stride-4 cell (`subpixel`, CONTRACT.md).
# 26 % of the training set's litter boxes under 8 pixels have no anchor of
# IoU >= 0.5 on the stride-4 grid, 5 % on this one (train.py --anchors
# subpixel; onnx_init.py starts it from the shipped network).
SUBPIXEL_ANCHORS = {
    "litter_ssd": [{**LITTER_ANCHORS[0], "subpixel": 2}] + LITTER_ANCHORS[1:],
    "wall_objects_ssd": [{**WALL_ANCHORS[0], "subpixel": 2}] + WALL_ANCHORS[1:],
}

CONFIGS = {
    "segmenter": dict(file="wall_floor_fcn.onnx", name="wall_floor_fcn", task="segmenter", epochs=25, batch=16, lr=3e-3),
    # The sweeps' segmenter with stride-4 and stride-2 skips as well (not shipped; fine-tuned from the
    # shipped `wall_floor_fcn_doorways` through `onnx_init.py --fine-skips`).
    "segmenter_fine": dict(file="wall_floor_fcn_doorways.onnx", name="wall_floor_fcn_doorways", task="segmenter", epochs=25, batch=16, lr=3e-3),
    "segmenter_noskip": dict(file="wall_floor_noskip.onnx", name="wall_floor_noskip", task="segmenter", epochs=25, batch=16, lr=3e-3),
    "litter": dict(file="litter_ssd.onnx", name="litter_ssd", task="litter_detector", epochs=30, batch=32, lr=3e-3),
    "wall_objects": dict(file="wall_objects_ssd.onnx", name="wall_objects_ssd", task="wall_object_detector", epochs=30, batch=32, lr=3e-3),
    "depth_rgb": dict(file="depth_rgb.onnx", name="depth_rgb", task="depth", epochs=22, batch=16, lr=3e-3),
    "depth_rgbd": dict(file="depth_rgbd.onnx", name="depth_rgbd", task="depth", epochs=22, batch=16, lr=3e-3),
}


# Where the networks train: `--device` (auto: CUDA when torch sees a GPU, else
# the CPU). Batches are built on the CPU with numpy and moved there; exports
# and evaluations under ONNX Runtime run on the CPU either way.
DEVICE = torch.device("cpu")


def dev(a):
    """A numpy array as a tensor on DEVICE."""
    return torch.from_numpy(np.ascontiguousarray(a)).to(DEVICE)


def to_cpu(out):
    """A network's output (a tensor or a tuple of them) back on the CPU."""
    return tuple(o.cpu() for o in out) if isinstance(out, (tuple, list)) else out.cpu()


# ---------------------------------------------------------------- inputs
def make_input(split, idx, flips, in_ch):
    """uint8 frames -> float32 NCHW in 0..1 (+ Delta channel), flipped where flips[i]."""
    rgb = split.rgb[idx]
    prev = split.prev[idx] if in_ch == 4 else None
    if flips is not None and flips.any():
        rgb = rgb.copy()
        rgb[flips] = rgb[flips][:, :, ::-1]
        if prev is not None:
            prev = prev.copy()
            prev[flips] = prev[flips][:, :, ::-1]
    x = rgb.astype(np.float32).transpose(0, 3, 1, 2) / 255.0
    if in_ch == 4:
        x = np.concatenate([x, data.delta_channel(rgb, prev)[:, None]], 1)
    return np.ascontiguousarray(x)


def color_augment(x, rng):
    """Random channel offsets, gain and Gaussian noise on the RGB channels (sweeping paper)."""
    b = x.shape[0]
    gain = rng.uniform(0.8, 1.2, (b, 1, 1, 1)).astype(np.float32)
    offset = rng.uniform(-0.06, 0.06, (b, 3, 1, 1)).astype(np.float32)
    sigma = (rng.uniform(0, 0.03, (b, 1, 1, 1)) * (rng.random((b, 1, 1, 1)) < 0.5)).astype(np.float32)
    noise = rng.standard_normal((b, 3) + x.shape[2:]).astype(np.float32) * sigma
    x[:, :3] = np.clip(x[:, :3] * gain + offset + noise, 0.0, 1.0)
    return x


def flip_boxes(b, width=160):
    b = b.copy()
    x0 = width - b[:, 2]
    x1 = width - b[:, 0]
    b[:, 0], b[:, 2] = x0, x1
    return b


# ---------------------------------------------------------------- tasks
class Task:
    in_ch = 3
    output_names = None
    metric_key = None  # maximised
    loss_keys = ["loss"]
    curve_metrics = []

    def __init__(self, args, cfg):
        self.args = args
        self.cfg = cfg

    def epoch_samples(self, train, epoch, rng):
        """(indices, forced_flip or None) for one epoch, already in training order."""
        idx = rng.permutation(len(train))
        return idx, rng.random(len(idx)) < 0.5

    def predict_torch(self, model, split, bs=50):
        model.eval()
        outs = []
        with torch.no_grad():
            for s in range(0, len(split), bs):
                idx = np.arange(s, min(s + bs, len(split)))
                outs.append(to_cpu(self.forward_eval(model, dev(make_input(split, idx, None, self.in_ch)))))
        return outs

    def forward_eval(self, model, x):
        return model(x)


class SegTask(Task):
    output_names = ["logits"]
    metric_key = "val_miou"
    curve_metrics = ["val_pixel_acc", "val_wall_iou", "val_floor_iou", "val_miou"]

    def build(self):
        return models.Segmenter(skip=self.args.model != "segmenter_noskip",
                                fine_skips=self.args.model == "segmenter_fine")

    def step(self, model, train, idx, flips, rng):
        x = color_augment(make_input(train, idx, flips, 3), rng)
        y = train.seg[idx].copy()
        y[flips] = y[flips][:, :, ::-1]
        logits = model(dev(x))
        target = dev(y.astype(np.int64))
        a = self.args
        if a.other_weight == 1.0 and a.base_weight == 1.0 and a.thin_weight == 1.0:
            loss = F.cross_entropy(logits, target)
        else:
            loss = F.cross_entropy(logits, target, reduction="none")
            w = np.ones(y.shape, np.float32)
            other = y == 0
            w[other] = a.other_weight
            w[other & data.floor_below(y)] *= a.base_weight
            if a.thin_weight != 1.0:
                w[data.thin_runs(other)] *= a.thin_weight
            wt = dev(w)
            loss = (loss * wt).sum() / wt.sum()
        return loss, {"loss": loss.item()}

    @staticmethod
    def metrics_from_confusion(cm):
        tp = np.diag(cm).astype(np.float64)
        fp = cm.sum(0) - tp
        fn = cm.sum(1) - tp
        iou = tp / np.maximum(tp + fp + fn, 1)
        f1 = 2 * tp / np.maximum(2 * tp + fp + fn, 1)
        present = (cm.sum(0) + cm.sum(1)) > 0
        return {"pixel_acc": float(tp.sum() / cm.sum()),
                "iou": {c: float(v) for c, v in zip(data.SEG_CLASSES, iou)},
                "f1": {c: float(v) for c, v in zip(data.SEG_CLASSES, f1)},
                "wall_iou": float(iou[1]), "floor_iou": float(iou[2]),
                "mean_iou": float(iou[present].mean()), "mean_f1": float(f1[present].mean()),
                "pixels": int(cm.sum()), "confusion": cm.tolist()}

    def confusion(self, preds, split):
        cm = np.zeros((3, 3), np.int64)
        for i in range(len(split)):
            cm += np.bincount(split.seg[i].ravel().astype(np.int64) * 3 + preds[i].ravel(), minlength=9).reshape(3, 3)
        return cm

    def evaluate_val(self, model, val):
        preds = np.concatenate([o.argmax(1).numpy() for o in self.predict_torch(model, val)])
        m = self.metrics_from_confusion(self.confusion(preds, val))
        return {"val_pixel_acc": m["pixel_acc"], "val_wall_iou": m["wall_iou"],
                "val_floor_iou": m["floor_iou"], "val_miou": m["mean_iou"]}

    def evaluate_onnx(self, sess, split):
        preds = []
        for i in range(len(split)):
            x = make_input(split, np.array([i]), None, 3)
            preds.append(sess.run(None, {"image": x})[0][0].argmax(0))
        return self.metrics_from_confusion(self.confusion(preds, split))


class DepthTask(Task):
    output_names = ["depth"]
    metric_key = "val_d1"
    loss_keys = ["loss", "l1_log", "grad"]
    curve_metrics = ["val_d1", "val_absrel", "val_rms"]
    CAP = 10.0

    def __init__(self, args, cfg):
        super().__init__(args, cfg)
        self.in_ch = 4 if args.model == "depth_rgbd" else 3

    def build(self):
        return models.DepthNet(self.in_ch)

    def step(self, model, train, idx, flips, rng):
        x = make_input(train, idx, flips, self.in_ch)
        x = color_augment(x, rng)
        g = train.depth[idx].astype(np.float32) / 1000.0
        g[flips] = g[flips][:, :, ::-1]
        g = dev(g)[:, None]
        valid = (g > 0) & (g <= self.CAP)
        logp = torch.clamp(model.log_depth(dev(x)), -3.0, 2.5)
        d = logp - torch.log(g.clamp(min=1e-3))
        vf = valid.float()
        l1 = (d.abs() * vf).sum() / vf.sum().clamp(min=1)
        vx = vf[..., 1:] * vf[..., :-1]
        vy = vf[..., 1:, :] * vf[..., :-1, :]
        gx = ((d[..., 1:] - d[..., :-1]).abs() * vx).sum() / vx.sum().clamp(min=1)
        gy = ((d[..., 1:, :] - d[..., :-1, :]).abs() * vy).sum() / vy.sum().clamp(min=1)
        grad = gx + gy
        loss = l1 + 0.5 * grad
        return loss, {"loss": loss.item(), "l1_log": l1.item(), "grad": grad.item()}

    class Acc:
        def __init__(self, cap):
            self.cap = cap
            self.n = 0
            self.s = {k: 0.0 for k in ["d1", "d2", "d3", "absrel", "sqrel", "se", "selog", "log10"]}

        def add(self, gt_m, pred_m):
            v = (gt_m > 0) & (gt_m <= self.cap) & np.isfinite(gt_m)
            g = gt_m[v].astype(np.float64)
            p = np.nan_to_num(pred_m[v].astype(np.float64), nan=1e-3, posinf=self.cap).clip(1e-3, self.cap)
            r = np.maximum(g / p, p / g)
            self.n += g.size
            self.s["d1"] += (r < 1.25).sum()
            self.s["d2"] += (r < 1.25 ** 2).sum()
            self.s["d3"] += (r < 1.25 ** 3).sum()
            self.s["absrel"] += (np.abs(g - p) / g).sum()
            self.s["sqrel"] += ((g - p) ** 2 / g).sum()
            self.s["se"] += ((g - p) ** 2).sum()
            self.s["selog"] += ((np.log(g) - np.log(p)) ** 2).sum()
            self.s["log10"] += np.abs(np.log10(g) - np.log10(p)).sum()

        def report(self):
            n = max(self.n, 1)
            return {"d1": self.s["d1"] / n, "d2": self.s["d2"] / n, "d3": self.s["d3"] / n,
                    "rms": float(np.sqrt(self.s["se"] / n)), "absrel": self.s["absrel"] / n,
                    "sqrel": self.s["sqrel"] / n, "rmslog": float(np.sqrt(self.s["selog"] / n)),
                    "log10": self.s["log10"] / n, "valid_pixels": int(self.n), "cap_m": self.cap,
                    "accumulation": "pixel_weighted"}

    def evaluate_val(self, model, val):
        acc = self.Acc(self.CAP)
        outs = np.concatenate([o.numpy()[:, 0] for o in self.predict_torch(model, val)])
        for i in range(len(val)):
            acc.add(val.depth[i].astype(np.float32) / 1000.0, outs[i])
        r = acc.report()
        return {"val_d1": r["d1"], "val_absrel": r["absrel"], "val_rms": r["rms"]}

    def evaluate_onnx(self, sess, split):
        acc = self.Acc(self.CAP)
        for i in range(len(split)):
            x = make_input(split, np.array([i]), None, self.in_ch)
            acc.add(split.depth[i].astype(np.float32) / 1000.0, sess.run(None, {"image": x})[0][0, 0])
        return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in acc.report().items()}


class DetTask(Task):
    output_names = ["cls_logits", "box_deltas"]
    loss_keys = ["loss", "cls", "loc"]

    def __init__(self, args, cfg):
        super().__init__(args, cfg)
        if args.model == "litter":
            self.classes, self.anchors, self.attr = data.LITTER_CLASSES, LITTER_ANCHORS, "litter"
            self.metric_key = "val_map"
            self.curve_metrics = ["val_map", "val_mean_f1"]
            self.max_extra = 2
        else:
            self.classes, self.anchors, self.attr = data.WALL_CLASSES, WALL_ANCHORS, "wall"
            self.metric_key = "val_mean_f1"
            self.curve_metrics = ["val_map", "val_mean_f1"]
            self.max_extra = 3
        if getattr(args, "anchors", "shipped") == "subpixel":
            self.anchors = SUBPIXEL_ANCHORS[cfg["name"]]
        ab = models.anchor_boxes(self.anchors)
        self.anchors_cxcywh = ab
        self.anchors_xyxy = det.cxcywh_to_xyxy(ab)
        self.anchors_np = ab.numpy().astype(np.float64)
        self.score_threshold = None

    def build(self):
        return models.SSD(len(self.classes), self.anchors)

    def balance_plan(self, train):
        """Extra copies per frame for class balancing: frames holding a rarer class are
        repeated (the first repeat horizontally flipped, as the sweeping paper did with its
        peel class), so each class' box count approaches the most common one's (repeats
        per frame capped; repeat factor sqrt for very rare classes)."""
        boxes = getattr(train, self.attr)
        counts = np.zeros(len(self.classes))
        for b in boxes:
            for c in b[:, 4].astype(int):
                counts[c] += 1
        top = counts.max()
        factor = np.where(counts > 0, top / np.maximum(counts, 1), 1.0)
        factor = np.where(factor > 2.5, np.sqrt(factor * 2.5), factor)  # tame huge factors
        extra = np.zeros(len(boxes), int)
        for i, b in enumerate(boxes):
            if len(b):
                f = max(factor[int(c)] for c in b[:, 4])
                extra[i] = min(self.max_extra, int(round(f - 1)))
        return counts, factor, extra

    def epoch_samples(self, train, epoch, rng):
        if not hasattr(self, "_extra"):
            counts, factor, self._extra = self.balance_plan(train)
            eff = np.zeros(len(self.classes))
            for b, e in zip(getattr(train, self.attr), self._extra):
                for c in b[:, 4].astype(int):
                    eff[c] += 1 + e
            print(f"class balance: boxes {counts.astype(int).tolist()} factor {np.round(factor, 2).tolist()} "
                  f"extra frames {int(self._extra.sum())} -> effective boxes {eff.astype(int).tolist()}", flush=True)
        base = np.arange(len(train))
        flips = rng.random(len(train)) < 0.5
        ex_idx, ex_flip = [], []
        for i in np.nonzero(self._extra)[0]:
            for k in range(self._extra[i]):
                ex_idx.append(i)
                ex_flip.append(True if k == 0 else bool(rng.random() < 0.5))
        idx = np.concatenate([base, np.array(ex_idx, int)])
        fl = np.concatenate([flips, np.array(ex_flip, bool)])
        perm = rng.permutation(len(idx))
        return idx[perm], fl[perm]

    def step(self, model, train, idx, flips, rng):
        x = color_augment(make_input(train, idx, flips, 3), rng)
        boxes = getattr(train, self.attr)
        gts = []
        for i, f in zip(idx, flips):
            b = boxes[i]
            gts.append(torch.from_numpy(flip_boxes(b) if f and len(b) else b))
        labels, targets = det.match(self.anchors_cxcywh, self.anchors_xyxy, gts)
        labels, targets = labels.to(DEVICE), targets.to(DEVICE)
        cls, box = model(dev(x))
        lc, ll = det.ssd_loss(cls, box, labels, targets)
        loss = lc + ll
        return loss, {"loss": loss.item(), "cls": lc.item(), "loc": ll.item()}

    def detections(self, outs_cls, outs_box, thr):
        return [det.postprocess(c, b, self.anchors_np, thr) for c, b in zip(outs_cls, outs_box)]

    def gts(self, split):
        return getattr(split, self.attr)

    def evaluate_val(self, model, val):
        outs = self.predict_torch(model, val)
        cls = np.concatenate([o[0].numpy() for o in outs]).astype(np.float64)
        box = np.concatenate([o[1].numpy() for o in outs]).astype(np.float64)
        dets = self.detections(cls, box, 0.05)
        thrs = (0.3, 0.4, 0.5, 0.6)
        r = det.evaluate(dets, self.gts(val), self.classes, thrs)
        best_f1 = max(r["at_threshold"][f"{t:g}"]["mean_f1"] for t in thrs)
        return {"val_map": r["map_voc"], "val_mean_f1": best_f1,
                **{f"val_f1@{t:g}": r["at_threshold"][f"{t:g}"]["mean_f1"] for t in thrs}}

    def onnx_raw(self, sess, split):
        cls, box = [], []
        for i in range(len(split)):
            x = make_input(split, np.array([i]), None, 3)
            c, b = sess.run(None, {"image": x})
            cls.append(c[0].astype(np.float64))
            box.append(b[0].astype(np.float64))
        return cls, box

    def choose_threshold(self, sess, val):
        """Score threshold maximising the mean F1 on the validation split (0.05 grid)."""
        cls, box = self.onnx_raw(sess, val)
        dets = self.detections(cls, box, 0.01)
        thrs = tuple(np.round(np.arange(0.2, 0.851, 0.05), 2))
        r = det.evaluate(dets, self.gts(val), self.classes, thrs)
        f1s = {t: r["at_threshold"][f"{t:g}"]["mean_f1"] for t in thrs}
        best = max(thrs, key=lambda t: (round(f1s[t], 4), -abs(t - 0.5)))
        return float(best), {f"{t:g}": round(v, 4) for t, v in f1s.items()}

    def evaluate_onnx(self, sess, split):
        cls, box = self.onnx_raw(sess, split)
        dets = self.detections(cls, box, 0.01)
        thr = self.score_threshold
        thrs = sorted({thr, 0.5})
        full = det.evaluate(dets, self.gts(split), self.classes, thrs)
        cut = det.evaluate(det.filter_threshold(dets, thr), self.gts(split), self.classes, ())
        out = {
            "frames": len(split),
            "map_voc": full["map_voc"], "map_voc07": full["map_voc07"],
            "map_voc_above_score_threshold": cut["map_voc"],
            "map_voc07_above_score_threshold": cut["map_voc07"],
            "score_threshold": thr,
            "at_score_threshold": full["at_threshold"][f"{thr:g}"],
            "at_0.5": full["at_threshold"]["0.5"],
            "per_class": {c: {"gt": v["gt"], "ap_voc": v.get("ap_voc"),
                              "ap_voc_above_score_threshold": cut["classes"][c].get("ap_voc"),
                              **{k: v[k] for k in v if k.startswith("at_")}} for c, v in full["classes"].items()},
            "notes": "Python VOC evaluation (IoU > 0.5 continuous, all-point AP); candidates at score >= 0.01 "
                     "for map_voc, at score >= score_threshold for *_above_score_threshold; boxes clipped to the image; "
                     "class-wise NMS 0.45, 100 detections per frame",
        }
        return out


def make_task(args):
    cfg = CONFIGS[args.model]
    if args.model.startswith("segmenter"):
        return SegTask(args, cfg)
    if args.model.startswith("depth"):
        return DepthTask(args, cfg)
    return DetTask(args, cfg)


# ---------------------------------------------------------------- training loop
def train(args, task, train_split, val_split):
    cfg = task.cfg
    ckdir = os.path.join(args.ckpt, args.model)
    last_path = os.path.join(ckdir, "last.pt")
    best_path = os.path.join(ckdir, "best.pt")
    common.seed_all(args.seed)
    model = task.build().to(DEVICE)
    lr = args.lr or cfg["lr"]
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=args.wd)
    start_epoch, best, best_epoch, history, seconds, restarts = 0, -np.inf, -1, [], 0.0, []
    init_val = None
    resuming = args.resume and os.path.exists(last_path)
    if args.init and not resuming:
        # Fine-tuning: the weights of another run, a fresh optimiser and schedule.
        model.load_state_dict(torch.load(args.init, weights_only=False, map_location="cpu")["model"])
        init_val = task.evaluate_val(model, val_split)
        print(f"initialised from {args.init}: " + " ".join(f"{k} {v:.4f}" for k, v in init_val.items()), flush=True)
    if resuming:
        ck = torch.load(last_path, weights_only=False, map_location="cpu")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        common.set_rng_state(ck["rng"])
        start_epoch, best, best_epoch = ck["epoch"], ck["best"], ck["best_epoch"]
        history, seconds = ck["history"], ck["seconds"]
        restarts = list(ck.get("restarts", []))
        init_val = ck.get("init_val")
        total_before = ck.get("epochs_total")
        if args.epochs and total_before and args.epochs != total_before:
            # A warm restart: the cosine now spans the new total from where it stopped.
            restarts.append({"after_epoch": start_epoch, "epochs_total_before": total_before,
                             "epochs_total_after": args.epochs})
        print(f"resumed from {last_path}: {start_epoch} epochs done, best {task.metric_key}={best:.4f} "
              f"(epoch {best_epoch}), {seconds:.0f} s so far", flush=True)
    elif args.resume:
        print(f"--resume: no checkpoint at {last_path}, starting from scratch", flush=True)
    epochs = args.epochs or cfg["epochs"]
    bs = cfg["batch"]
    print(f"{args.model}: {models.count_params(model)} params, {epochs} epochs, batch {bs}, lr {lr}", flush=True)
    for epoch in range(start_epoch, epochs):
        if args.patience and best_epoch >= 0 and epoch - 1 - best_epoch >= args.patience:
            print(f"early stop: no improvement of {task.metric_key} for {args.patience} epochs", flush=True)
            break
        t0 = time.time()
        rng = np.random.default_rng([args.seed, epoch])
        torch.manual_seed(args.seed * 1000 + epoch)
        idx, flips = task.epoch_samples(train_split, epoch, rng)
        nb = len(idx) // bs
        model.train()
        if args.freeze_bn:
            # Fine-tuning an import of folded weights (onnx_init.py): the batch
            # normalisations are identities plus a bias and must stay so.
            for m in model.modules():
                if isinstance(m, torch.nn.BatchNorm2d):
                    m.eval()
        sums, n = {}, 0
        probe = {}  # --threads auto: time 1 and 2 threads on a few steps, keep the faster for the epoch
        for b in range(nb):
            if args.threads == "auto" and DEVICE.type == "cpu":
                if b in (0, 12):
                    torch.set_num_threads(2 if b == 0 else 1)
                    tp = time.time()
                if b in (2, 14):
                    tp = time.time()  # first steps after a switch are warm-up
                if b in (11, 23):
                    probe[torch.get_num_threads()] = time.time() - tp
                if b == 24:
                    torch.set_num_threads(min(probe, key=probe.get))
                    print(f"  threads: 10 steps took {probe[1]:.2f}s with 1, {probe[2]:.2f}s with 2 -> {torch.get_num_threads()}", flush=True)
            ef = epoch + b / nb
            for g in opt.param_groups:
                g["lr"] = common.lr_at(ef, epochs, lr)
            sl = slice(b * bs, (b + 1) * bs)
            loss, logs = task.step(model, train_split, idx[sl], flips[sl], rng)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            for k, v in logs.items():
                sums[k] = sums.get(k, 0.0) + v
            n += 1
            if b % 50 == 0:
                el = time.time() - t0
                print(f"  epoch {epoch + 1} step {b}/{nb} " + " ".join(f"{k} {v / n:.4f}" for k, v in sums.items())
                      + f" lr {opt.param_groups[0]['lr']:.2e} {el:.0f}s", flush=True)
        t_train = time.time() - t0
        val = task.evaluate_val(model, val_split)
        dt = time.time() - t0
        seconds += dt
        rec = {"epoch": epoch + 1, **{k: v / max(n, 1) for k, v in sums.items()}, **val,
               "lr": opt.param_groups[0]["lr"], "seconds": dt, "train_seconds": t_train}
        history.append(rec)
        improved = val[task.metric_key] > best
        if improved:
            best, best_epoch = val[task.metric_key], epoch
            common.atomic_save({"model": model.state_dict(), "epoch": epoch + 1, "metric": best}, best_path)
        common.atomic_save({"model": model.state_dict(), "opt": opt.state_dict(), "epoch": epoch + 1,
                            "rng": common.rng_state(), "best": best, "best_epoch": best_epoch,
                            "history": history, "seconds": seconds, "epochs_total": epochs,
                            "restarts": restarts, "init_val": init_val}, last_path)
        print(f"epoch {epoch + 1}/{epochs} " + " ".join(f"{k} {v:.4f}" for k, v in rec.items()
                                                       if k not in ("epoch",) and isinstance(v, float))
              + (" *best*" if improved else ""), flush=True)
        common.plot_curves(os.path.join(args.out, f"{args.model}_curves.png"), f"{args.model} ({cfg['name']})",
                           history, task.loss_keys, task.curve_metrics)
    return model, history, seconds, best_epoch


def dataset_entry(root):
    """The manifest's record of a dataset folder: its spec file, seed, training frames and path."""
    spec = data.dataset_spec(root)
    return {"spec": f"assets/datasets/{spec['name']}.toml", "seed": spec["spec"]["seed"],
            "train_frames": spec["frames_per_split"].get("train"), "folder": os.path.basename(os.path.normpath(root))}


def finish(args, task, history, seconds, best_epoch, val_split):
    """Export the best weights, check with onnxruntime, evaluate test + unseen, update the manifest."""
    cfg = task.cfg
    best_path = os.path.join(args.ckpt, args.model, "best.pt")
    last_path = os.path.join(args.ckpt, args.model, "last.pt")
    model = task.build()
    ck = torch.load(best_path, weights_only=False, map_location="cpu")
    model.load_state_dict(ck["model"])
    model.eval()
    lk = torch.load(last_path, weights_only=False, map_location="cpu") if os.path.exists(last_path) else {}
    if not history and lk:
        history, seconds, best_epoch = lk["history"], lk["seconds"], lk["best_epoch"]
    # Warm restarts, as the last checkpoint of this run recorded them.
    restarts = lk.get("restarts", [])
    test = data.subset(data.Split(args.data, "test"), args.limit)
    sample = make_input(test, np.arange(8), None, task.in_ch)
    onnx_path = os.path.join(args.out, cfg["file"])
    chk = common.export_onnx(model, task.in_ch, onnx_path, task.output_names, sample)
    print(f"exported {onnx_path}: {chk['bytes']} bytes, max |torch - ort| {chk['max_abs_diff']}, "
          f"ort 1 thread {chk['ort_ms_1thread']} ms, ops {chk['ops']}", flush=True)
    sess = common.ort_session(onnx_path, threads=1)
    entry = {"name": cfg["name"], "file": cfg["file"], "sha256": common.sha256(onnx_path), "task": cfg["task"],
             "input": {"name": "image", "shape": [1, task.in_ch, 120, 160]},
             "outputs": task.output_names}
    if isinstance(task, SegTask):
        entry["classes"] = data.SEG_CLASSES
        entry["architecture"] = ("FCN8-like: MobileNet-style depthwise-separable encoder to stride 32, ConvTranspose "
                                 "decoder fusing stride-16 and stride-8 features (1x1 projections, added), ConvTranspose x8 to full size"
                                 if args.model == "segmenter" else
                                 "wall_floor_fcn's network with stride-4 and stride-2 skips as well (1x1 projections added after the "
                                 "decoder's x2 upsamplings to those strides; FCN2-like)"
                                 if args.model == "segmenter_fine" else
                                 "same encoder/decoder as wall_floor_fcn without the stride-16/stride-8 skip fusions (FCN32-like)")
    elif isinstance(task, DepthTask):
        entry["units"] = "metres"
        entry["input_channels"] = (["R", "G", "B", "Delta"] if task.in_ch == 4 else ["R", "G", "B"])
        entry["architecture"] = ("U-Net-style: depthwise-separable encoder to stride 32, ConvTranspose decoder with additive "
                                 "skips at strides 16/8/4/2, output exp(clamp(log-depth, -3, 2.5))")
    else:
        entry["classes"] = task.classes
        entry["anchors"] = task.anchors
        thr, f1s = task.choose_threshold(sess, val_split)
        task.score_threshold = thr
        entry["score_threshold"] = thr
        entry["score_threshold_choice"] = {"rule": "maximises mean F1 on the val split", "val_mean_f1": f1s}
        entry["postprocess"] = {"variances": [0.1, 0.2], "nms_iou": det.NMS_IOU, "max_detections": det.MAX_DETS,
                                "clip_to_image": True}
        entry["architecture"] = ("SSD: MobileNet-style depthwise-separable backbone (strides 2-32), FPN-lite top-down "
                                 "ConvTranspose fusion, dw3x3+1x1 heads on strides " +
                                 "/".join(str(a["stride"]) for a in task.anchors))
    entry["params"] = models.count_params(model)
    entry["dataset"] = dataset_entry(args.data)
    if args.extra_train:
        extra = [dataset_entry(d) for d in args.extra_train]
        entry["dataset"]["extra_train"] = extra
        entry["dataset"]["train_frames_total"] = entry["dataset"]["train_frames"] + sum(
            e["train_frames"] or 0 for e in extra)
    epochs_run = len(history)
    base = f"python3 tools/train/train.py {args.model} --data {args.data} --out {args.out}"
    base += "".join(f" --extra-train {d}" for d in args.extra_train)
    if args.init:
        base += f" --init {args.init}"
    if args.lr:
        base += f" --lr {args.lr:g}"
    if args.anchors != "shipped":
        base += f" --anchors {args.anchors}"
    if args.freeze_bn:
        base += " --freeze-bn"
    if args.other_weight != 1.0:
        base += f" --other-weight {args.other_weight:g}"
    if args.base_weight != 1.0:
        base += f" --base-weight {args.base_weight:g}"
    if args.thin_weight != 1.0:
        base += f" --thin-weight {args.thin_weight:g}"
    if restarts:
        # Reproduce the first schedule, then each warm restart in turn (exact
        # when the first schedule ran to its end before the restart).
        cmd = base + f" --epochs {restarts[0]['epochs_total_before']}"
        for r in restarts:
            cmd += f" && {base} --resume --epochs {r['epochs_total_after']}"
    else:
        cmd = base + (f" --epochs {args.epochs}" if args.epochs else "")
    entry["training"] = {"command": cmd, "epochs": epochs_run, "best_epoch": best_epoch + 1, "seed": args.seed,
                         "seconds": round(seconds, 1), "batch": cfg["batch"], "lr": args.lr or cfg["lr"], "optimizer": "AdamW",
                         "weight_decay": args.wd,
                         "schedule": "1 epoch warm-up, cosine" + "".join(
                             f"; warm restart after epoch {r['after_epoch']}: the cosine re-spans "
                             f"{r['epochs_total_after']} epochs instead of {r['epochs_total_before']}" for r in restarts),
                         "hardware": hardware(args),
                         "init_val": lk.get("init_val"),
                         "final_val": {k: v for k, v in history[-1].items() if k.startswith("val_")} if history else {},
                         "best_val": {k: v for k, v in history[best_epoch].items() if k.startswith("val_")} if history else {}}
    entry["onnx"] = {"opset": 17, "bytes": chk["bytes"], "max_abs_diff_vs_torch": chk["max_abs_diff"], "ops": chk["ops"],
                     "rewrite": chk["rewrite"]}
    entry["ort_ms_1thread"] = chk["ort_ms_1thread"]
    entry["ort_ms_1thread_p90"] = chk["ort_ms_1thread_p90"]
    t0 = time.time()
    ev = {"split": "test", "source": "tools/train/train.py (onnxruntime, Python metrics)"}
    ev["test"] = task.evaluate_onnx(sess, test)
    if args.unseen and os.path.exists(os.path.join(args.unseen, "test", "rgb")):
        un = data.subset(data.Split(args.unseen, "test"), args.limit)
        ev["unseen_worlds"] = task.evaluate_onnx(sess, un)
        ev["unseen_worlds_folder"] = os.path.basename(os.path.normpath(args.unseen))
    print(f"evaluation took {time.time() - t0:.0f} s", flush=True)
    entry["eval"] = ev
    common.update_manifest(args.out, entry)
    print(json.dumps({k: entry[k] for k in ("name", "params", "ort_ms_1thread")}, indent=None), flush=True)
    print(json.dumps(summary(entry), indent=1), flush=True)
    if history:
        common.plot_curves(os.path.join(args.out, f"{args.model}_curves.png"), f"{args.model} ({cfg['name']})",
                           history, task.loss_keys, task.curve_metrics)


def hardware(args):
    """What the manifest records the run trained on."""
    if DEVICE.type == "cuda":
        return f"CUDA: {torch.cuda.get_device_name(0)}"
    return "2 CPU cores shared with cargo builds; torch threads " + str(args.threads) + " (auto: per epoch the faster of 1 and 2)"


def summary(entry):
    out = {}
    for split in ("test", "unseen_worlds"):
        e = entry["eval"].get(split)
        if not e:
            continue
        if entry["task"] == "segmenter":
            out[split] = {k: round(e[k], 4) for k in ("pixel_acc", "wall_iou", "floor_iou", "mean_iou", "mean_f1")}
        elif entry["task"] == "depth":
            out[split] = {k: (round(e[k], 4) if isinstance(e[k], float) else e[k])
                          for k in ("d1", "d2", "d3", "rms", "absrel", "log10", "valid_pixels")}
        else:
            out[split] = {"map_voc": round(e["map_voc"], 4),
                          "map_above_thr": round(e["map_voc_above_score_threshold"], 4),
                          "mean_f1@thr": round(e["at_score_threshold"]["mean_f1"], 4),
                          "mean_f1@0.5": round(e["at_0.5"]["mean_f1"], 4)}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", choices=sorted(CONFIGS))
    ap.add_argument("--data", default="/work/data/train_v1")
    ap.add_argument("--out", default=os.path.join(REPO, "assets", "models"))
    ap.add_argument("--unseen", default="/work/data/unseen_worlds", help="held-out dataset (test split) to evaluate on")
    ap.add_argument("--ckpt", default="/work/data/ckpt")
    ap.add_argument("--epochs", type=int, default=None, help="total epochs (the LR schedule spans them)")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--extra-train", action="append", default=[], metavar="DIR",
                    help="another dataset whose train split joins --data's (repeatable); val and test stay --data's")
    ap.add_argument("--init", default=None, metavar="CKPT",
                    help="start from this checkpoint's weights (fine-tuning; fresh optimiser and schedule)")
    ap.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the model's)")
    ap.add_argument("--anchors", default="shipped", choices=["shipped", "subpixel"],
                    help="detectors: the anchor table (subpixel: 2 x 2 anchor sub-positions per cell of the stride-4 level)")
    ap.add_argument("--freeze-bn", action="store_true",
                    help="keep batch normalisation in eval mode while training (for --init from onnx_init.py)")
    ap.add_argument("--other-weight", type=float, default=1.0,
                    help="segmenters: loss weight of pixels labelled other (obstacles, litter) against wall and floor")
    ap.add_argument("--thin-weight", type=float, default=1.0,
                    help="segmenters: pixels labelled other in a horizontal run of at most 4 such pixels (legs, posts) "
                         "count this many times more in the loss")
    ap.add_argument("--base-weight", type=float, default=1.0,
                    help="segmenters: further loss weight of other pixels with floor in the two rows below (obstacle bases)")
    ap.add_argument("--export-only", action="store_true", help="skip training: export/evaluate the best checkpoint")
    ap.add_argument("--patience", type=int, default=8, help="stop after this many epochs without val improvement (0: never)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wd", type=float, default=1e-4)
    ap.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"],
                    help="where to train (auto: CUDA when torch sees a GPU, else the CPU); export and ONNX Runtime "
                         "evaluation run on the CPU either way")
    ap.add_argument("--threads", default="auto", help="torch threads: 1, 2 or auto (per epoch, the faster of 1 and 2)")
    ap.add_argument("--limit", type=int, default=None, help=argparse.SUPPRESS)  # debugging: first N frames per split
    args = ap.parse_args()
    global DEVICE
    cuda = torch.cuda.is_available()
    if args.device == "cuda" and not cuda:
        raise SystemExit("--device cuda: torch sees no GPU (torch.cuda.is_available() is False); "
                         "PyPI's torch is the CUDA build, so check the driver (nvidia-smi)")
    DEVICE = torch.device("cuda" if args.device == "cuda" or (args.device == "auto" and cuda) else "cpu")
    print(f"training on {hardware(args)}", flush=True)
    torch.set_num_threads(2 if args.threads == "auto" else int(args.threads))
    os.makedirs(args.out, exist_ok=True)
    task = make_task(args)
    val_split = data.subset(data.Split(args.data, "val"), args.limit)
    history, seconds, best_epoch = [], 0.0, -1
    if not args.export_only:
        train_split = data.concat(data.subset(data.Split(args.data, "train"), args.limit),
                                  [data.subset(data.Split(d, "train"), args.limit) for d in args.extra_train])
        _, history, seconds, best_epoch = train(args, task, train_split, val_split)
        del train_split
    finish(args, task, history, seconds, best_epoch, val_split)


if __name__ == "__main__":
    main()
