"""Tiny ONNX models with fixed random weights for the Rust inference tests.

They follow tools/train/CONTRACT.md (and some deliberately break it) so the
tests can check loading, shape and class validation, pre/post-processing and
that tract and ONNX Runtime agree, without the trained networks.

    python3 tools/train/make_test_models.py --out tests/data/models
"""
import argparse
import hashlib
import json
import os

import numpy as np
import torch
from torch import nn


class TinyDetector(nn.Module):
    def __init__(self, classes):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(3, 8, 3, 2, 1), nn.ReLU(),   # 60x80
            nn.Conv2d(8, 8, 3, 2, 1), nn.ReLU(),   # 30x40
            nn.Conv2d(8, 8, 3, 2, 1), nn.ReLU(),   # 15x20
            nn.Conv2d(8, 8, 3, 2, 1), nn.ReLU(),   # 8x10
            nn.Conv2d(8, 8, 3, 2, 1), nn.ReLU(),   # 4x5
        )
        self.cls = nn.Conv2d(8, 2 * (classes + 1), 1)
        self.box = nn.Conv2d(8, 2 * 4, 1)
        self.classes = classes

    def forward(self, image):
        f = self.body(image)
        n = f.shape[0]
        c = self.cls(f).permute(0, 2, 3, 1).reshape(n, -1, self.classes + 1)
        b = self.box(f).permute(0, 2, 3, 1).reshape(n, -1, 4)
        return c, b


class TinySegmenter(nn.Module):
    def __init__(self):
        super().__init__()
        self.down = nn.Conv2d(3, 6, 3, 2, 1)
        self.up = nn.ConvTranspose2d(6, 3, 2, 2)

    def forward(self, image):
        return self.up(torch.relu(self.down(image)))


class TinyDepth(nn.Module):
    def __init__(self, channels):
        super().__init__()
        self.conv = nn.Conv2d(channels, 1, 3, 1, 1)

    def forward(self, image):
        return nn.functional.softplus(self.conv(image)) + 0.3


def export(model, shape, path, outputs):
    model.eval()
    torch.onnx.export(model, torch.zeros(shape), path, input_names=["image"], output_names=outputs,
                      opset_version=17, dynamo=False)


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="tests/data/models")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.manual_seed(7)
    anchors = [{"stride": 32, "fm_h": 4, "fm_w": 5, "sizes": [[32, 32], [48, 24]]}]
    models = []
    det = TinyDetector(3)
    export(det, (1, 3, 120, 160), os.path.join(a.out, "tiny_litter.onnx"), ["cls_logits", "box_deltas"])
    models.append({"name": "litter_ssd", "file": "tiny_litter.onnx", "task": "litter_detector",
                   "input": {"name": "image", "shape": [1, 3, 120, 160]}, "outputs": ["cls_logits", "box_deltas"],
                   "classes": ["paper", "peel", "rubbish"], "anchors": anchors, "score_threshold": 0.3})
    # Declares 8 classes but the network has 3 + 1 outputs: a class-count mismatch.
    models.append({"name": "wall_objects_ssd", "file": "tiny_litter.onnx", "task": "wall_object_detector",
                   "input": {"name": "image", "shape": [1, 3, 120, 160]}, "outputs": ["cls_logits", "box_deltas"],
                   "classes": ["fire_extinguisher", "sign_board", "photo_frame", "wall_ornament", "switch_safety_box",
                               "furniture", "window_door", "dustbin_plant_pot"], "anchors": anchors, "score_threshold": 0.3})
    seg = TinySegmenter()
    export(seg, (1, 3, 120, 160), os.path.join(a.out, "tiny_segmenter.onnx"), ["logits"])
    models.append({"name": "wall_floor_fcn", "file": "tiny_segmenter.onnx", "task": "segmenter",
                   "input": {"name": "image", "shape": [1, 3, 120, 160]}, "outputs": ["logits"]})
    dep = TinyDepth(4)
    export(dep, (1, 4, 120, 160), os.path.join(a.out, "tiny_depth4.onnx"), ["depth"])
    models.append({"name": "depth_rgbd", "file": "tiny_depth4.onnx", "task": "depth",
                   "input": {"name": "image", "shape": [1, 4, 120, 160]}, "outputs": ["depth"]})
    # The manifest claims 3 channels for a 4-channel network: an input-shape mismatch.
    models.append({"name": "depth_rgb", "file": "tiny_depth4.onnx", "task": "depth",
                   "input": {"name": "image", "shape": [1, 3, 120, 160]}, "outputs": ["depth"]})
    # A corrupt file with a matching checksum is still not a model.
    with open(os.path.join(a.out, "corrupt.onnx"), "wb") as f:
        f.write(b"this is not an onnx model")
    models.append({"name": "corrupt", "file": "corrupt.onnx", "task": "segmenter",
                   "input": {"name": "image", "shape": [1, 3, 120, 160]}, "outputs": ["logits"]})
    for m in models:
        m["sha256"] = sha(os.path.join(a.out, m["file"]))
    # A checksum that does not match its file.
    bad = dict(models[2])
    bad["name"] = "bad_checksum"
    bad["sha256"] = "0" * 64
    models.append(bad)
    # Reference outputs on a fixed input (onnxruntime), for agreement tests.
    import onnxruntime as ort
    # A fixed input the Rust side rebuilds: x[i] = ((37 i) mod 101) / 100 in NCHW order.
    def fixed(shape):
        n = int(np.prod(shape))
        return (((np.arange(n, dtype=np.int64) * 37) % 101) / 100.0).astype(np.float32).reshape(shape)
    x3 = fixed((1, 3, 120, 160))
    x4 = fixed((1, 4, 120, 160))
    ref = {}
    for name, x, outs in [("tiny_litter.onnx", x3, ["cls_logits", "box_deltas"]), ("tiny_segmenter.onnx", x3, ["logits"]),
                          ("tiny_depth4.onnx", x4, ["depth"])]:
        s = ort.InferenceSession(os.path.join(a.out, name), providers=["CPUExecutionProvider"])
        res = s.run(outs, {"image": x})
        ref[name] = {o: {"shape": list(r.shape), "sum": float(np.sum(r, dtype=np.float64)),
                         "first": [float(v) for v in r.reshape(-1)[:8]]} for o, r in zip(outs, res)}
    json.dump({"models": models}, open(os.path.join(a.out, "manifest.json"), "w"), indent=2)
    json.dump(ref, open(os.path.join(a.out, "reference_outputs.json"), "w"), indent=2)
    print("wrote", a.out)


if __name__ == "__main__":
    main()
