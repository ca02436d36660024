#!/usr/bin/env python3
"""Record every shipped network's outputs on a fixed input (ONNX Runtime),
for the Rust test that checks tract and ONNX Runtime still agree with them.

    python3 tools/train/record_reference.py [--models assets/models]

Writes <models>/reference_outputs.json: per model file and output, the
shape, the float64 sum and a few values spread over the tensor. The input is
the one tests/learned.rs rebuilds: x[i] = ((37 i) mod 101) / 100 in NCHW order.
"""
import argparse
import json
import os

import numpy as np
import onnxruntime as ort

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def fixed(shape):
    n = int(np.prod(shape))
    return (((np.arange(n, dtype=np.int64) * 37) % 101) / 100.0).astype(np.float32).reshape(shape)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"))
    a = ap.parse_args()
    manifest = json.load(open(os.path.join(a.models, "manifest.json")))
    ref = {}
    for m in manifest["models"]:
        s = ort.InferenceSession(os.path.join(a.models, m["file"]), providers=["CPUExecutionProvider"])
        res = s.run(m["outputs"], {m["input"]["name"]: fixed(m["input"]["shape"])})
        entry = {}
        for o, r in zip(m["outputs"], res):
            flat = r.reshape(-1).astype(np.float64)
            picks = np.linspace(0, flat.size - 1, 16).astype(np.int64)
            entry[o] = {"shape": list(r.shape), "sum": float(np.sum(flat)),
                        "abs_sum": float(np.sum(np.abs(flat))),
                        "index": [int(i) for i in picks], "values": [float(flat[i]) for i in picks]}
        ref[m["file"]] = entry
    path = os.path.join(a.models, "reference_outputs.json")
    with open(path + ".tmp", "w") as f:
        json.dump(ref, f, indent=1)
    os.replace(path + ".tmp", path)
    print("wrote", path, "for", ", ".join(ref))


if __name__ == "__main__":
    main()
