"""Dataset loading (the `sim dataset` layout, see CONTRACT.md) into cached uint8/uint16 arrays.

The first use of a split decodes its PNGs once and writes
`$TRAIN_CACHE_DIR/<dataset>_<split>.npz` (default /work/data/ckpt/cache); later runs
memory-load that.
"""
import json
import os
import hashlib

import numpy as np
from PIL import Image

LITTER_CLASSES = ["paper", "peel", "rubbish"]
WALL_CLASSES = ["fire_extinguisher", "sign_board", "photo_frame", "wall_ornament",
                "switch_safety_box", "furniture", "window_door", "dustbin_plant_pot"]
SEG_CLASSES = ["other", "wall", "floor"]
H, W = 120, 160

CACHE_DIR = os.environ.get("TRAIN_CACHE_DIR", "/work/data/ckpt/cache")


def _read_coco(path):
    with open(path) as f:
        d = json.load(f)
    by_file = {}
    id_to_file = {}
    for im in d["images"]:
        fid = os.path.splitext(os.path.basename(im["file_name"]))[0]
        id_to_file[im["id"]] = fid
        by_file[fid] = []
    for a in d["annotations"]:
        x, y, w, h = a["bbox"]
        by_file[id_to_file[a["image_id"]]].append((x, y, x + w, y + h, a["category_id"] - 1))
    return by_file


class Split:
    """All frames of one split in memory.

    rgb, prev: uint8 [N,H,W,3]; depth: uint16 [N,H,W] (mm, 0 = none);
    seg: uint8 [N,H,W]; litter / wall: list (per frame) of float32 [k,5] arrays
    (x0, y0, x1, y1, class index) in pixels, continuous coordinates.
    """

    def __init__(self, root, split):
        self.root = root
        self.split = split
        rgb_dir = os.path.join(root, split, "rgb")
        self.ids = sorted(os.path.splitext(f)[0] for f in os.listdir(rgb_dir) if f.endswith(".png"))
        name = os.path.basename(os.path.normpath(root))
        key = hashlib.sha1((os.path.abspath(root) + "|" + split + "|" + str(len(self.ids))).encode()).hexdigest()[:8]
        cache = os.path.join(CACHE_DIR, f"{name}_{split}_{key}.npz")
        if os.path.exists(cache):
            z = np.load(cache)
            self.rgb, self.prev, self.depth, self.seg = z["rgb"], z["prev"], z["depth"], z["seg"]
        else:
            n = len(self.ids)
            self.rgb = np.zeros((n, H, W, 3), np.uint8)
            self.prev = np.zeros((n, H, W, 3), np.uint8)
            self.depth = np.zeros((n, H, W), np.uint16)
            self.seg = np.zeros((n, H, W), np.uint8)
            for i, fid in enumerate(self.ids):
                p = lambda sub: os.path.join(root, split, sub, fid + ".png")
                self.rgb[i] = np.asarray(Image.open(p("rgb")).convert("RGB"))
                self.prev[i] = np.asarray(Image.open(p("prev")).convert("RGB"))
                self.depth[i] = np.asarray(Image.open(p("depth")), dtype=np.uint16)
                self.seg[i] = np.asarray(Image.open(p("seg")))
            os.makedirs(CACHE_DIR, exist_ok=True)
            tmp = cache + ".tmp.npz"
            np.savez(tmp, rgb=self.rgb, prev=self.prev, depth=self.depth, seg=self.seg)
            os.replace(tmp, cache)
        lit = _read_coco(os.path.join(root, split, "litter_coco.json"))
        wal = _read_coco(os.path.join(root, split, "wall_objects_coco.json"))
        self.litter = [np.array(lit.get(f, []), np.float32).reshape(-1, 5) for f in self.ids]
        self.wall = [np.array(wal.get(f, []), np.float32).reshape(-1, 5) for f in self.ids]

    def __len__(self):
        return len(self.ids)


def delta_channel(rgb, prev):
    """Delta = |Y(prev) - Y(cur)| / 255 with Y = 0.299 R + 0.587 G + 0.114 B on 0..255 values.

    rgb, prev: uint8 [..., H, W, 3] -> float32 [..., H, W] in 0..1.
    """
    wts = np.array([0.299, 0.587, 0.114], np.float32)
    y0 = rgb.astype(np.float32) @ wts
    y1 = prev.astype(np.float32) @ wts
    return np.abs(y1 - y0) / 255.0


def floor_below(seg, rows=2):
    """Pixels with floor (label 2) in one of the `rows` rows below them.

    seg: uint8 [..., H, W] -> bool [..., H, W]. An obstacle's pixels among
    them are its base, where the sweeps' floor-edge points come from
    (`train.py segmenter --base-weight`, `seg_bases.py`).
    """
    floor = seg == 2
    out = np.zeros(seg.shape, bool)
    for r in range(1, rows + 1):
        out[..., :-r, :] |= floor[..., r:, :]
    return out


def thin_runs(mask, max_run=4):
    """Pixels of `mask` in a horizontal run of at most `max_run` mask pixels.

    mask: bool [..., H, W] -> bool [..., H, W]. Of an obstacle's pixels,
    these are its legs and posts, and its edges seen from afar
    (`train.py segmenter --thin-weight`, `seg_bases.py`).
    """
    mask = np.asarray(mask, bool)
    w = mask.shape[-1]
    left = np.zeros(mask.shape, np.int32)   # run length up to and including x
    right = np.zeros(mask.shape, np.int32)  # run length from x on
    run = np.zeros(mask.shape[:-1], np.int32)
    for x in range(w):
        run = np.where(mask[..., x], run + 1, 0)
        left[..., x] = run
    run = np.zeros(mask.shape[:-1], np.int32)
    for x in range(w - 1, -1, -1):
        run = np.where(mask[..., x], run + 1, 0)
        right[..., x] = run
    return mask & (left + right - 1 <= max_run)


def dataset_spec(root):
    with open(os.path.join(root, "dataset.json")) as f:
        return json.load(f)


def concat(first, others):
    """One training split from several datasets' splits (frames in order: first's, then each other's).

    The arrays are copied once; the inputs are left as they were.
    """
    if not others:
        return first
    parts = [first, *others]
    out = Split.__new__(Split)
    out.root = "+".join(p.root for p in parts)
    out.split = first.split
    out.ids = [f"{i}:{fid}" for i, p in enumerate(parts) for fid in p.ids]
    for k in ("rgb", "prev", "depth", "seg"):
        setattr(out, k, np.concatenate([getattr(p, k) for p in parts]))
    out.litter = [b for p in parts for b in p.litter]
    out.wall = [b for p in parts for b in p.wall]
    return out


def subset(split, n):
    """First n frames of a split (for quick debugging runs)."""
    if n is None or n >= len(split):
        return split
    for k in ("rgb", "prev", "depth", "seg"):
        setattr(split, k, getattr(split, k)[:n])
    split.ids = split.ids[:n]
    split.litter = split.litter[:n]
    split.wall = split.wall[:n]
    return split
