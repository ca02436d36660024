#!/usr/bin/env python3
"""Rewrite every strided ConvTranspose of an ONNX model as Conv + DepthToSpace.

A transposed convolution of stride s is s*s ordinary convolutions of the
input, one per output phase, interleaved ("sub-pixel convolution"). This
tool builds them as one Conv with s*s*Cout output channels, then a
DepthToSpace of block s and, where needed, a Slice. Every phase reads a
window of the same size, shifted per phase, so the Conv holds exactly the
transposed convolution's taps (for kernel 4, pad 1, stride 2: a 2x2 Conv);
where no such shift exists it falls back to one kernel covering every
phase's taps, zeros included. A BatchNormalization right after the
ConvTranspose is folded into the Conv's weights and bias. The result is the
same function: checked with ONNX Runtime on random inputs, to float
rounding (`--self-test` checks 248 kernel, stride and padding cases).

Measured on the shipped networks (`sim bench models --against DIR`, runs
alternating; tract's ConvTranspose is a matmul plus a scatter, `DeconvSum`,
and the pair takes about half a segmenter's time: `sim bench models
--per-op`):
- tract: the segmenters take 0.82-0.85 of the time, the depth networks
  0.90, the detectors 0.97-0.99;
- ONNX Runtime (1 thread): every network takes 1.09-1.17 times as long.
One kernel covering every phase, zeros included, takes 0.92-0.94 under
tract and 1.17-1.33 under ONNX Runtime. The shipped files are not
rewritten; `common.export_onnx` rewrites every new export (see
assets/models/README.md, "Speed").

    python3 tools/train/subpixel_deconv.py IN.onnx OUT.onnx [--check 8]
    python3 tools/train/subpixel_deconv.py --models assets/models   # every model of a folder, manifest updated
    python3 tools/train/subpixel_deconv.py --self-test

Only 2-D, group 1, dilation 1, equal strides and no output_padding /
output_shape are rewritten; anything else is left as it is and named.
"""
import argparse
import os
import sys

import numpy as np
import onnx
from onnx import helper, numpy_helper


def attrs(node):
    return {a.name: helper.get_attribute_value(a) for a in node.attribute}


