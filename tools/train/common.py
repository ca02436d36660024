"""Seeding, checkpoints, LR schedule, curves (PNG via Pillow), ONNX export/check, manifest."""
import hashlib
import json
import os
import random
import time

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont


def seed_all(seed):
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rng_state():
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def set_rng_state(s):
    random.setstate(s["python"])
    np.random.set_state(s["numpy"])
    torch.set_rng_state(s["torch"])


def atomic_save(obj, path):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def lr_at(epoch_float, total_epochs, base_lr, warmup=1.0, final_frac=0.02):
    """Linear warm-up for `warmup` epochs, then cosine to final_frac * base_lr at total_epochs."""
    if epoch_float < warmup:
        return base_lr * (0.1 + 0.9 * epoch_float / warmup)
    t = min(1.0, (epoch_float - warmup) / max(1e-9, total_epochs - warmup))
    return base_lr * (final_frac + (1 - final_frac) * 0.5 * (1 + np.cos(np.pi * t)))


# ---------------------------------------------------------------- curves
def _font(size=12):
    for p in ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
              os.path.join(os.path.dirname(__file__), "..", "..", "assets", "fonts", "DejaVuSans.ttf")]:
        if os.path.exists(p):
            try:
                return ImageFont.truetype(p, size)
            except OSError:
                pass
    return ImageFont.load_default()


COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]


def _panel(draw, box, title, xs, series, font, log_y=False):
    x0, y0, x1, y1 = box
    ml, mr, mt, mb = 58, 10, 24, 34
    px0, py0, px1, py1 = x0 + ml, y0 + mt, x1 - mr, y1 - mb
    draw.rectangle([px0, py0, px1, py1], outline=(0, 0, 0))
    draw.text((x0 + ml, y0 + 4), title, fill=(0, 0, 0), font=font)
    vals = [v for _, ys in series for v in ys if v is not None and np.isfinite(v)]
    if not vals or not xs:
        return
    f = (lambda v: np.log10(max(v, 1e-9))) if log_y else (lambda v: v)
    lo, hi = min(f(v) for v in vals), max(f(v) for v in vals)
    if hi - lo < 1e-9:
        hi, lo = hi + 0.5, lo - 0.5
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    xlo, xhi = min(xs), max(xs)
    if xhi == xlo:
        xhi = xlo + 1
    X = lambda x: px0 + (x - xlo) / (xhi - xlo) * (px1 - px0)
    Y = lambda v: py1 - (f(v) - lo) / (hi - lo) * (py1 - py0)
    for k in range(5):
        v = lo + (hi - lo) * k / 4
        yy = py1 - (py1 - py0) * k / 4
        draw.line([px0, yy, px1, yy], fill=(225, 225, 225))
        lab = f"{10 ** v:.3g}" if log_y else f"{v:.3g}"
        draw.text((x0 + 4, yy - 7), lab, fill=(0, 0, 0), font=font)
    nt = min(len(xs), 8)
    for k in range(nt):
        xv = xlo + (xhi - xlo) * k / max(1, nt - 1)
        draw.text((X(xv) - 6, py1 + 4), f"{xv:.0f}", fill=(0, 0, 0), font=font)
    draw.text(((px0 + px1) / 2 - 15, py1 + 18), "epoch", fill=(0, 0, 0), font=font)
    for si, (name, ys) in enumerate(series):
        col = COLORS[si % len(COLORS)]
        pts = [(X(x), Y(v)) for x, v in zip(xs, ys) if v is not None and np.isfinite(v)]
        if len(pts) > 1:
            draw.line(pts, fill=col, width=2)
        for p in pts:
            draw.ellipse([p[0] - 2, p[1] - 2, p[0] + 2, p[1] + 2], fill=col)
        draw.text((px1 - 150, py0 + 4 + 14 * si), name, fill=col, font=font)


def plot_curves(path, title, history, loss_keys, metric_keys):
    """Two panels: losses (log scale) and validation metrics per epoch."""
    img = Image.new("RGB", (1000, 420), (255, 255, 255))
    d = ImageDraw.Draw(img)
    font = _font(12)
    d.text((10, 2), title, fill=(0, 0, 0), font=_font(14))
    xs = [h["epoch"] for h in history]
    _panel(d, (0, 20, 500, 420), "loss", xs, [(k, [h.get(k) for h in history]) for k in loss_keys], font, log_y=True)
    _panel(d, (500, 20, 1000, 420), "validation", xs, [(k, [h.get(k) for h in history]) for k in metric_keys], font)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    img.save(path)


