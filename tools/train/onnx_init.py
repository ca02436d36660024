#!/usr/bin/env python3
"""A fine-tuning checkpoint from a shipped ONNX network, when its .pt is gone.

    python3 tools/train/onnx_init.py --model litter_ssd --out CKPT.pt [--anchors subpixel]
    python3 tools/train/onnx_init.py --model wall_floor_fcn_doorways --out CKPT.pt

Any shipped network can be imported: the two detectors, the segmenters and
the depth networks.

The exported files fold each BatchNormalization into the Conv before it, so
the weights cannot be put back into `models.SSD` as they were trained. This
builds the same network, gives every Conv the folded weight and bias, and
turns the BatchNormalization after it into the identity plus that bias
(weight 1, running mean 0, running variance 1 - eps). In eval mode that is the
shipped function exactly (checked against ONNX Runtime on real frames before
anything is written); train with `train.py --freeze-bn` so batch statistics
do not replace the identity.

`--anchors subpixel` gives the stride-4 level 2 x 2 sub-positions per cell
(`train.SUBPIXEL_ANCHORS`, `subpixel` in CONTRACT.md): each sub-position's
heads start as a copy of the shipped ones, their box offsets corrected for
the sub-position's anchor centre, so the new network decodes the shipped
boxes (checked before anything is written).
"""
import argparse
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn as nn
from onnx import numpy_helper

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import data  # noqa: E402
import models  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def conv_order(model, in_ch=3):
    """The model's Conv2d modules in the order its forward pass runs them."""
    order = []
    hooks = [m.register_forward_hook(lambda mod, i, o: order.append(mod))
             for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model(torch.zeros(1, in_ch, 120, 160))
    for h in hooks:
        h.remove()
    return order


def load_folded(model, onnx_path, in_ch=3):
    """Copy an exported model's weights into `model` (same architecture)."""
    g = onnx.load(onnx_path).graph
    init = {t.name: numpy_helper.to_array(t) for t in g.initializer}
    convs = [n for n in g.node if n.op_type == "Conv"]
    mods = conv_order(model, in_ch)
    if len(convs) != len(mods):
        raise SystemExit(f"{onnx_path}: {len(convs)} Conv nodes, the network has {len(mods)} Conv2d modules")
    bn_after = {}
    for name, m in model.named_modules():
        if isinstance(m, nn.Sequential):
            kids = list(m.children())
            for a, b in zip(kids, kids[1:]):
                if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                    bn_after[id(a)] = b
    for node, mod in zip(convs, mods):
        w = init[node.input[1]]
        if tuple(w.shape) != tuple(mod.weight.shape):
            raise SystemExit(f"{onnx_path}: Conv {node.name} weight {w.shape} vs module {tuple(mod.weight.shape)}")
        bias = init[node.input[2]] if len(node.input) > 2 else np.zeros(w.shape[0], np.float32)
        with torch.no_grad():
            mod.weight.copy_(torch.from_numpy(w.copy()))
            bn = bn_after.get(id(mod))
            if bn is not None:
                bn.weight.fill_(1.0)
                bn.bias.copy_(torch.from_numpy(bias.copy()))
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
            elif mod.bias is not None:
                mod.bias.copy_(torch.from_numpy(bias.copy()))
            else:
                raise SystemExit(f"{onnx_path}: Conv {node.name} has a bias the module cannot hold")
    # Everything the exporter kept by name (ConvTranspose weights and the
    # BatchNormalization after them, the input normalisation).
    state = model.state_dict()
    named = 0
    for k, v in init.items():
        if k in state:
            state[k].copy_(torch.from_numpy(v.copy()))
            named += 1
    return len(convs), named


def max_diff(model, onnx_path, x):
    sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
    model.eval()
    worst = 0.0
    for i in range(len(x)):
        xi = x[i:i + 1]
        want = sess.run(None, {"image": xi})
        with torch.no_grad():
            got = model(torch.from_numpy(xi))
        if isinstance(got, torch.Tensor):
            got = (got,)
        worst = max(worst, *(float(np.abs(g.numpy() - w).max()) for g, w in zip(got, want)))
    return worst


def subpixel_box_check(old, new, old_anchors, new_anchors, x):
    """Largest distance (px) between a shipped anchor's decoded box and the
    decoded boxes of its sub-position anchors, over frames `x`."""
    old.eval()
    new.eval()
    with torch.no_grad():
        _, b_old = old(torch.from_numpy(x))
        _, b_new = new(torch.from_numpy(x))
    ao, an = models.anchor_boxes(old_anchors), models.anchor_boxes(new_anchors)
    a0 = new_anchors[0]
    sub = a0.get("subpixel", 1)
    if any(a.get("subpixel", 1) != 1 for a in new_anchors[1:]):
        raise SystemExit("the check covers sub-positions on the first anchor level only")
    k = len(a0["sizes"])
    n_old = old_anchors[0]["fm_h"] * old_anchors[0]["fm_w"] * k
    n_new = a0["fm_h"] * a0["fm_w"] * sub * sub * k

    def decode(d, a):
        cx = a[:, 0] + d[..., 0] * 0.1 * a[:, 2]
        cy = a[:, 1] + d[..., 1] * 0.1 * a[:, 3]
        return torch.stack([cx, cy], -1)

    c_old = decode(b_old[:, :n_old], ao[:n_old]).view(len(x), old_anchors[0]["fm_h"], old_anchors[0]["fm_w"], k, 2)
    c_new = decode(b_new[:, :n_new], an[:n_new]).view(len(x), a0["fm_h"], a0["fm_w"], sub, sub, k, 2)
    worst = (c_new - c_old[:, :, :, None, None]).abs().max()
    rest = (b_new[:, n_new:] - b_old[:, n_old:]).abs().max()
    return float(max(worst, rest))


# Each shipped network's architecture (train.py builds the same ones).
BUILDERS = {
    "litter_ssd": lambda spec: models.SSD(len(spec["classes"]), spec["anchors"]),
    "wall_objects_ssd": lambda spec: models.SSD(len(spec["classes"]), spec["anchors"]),
    "wall_floor_fcn": lambda spec: models.Segmenter(skip=True),
    "wall_floor_fcn_doorways": lambda spec: models.Segmenter(skip=True),
    "wall_floor_noskip": lambda spec: models.Segmenter(skip=False),
    "depth_rgb": lambda spec: models.DepthNet(3),
    "depth_rgbd": lambda spec: models.DepthNet(4),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="litter_ssd", choices=sorted(BUILDERS))
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"))
    ap.add_argument("--anchors", default="shipped", choices=["shipped", "subpixel"])
    ap.add_argument("--fine-skips", action="store_true",
                    help="a segmenter: write the network with stride-4 and stride-2 skips too (train.py segmenter_fine), "
                         "their projections zero, so it computes exactly the imported one")
    ap.add_argument("--check-data", default=None, help="a dataset whose test frames check the import (default: zeros and noise)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    import train  # the anchor tables

    man = json.load(open(os.path.join(args.models, "manifest.json")))
    spec = next(m for m in man["models"] if m["name"] == args.model)
    path = os.path.join(args.models, spec["file"])
    if args.anchors == "subpixel" and spec["task"] not in ("litter_detector", "wall_object_detector"):
        raise SystemExit(f"--anchors subpixel: {args.model} is not a detector")
    in_ch = spec["input"]["shape"][1]
    model = BUILDERS[args.model](spec)
    n_conv, n_named = load_folded(model, path, in_ch)
    if args.check_data:
        split = data.Split(args.check_data, "test")
        x = np.ascontiguousarray(split.rgb[:16].astype(np.float32).transpose(0, 3, 1, 2) / 255.0)
        if in_ch == 4:
            x = np.concatenate([x, data.delta_channel(split.rgb[:16], split.prev[:16])[:, None]], 1)
    else:
        x = np.random.default_rng(0).random((4, in_ch, 120, 160), dtype=np.float32)
    diff = max_diff(model, path, x)
    print(f"{path}: {n_conv} folded Conv, {n_named} named tensors; max |torch - ONNX Runtime| {diff:.2e}")
    if diff > 1e-3:
        raise SystemExit("the imported network does not reproduce the file")
    out_model = model
    if args.fine_skips:
        if not isinstance(model, models.Segmenter) or not model.skip:
            raise SystemExit(f"--fine-skips: {args.model} is not an FCN8-like segmenter")
        out_model = models.Segmenter(skip=True, fine_skips=True)
        missing, unexpected = out_model.load_state_dict(model.state_dict(), strict=False)
        if unexpected or any(not k.startswith(("skip4.", "skip2.")) for k in missing):
            raise SystemExit(f"--fine-skips: unexpected tensors {unexpected}, missing {missing}")
        out_model.zero_fine_skips()
        out_model.eval()
        diff_fine = max_diff(out_model, path, x)
        print(f"fine skips start at zero: max |torch - ONNX Runtime| {diff_fine:.2e}")
        if diff_fine > 1e-3:
            raise SystemExit("the network with fine skips does not start from the imported one")
    if args.anchors == "subpixel":
        anchors = train.SUBPIXEL_ANCHORS[args.model]
        out_model = models.SSD(len(spec["classes"]), anchors)
        src, dst = model.state_dict(), out_model.state_dict()
        for k, v in dst.items():
            s = src[k]
            if s.shape == v.shape:
                v.copy_(s)
                continue
            # A head's last 1x1 conv, four sub-positions: each a copy of the shipped head.
            reps = v.shape[0] // s.shape[0]
            if reps * s.shape[0] != v.shape[0] or s.shape[1:] != v.shape[1:]:
                raise SystemExit(f"{k}: {tuple(s.shape)} cannot become {tuple(v.shape)}")
            v.copy_(s.repeat(reps, *([1] * (s.dim() - 1))))
        for a_old, a_new in zip(spec["anchors"], anchors):
            if a_old["sizes"] != a_new["sizes"]:
                raise SystemExit(f"anchor sizes differ: {a_old} vs {a_new}")
        # Each sub-position's anchor sits off the shipped anchor's centre by
        # (old - new) = stride / sub * (sub / 2 - s - 1/2) pixels on each axis
        # (s its index along the axis); its box head starts with that offset in
        # its bias, so it decodes the shipped box exactly.
        with torch.no_grad():
            for a, head in zip(anchors, out_model.box_heads):
                sub = a.get("subpixel", 1)
                if sub == 1:
                    continue
                bias = head[-1].bias.view(sub, sub, len(a["sizes"]), 4)
                for sy in range(sub):
                    for sx in range(sub):
                        for kk, (w, h) in enumerate(a["sizes"]):
                            bias[sy, sx, kk, 0] += a["stride"] / sub * (sub / 2 - sx - 0.5) / (0.1 * w)
                            bias[sy, sx, kk, 1] += a["stride"] / sub * (sub / 2 - sy - 0.5) / (0.1 * h)
        diff_boxes = subpixel_box_check(model, out_model, spec["anchors"], anchors, x[:4])
        print(f"sub-pixel start: max |box - shipped box| {diff_boxes:.2e} px")
        if diff_boxes > 1e-2:
            raise SystemExit("the sub-pixel heads do not start from the shipped boxes")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    torch.save({"model": out_model.state_dict(), "source": {"onnx": path, "sha256": spec["sha256"],
                                                            "anchors": args.anchors, "max_abs_diff": diff}}, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