def subpixel_weights(w, bias, stride, kernel, pads_begin, in_sizes, out_sizes):
    """Conv weights (s*s*Cout, Cin, DH, DW), bias and conv pads for a ConvTranspose.

    ConvTranspose (correlation form per output phase r along an axis):
    y[s*q + r] = sum_d x[q + d] * w[r + p - s*d], over taps k = r + p - s*d in [0, K).
    """
    cin, cout = w.shape[0], w.shape[1]
    s = stride
    axes = []
    for kk, p in zip(kernel, pads_begin):
        taps = [(r, k, (r + p - k) // s) for r in range(s) for k in range(kk) if (r + p - k) % s == 0]
        dmin = min(t[2] for t in taps)
        dmax = max(t[2] for t in taps)
        axes.append((taps, dmin, dmax))
    (taps_y, dmin_y, dmax_y), (taps_x, dmin_x, dmax_x) = axes
    dh, dw = dmax_y - dmin_y + 1, dmax_x - dmin_x + 1
    out = np.zeros((s * s * cout, cin, dh, dw), dtype=np.float32)
    # DepthToSpace mode DCR: channel (ry * s + rx) * Cout + c goes to [c, s*q + ry, s*t + rx].
    for ry, ky, dy in taps_y:
        for rx, kx, dx in taps_x:
            block = (ry * s + rx) * cout
            out[block:block + cout, :, dy - dmin_y, dx - dmin_x] += w[:, :, ky, kx].T
    b = np.tile(bias, s * s).astype(np.float32)
    # Correlation over x[q + dmin .. q + dmax]: pad dmin below and dmax above, so
    # each phase has as many outputs as the input has pixels.
    if dmin_y > 0 or dmin_x > 0 or dmax_y < 0 or dmax_x < 0:
        raise ValueError("taps do not straddle the output pixel; not rewritten")
    # ...and further below when the output needs more than s outputs per input pixel.
    extra = [max(0, -(-o // s) - i) for o, i in zip(out_sizes, in_sizes)]
    pads = [-dmin_y, -dmin_x, dmax_y + extra[0], dmax_x + extra[1]]
    return out, b, pads


def window_weights(w, bias, stride, kernel, pads_begin, in_sizes, out_sizes):
    """One Conv with exactly the transposed convolution's taps (no zeros).

    Along each axis, output phase r reads input offsets D_r = {(r + p - k) / s}
    around q (o = s*q + r). Every phase reads a window of the same length
    L = max |D_r| starting at q + m_r (m_r = min D_r); the Conv computes
    each window once per start j = q + m_r - m0, and DepthToSpace puts
    phase r at sub-position sigma(r) = r + c - s*(m_r - m0) of block j, so
    that grid position s*j + sigma(r) = o + c: a Slice from c takes the
    output. Returns (weights, bias, conv pads, crop offsets) or None where
    sigma is not a permutation (then `subpixel_weights` applies).
    """
    s = stride
    cin, cout = w.shape[0], w.shape[1]
    axes = []
    for kk, p, size_in, size_out in zip(kernel, pads_begin, in_sizes, out_sizes):
        taps = {r: [(k, (r + p - k) // s) for k in range(kk) if (r + p - k) % s == 0] for r in range(s)}
        if any(not t for t in taps.values()):
            return None
        m = {r: min(d for _, d in t) for r, t in taps.items()}
        length = max(max(d for _, d in t) - m[r] + 1 for r, t in taps.items())
        m0 = min(m.values())
        found = None
        for c in range(-s * (max(m.values()) - m0) - s, s + 1):
            sigma = [r + c - s * (m[r] - m0) for r in range(s)]
            if sorted(sigma) == list(range(s)):
                found = (c, sigma)
                break
        if found is None:
            return None
        c, sigma = found
        pad_begin = -m0
        pad_end = max(m.values()) + length - 1
        # Enough window starts for grid positions up to size_out - 1 + c.
        starts = size_in + pad_begin + pad_end - length + 1
        pad_end += max(0, -(-(size_out + c) // s) - starts)
        if c < 0 or pad_begin < 0 or pad_end < 0:
            return None
        axes.append((taps, m, length, sigma, c, pad_begin, pad_end))
    (ty, my, ly, sy, cy, pby, pey), (tx, mx, lx, sx, cx, pbx, pex) = axes
    out = np.zeros((s * s * cout, cin, ly, lx), dtype=np.float32)
    for ry in range(s):
        for rx in range(s):
            # DepthToSpace DCR: channel (sub_y * s + sub_x) * Cout + c.
            block = (sy[ry] * s + sx[rx]) * cout
            for ky, dy in ty[ry]:
                for kx, dx in tx[rx]:
                    out[block:block + cout, :, dy - my[ry], dx - mx[rx]] += w[:, :, ky, kx].T
    b = np.tile(bias, s * s).astype(np.float32)
    return out, b, [pby, pbx, pey, pex], (cy, cx)


def rewrite(model):
    g = model.graph
    inits = {i.name: i for i in g.initializer}
    consumers = {}
    for n in g.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    shapes = {}
    inferred = onnx.shape_inference.infer_shapes(model)
    for v in list(inferred.graph.value_info) + list(inferred.graph.input) + list(inferred.graph.output):
        shapes[v.name] = [d.dim_value for d in v.type.tensor_type.shape.dim]
    new_nodes, new_inits, skipped, done = [], [], [], 0
    drop = set()
    graph_outputs = {o.name for o in g.output}
    for n in g.node:
        if id(n) in drop:
            continue
        if n.op_type != "ConvTranspose":
            new_nodes.append(n)
            continue
        a = attrs(n)
        w = numpy_helper.to_array(inits[n.input[1]]) if n.input[1] in inits else None
        strides = a.get("strides", [1, 1])
        why = None
        if w is None or w.ndim != 4:
            why = "weights are not a 4-D initializer"
        elif a.get("group", 1) != 1:
            why = "grouped"
        elif any(d != 1 for d in a.get("dilations", [1, 1])):
            why = "dilated"
        elif len(set(strides)) != 1 or strides[0] < 2:
            why = f"strides {strides}"
        elif any(v != 0 for v in a.get("output_padding", [0, 0])) or "output_shape" in a:
            why = "output_padding / output_shape"
        elif a.get("auto_pad", b"NOTSET") not in (b"NOTSET", "NOTSET"):
            why = "auto_pad"
        if why:
            skipped.append(f"{n.name or n.output[0]}: {why}")
            new_nodes.append(n)
            continue
        s = strides[0]
        kernel = a.get("kernel_shape", list(w.shape[2:]))
        pads = a.get("pads", [0, 0, 0, 0])
        cout = w.shape[1]
        bias = numpy_helper.to_array(inits[n.input[2]]) if len(n.input) > 2 and n.input[2] else np.zeros(cout, np.float32)
        out_name = n.output[0]
        # Fold a BatchNormalization that is the ConvTranspose's only consumer.
        users = consumers.get(out_name, [])
        if (len(users) == 1 and users[0].op_type == "BatchNormalization" and out_name not in graph_outputs
                and all(i in inits for i in users[0].input[1:5])):
            bn = users[0]
            scale, beta, mean, var = (numpy_helper.to_array(inits[i]).astype(np.float64) for i in bn.input[1:5])
            eps = attrs(bn).get("epsilon", 1e-5)
            f = scale / np.sqrt(var + eps)
            w = (w.astype(np.float64) * f[None, :, None, None]).astype(np.float32)
            bias = ((bias.astype(np.float64) - mean) * f + beta).astype(np.float32)
            out_name = bn.output[0]
            drop.add(id(bn))
        base = (n.name or n.output[0]).replace("/", "_").strip("_") + "_subpixel"
        conv_out, d2s_out = base + "_conv", base + "_d2s"
        in_shape = shapes.get(n.input[0])
        if not in_shape or len(in_shape) != 4 or 0 in in_shape:
            raise ValueError(f"{n.name}: input shape unknown; run shape inference first")
        hin, win = in_shape[2], in_shape[3]
        hout = (hin - 1) * s + kernel[0] - pads[0] - pads[2]
        wout = (win - 1) * s + kernel[1] - pads[1] - pads[3]
        sizes = ((hin, win), (hout, wout))
        exact = window_weights(w, bias, s, kernel, pads[:2], *sizes)
        if exact is not None:
            cw, cb, cpads, crop = exact
        else:
            cw, cb, cpads = subpixel_weights(w, bias, s, kernel, pads[:2], *sizes)
            crop = (0, 0)
        wname, bname = base + "_w", base + "_b"
        new_inits += [numpy_helper.from_array(cw, wname), numpy_helper.from_array(cb, bname)]
        new_nodes.append(helper.make_node("Conv", [n.input[0], wname, bname], [conv_out], name=base + "_conv",
                                          kernel_shape=list(cw.shape[2:]), pads=cpads, strides=[1, 1]))
        # The Conv's output size, then the DepthToSpace grid's.
        ch = hin + cpads[0] + cpads[2] - cw.shape[2] + 1
        cwid = win + cpads[1] + cpads[3] - cw.shape[3] + 1
        full = (ch * s, cwid * s)
        if full == (hout, wout) and crop == (0, 0):
            new_nodes.append(helper.make_node("DepthToSpace", [conv_out], [out_name], name=base + "_d2s",
                                              blocksize=s, mode="DCR"))
        else:
            if crop[0] + hout > full[0] or crop[1] + wout > full[1]:
                raise ValueError(f"{n.name}: output {hout}x{wout} from {crop} exceeds {full}")
            new_nodes.append(helper.make_node("DepthToSpace", [conv_out], [d2s_out], name=base + "_d2s",
                                              blocksize=s, mode="DCR"))
            names = [base + "_starts", base + "_ends", base + "_axes"]
            for nm, v in zip(names, ([crop[0], crop[1]], [crop[0] + hout, crop[1] + wout], [2, 3])):
                new_inits.append(numpy_helper.from_array(np.array(v, np.int64), nm))
            new_nodes.append(helper.make_node("Slice", [d2s_out] + names, [out_name], name=base + "_crop"))
        done += 1
    used = {i for n in new_nodes for i in n.input}
    kept = [i for i in g.initializer if i.name in used]
    del g.node[:]
    g.node.extend(new_nodes)
    del g.initializer[:]
    g.initializer.extend(kept + new_inits)
    return done, skipped


def check(before, after, runs, seed=0):
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    a = ort.InferenceSession(before, so, providers=["CPUExecutionProvider"])
    b = ort.InferenceSession(after, so, providers=["CPUExecutionProvider"])
    inp = a.get_inputs()[0]
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(runs):
        x = rng.uniform(0.0, 1.0, size=inp.shape).astype(np.float32)
        for ra, rb in zip(a.run(None, {inp.name: x}), b.run(None, {inp.name: x})):
            if ra.shape != rb.shape:
                raise SystemExit(f"output shape changed: {ra.shape} -> {rb.shape}")
            scale = max(1.0, float(np.abs(ra).max()))
            worst = max(worst, float(np.abs(ra - rb).max()) / scale)
    return worst


def self_test(tmp_dir):
    """Random single-ConvTranspose models over strides, kernels and pads: rewritten, same outputs."""
    import itertools
    rng = np.random.default_rng(0)
    cases, failures = 0, []
    for s, kh, kw, pt, pl, pb in itertools.product([2, 3], [2, 3, 4, 5], [3, 4], [0, 1, 2], [0, 1], [0, 1, 2]):
        pr = 1
        if pt >= kh or pb >= kh or pl >= kw or pr >= kw:
            continue
        cin, cout, h, w = 3, 5, 6, 7
        weights = rng.standard_normal((cin, cout, kh, kw)).astype(np.float32)
        bias = rng.standard_normal(cout).astype(np.float32)
        node = helper.make_node("ConvTranspose", ["x", "w", "b"], ["y"], strides=[s, s], pads=[pt, pl, pb, pr],
                                kernel_shape=[kh, kw])
        hout, wout = (h - 1) * s + kh - pt - pb, (w - 1) * s + kw - pl - pr
        graph = helper.make_graph(
            [node], "case", [helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, cin, h, w])],
            [helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, cout, hout, wout])],
            [numpy_helper.from_array(weights, "w"), numpy_helper.from_array(bias, "b")])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
        before, after = os.path.join(tmp_dir, "before.onnx"), os.path.join(tmp_dir, "after.onnx")
        onnx.save(model, before)
        name = f"stride {s} kernel {kh}x{kw} pads {[pt, pl, pb, pr]}"
        try:
            done, _ = rewrite(model)
        except ValueError as e:
            failures.append(f"{name}: {e}")
            continue
        onnx.save(model, after)
        worst = check(before, after, 2)
        cases += 1
        if done != 1 or worst > 1e-4:
            failures.append(f"{name}: rewritten {done}, difference {worst:.3g}")
    if failures:
        raise SystemExit("self-test failed:\n  " + "\n  ".join(failures))
    print(f"self-test: {cases} ConvTranspose cases rewritten, outputs equal")


def rewrite_file(src, dst, check_runs=8, tolerance=1e-4):
    """Rewrites `src` into `dst` (may be the same path; written atomically).

    Returns what the manifest records: how many ConvTranspose were rewritten,
    which were left as they are and why, and the largest output difference
    on `check_runs` random inputs relative to max(1, |output|). Raises
    ValueError (and writes nothing) when that difference exceeds `tolerance`.
    """
    model = onnx.load(src)
    done, skipped = rewrite(model)
    onnx.checker.check_model(model)
    tmp = dst + ".tmp"
    onnx.save(model, tmp)
    worst = float("nan")
    if check_runs:
        worst = check(src, tmp, check_runs)
        if not worst <= tolerance:
            os.remove(tmp)
            raise ValueError(f"{src}: rewritten model differs by {worst:.3g} (relative), over {tolerance}")
    os.replace(tmp, dst)
    return {"tool": "tools/train/subpixel_deconv.py", "rewritten": done, "left_as_is": skipped,
            "max_rel_diff": worst, "check_runs": check_runs}


def rewrite_folder(models_dir, check_runs, tolerance):
    """Rewrites every model file of a model folder in place and updates its
    manifest entry: sha256, onnx.bytes, onnx.ops and onnx.rewrite (a model
    with nothing to rewrite keeps its file; its entry is left as it is)."""
    import hashlib
    import json
    path = os.path.join(models_dir, "manifest.json")
    manifest = json.load(open(path))
    for entry in manifest["models"]:
        f = os.path.join(models_dir, entry["file"])
        info = rewrite_file(f, f, check_runs, tolerance)
        print(f"{entry['file']}: {info['rewritten']} ConvTranspose rewritten, "
              f"largest relative difference {info['max_rel_diff']:.2e}")
        if not info["rewritten"]:
            continue
        entry["sha256"] = hashlib.sha256(open(f, "rb").read()).hexdigest()
        onnx_info = entry.setdefault("onnx", {})
        onnx_info["bytes"] = os.path.getsize(f)
        onnx_info["ops"] = sorted({n.op_type for n in onnx.load(f).graph.node})
        onnx_info["rewrite"] = info
    tmp = path + ".tmp"
    with open(tmp, "w") as out:
        json.dump(manifest, out, indent=2)
        out.write("\n")
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", nargs="?")
    ap.add_argument("output", nargs="?")
    ap.add_argument("--self-test", action="store_true", help="check the rewrite on random single-layer models")
    ap.add_argument("--models", help="a model folder: rewrite every model in place, update manifest.json")
    ap.add_argument("--check", type=int, default=8, help="random inputs compared with ONNX Runtime (0: none)")
    ap.add_argument("--tolerance", type=float, default=1e-4, help="largest difference relative to max(1, |output|)")
    args = ap.parse_args()
    if args.self_test:
        import tempfile
        with tempfile.TemporaryDirectory() as d:
            self_test(d)
        return
    if args.models:
        try:
            rewrite_folder(args.models, args.check, args.tolerance)
        except ValueError as e:
            raise SystemExit(str(e))
        return
    if not args.input or not args.output:
        ap.error("IN.onnx and OUT.onnx are required (or --self-test)")
    try:
        info = rewrite_file(args.input, args.output, args.check, args.tolerance)
    except ValueError as e:
        raise SystemExit(str(e))
    for s in info["left_as_is"]:
        print(f"left as ConvTranspose: {s}", file=sys.stderr)
    print(f"{args.input}: {info['rewritten']} ConvTranspose rewritten, "
          f"largest relative difference {info['max_rel_diff']:.2e}")

if __name__ == "__main__":
    main()