# ---------------------------------------------------------------- ONNX
def export_onnx(model, in_ch, path, output_names, sample):
    """Export fixed-shape opset-17 single-file ONNX and verify it with onnxruntime.

    sample: float32 numpy [N,in_ch,120,160] real inputs for the parity check.
    Returns dict(max_abs_diff per output, ops, bytes).
    """
    import onnx
    import onnxruntime as ort

    model.eval()
    dummy = torch.from_numpy(sample[:1]).contiguous()
    tmp = path + ".tmp.onnx"
    torch.onnx.export(model, dummy, tmp, input_names=["image"], output_names=output_names,
                      opset_version=17, dynamo=False, do_constant_folding=True)
    m = onnx.load(tmp)
    onnx.checker.check_model(m)
    ops = sorted({n.op_type for n in m.graph.node})
    assert "Upsample" not in ops, ops
    for n in m.graph.node:
        if n.op_type == "Resize":
            mode = [a.s for a in n.attribute if a.name == "mode"]
            assert mode in ([b"nearest"], []), f"Resize mode {mode}"
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in m.graph.initializer)
    assert m.graph.input[0].name == "image"
    dims = [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]
    assert dims == [1, in_ch, 120, 160], dims
    assert [o.name for o in m.graph.output] == output_names
    os.replace(tmp, path)
    # tract runs a ConvTranspose as a matmul plus a scatter (DeconvSum), about
    # half a segmenter's time; the same function as Conv + DepthToSpace runs
    # 10-18 % faster there (subpixel_deconv.py; ONNX Runtime 9-17 % slower).
    # The parity check below is on the file as written. A failed rewrite
    # keeps the exported graph: it must not cost a finished training run.
    import subpixel_deconv
    try:
        rewrite = subpixel_deconv.rewrite_file(path, path)
    except Exception as e:  # noqa: BLE001 -- any failure leaves the exported file in place
        print(f"warning: ConvTranspose rewrite skipped for {path}: {e}")
        rewrite = {"tool": "tools/train/subpixel_deconv.py", "rewritten": 0, "error": str(e)}
    ops = sorted({n.op_type for n in onnx.load(path).graph.node})
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    diffs = {n: 0.0 for n in output_names}
    with torch.no_grad():
        for i in range(min(len(sample), 8)):
            x = sample[i:i + 1]
            ref = model(torch.from_numpy(x))
            ref = ref if isinstance(ref, tuple) else (ref,)
            got = sess.run(output_names, {"image": x})
            for n, r, g in zip(output_names, ref, got):
                assert tuple(r.shape) == g.shape, (r.shape, g.shape)
                diffs[n] = max(diffs[n], float(np.abs(r.numpy() - g).max()))
    # Timing: 1 intra-op thread, median of 200 after warm-up.
    x = sample[:1]
    for _ in range(20):
        sess.run(None, {"image": x})
    ts = []
    for _ in range(200):
        t = time.perf_counter()
        sess.run(None, {"image": x})
        ts.append(time.perf_counter() - t)
    out_shapes = [list(o.shape) for o in sess.run(None, {"image": x})]
    return {"max_abs_diff": diffs, "ops": ops, "bytes": os.path.getsize(path), "rewrite": rewrite,
            "ort_ms_1thread": round(1000 * float(np.median(ts)), 3),
            "ort_ms_1thread_p90": round(1000 * float(np.percentile(ts, 90)), 3),
            "output_shapes": out_shapes}


def ort_session(path, threads=2):
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def update_manifest(out_dir, entry):
    path = os.path.join(out_dir, "manifest.json")
    man = {"models": []}
    if os.path.exists(path):
        with open(path) as f:
            man = json.load(f)
    models = [m for m in man.get("models", []) if m.get("name") != entry["name"]]
    models.append(entry)
    order = ["wall_floor_fcn", "wall_floor_noskip", "wall_floor_fcn_doorways", "litter_ssd", "wall_objects_ssd", "depth_rgb", "depth_rgbd"]
    models.sort(key=lambda m: order.index(m["name"]) if m["name"] in order else 99)
    man["models"] = models
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(man, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
