#!/usr/bin/env python3
"""Reference SLIC runs with scikit-image for ``sim bench slic``.

Reads the manifest written by the Rust bench (``manifest.json``), and for
every image listed there:

1. loads the 16-bit millimetre depth PNG and turns it into the same feature
   the navigator's SLIC uses: ``depth_m / depth_scale_m``, with pixels
   without a measurement (0 mm) set to ``invalid_feature`` (0.0);
2. runs ``skimage.segmentation.slic(feature, n_segments=K,
   compactness=m_eff, channel_axis=None, start_label=0,
   enforce_connectivity=True, max_num_iter=N, min_size_factor=f)`` once to
   warm up and then ``repetitions`` times, timing each call with
   ``time.perf_counter`` (single thread: skimage's SLIC is single-threaded
   Cython; BLAS/OpenMP threads are pinned to 1 anyway);
3. writes the label map as ``<output_dir>/<id>.npy`` (uint32, shape (H, W))
   and all timings to ``<output_dir>/timings.json``.

Compactness: skimage rescales its input to [0, 1] by the image's own minimum
and maximum before clustering, which would make the same ``m`` mean something
different on every frame. The navigator's SLIC uses the fixed scale instead.
Since skimage's distance is ``(d_feature / m)^2 + (d_xy / S)^2``, scaling the
feature by ``1 / range`` is undone exactly by passing ``m_eff = m / range``
(``range`` = max - min of the feature image; ``m`` when the image is
constant): both sides then minimise the same distance. ``m_eff`` is recorded
per image.

The run is deterministic: slic without a mask seeds on a regular grid and uses
no random numbers; the NumPy generator is seeded anyway.

Exit status: 0 on success, 2 on bad input, 3 when scikit-image (or NumPy /
imageio) is not installed (install with
``pip install -r tools/requirements-bench.txt``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

# Pin worker threads before NumPy loads (skimage's SLIC itself is serial).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

INSTALL_HINT = "pip install -r tools/requirements-bench.txt"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Run scikit-image SLIC on the depth images of a `sim bench slic` manifest.",
        epilog=f"Requirements: {INSTALL_HINT}",
    )
    p.add_argument("--manifest", required=True, type=Path, help="manifest.json written by `sim bench slic`")
    p.add_argument(
        "--out-dir",
        type=Path,
        default=None,
        help="where label maps and timings.json go (default: the manifest's output_dir, "
        "relative to the manifest)",
    )
    p.add_argument("--repetitions", type=int, default=None, help="timed calls per image (default: from the manifest)")
    p.add_argument(
        "--no-range-correction",
        action="store_true",
        help="pass the manifest's compactness unchanged instead of dividing it by the feature range",
    )
    return p.parse_args(argv)


def load_feature(path: Path, depth_scale_m: float, invalid_feature: float, np, iio):
    """Depth PNG (uint16 mm, 0 = none) -> float32 feature image."""
    mm = iio.imread(path)
    if mm.ndim != 2 or mm.dtype != np.uint16:
        raise ValueError(f"{path}: expected a single-channel 16-bit PNG, got {mm.dtype} {mm.shape}")
    depth_m = mm.astype(np.float32) / np.float32(1000.0)
    feature = depth_m / np.float32(depth_scale_m)
    feature[mm == 0] = np.float32(invalid_feature)
    return feature


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        import imageio.v3 as iio
        import numpy as np
        import skimage
        from skimage.segmentation import slic
    except ImportError as e:
        print(f"scikit-image comparison unavailable ({e}); install with: {INSTALL_HINT}", file=sys.stderr)
        return 3

    try:
        manifest = json.loads(args.manifest.read_text())
    except (OSError, ValueError) as e:
        print(f"cannot read manifest {args.manifest}: {e}", file=sys.stderr)
        return 2
    base = args.manifest.parent
    out_dir = args.out_dir or base / manifest.get("output_dir", "skimage")
    out_dir.mkdir(parents=True, exist_ok=True)
    reps = args.repetitions or int(manifest["repetitions"])
    if reps < 1:
        print("repetitions must be >= 1", file=sys.stderr)
        return 2
    np.random.seed(0)

    k = int(manifest["num_superpixels"])
    m = float(manifest["compactness"])
    n_iter = int(manifest["max_num_iter"])
    min_size_factor = float(manifest["min_size_factor"])
    scale = float(manifest["depth_scale_m"])
    invalid = float(manifest["invalid_feature"])

    results = []
    for entry in manifest["images"]:
        path = base / entry["depth_png"]
        try:
            feature = load_feature(path, scale, invalid, np, iio)
        except (OSError, ValueError) as e:
            print(f"cannot load {path}: {e}", file=sys.stderr)
            return 2
        if feature.shape != (entry["height"], entry["width"]):
            print(f"{path}: shape {feature.shape} does not match the manifest", file=sys.stderr)
            return 2
        value_range = float(feature.max() - feature.min())
        m_eff = m if args.no_range_correction or value_range == 0.0 else m / value_range

        def run():
            return slic(
                feature,
                n_segments=k,
                compactness=m_eff,
                max_num_iter=n_iter,
                channel_axis=None,
                start_label=0,
                enforce_connectivity=True,
                min_size_factor=min_size_factor,
            )

        labels = run()  # warm-up
        times_ms = []
        for _ in range(reps):
            t0 = time.perf_counter()
            labels = run()
            times_ms.append((time.perf_counter() - t0) * 1e3)
        name = f"{entry['id']}.npy"
        np.save(out_dir / name, np.ascontiguousarray(labels, dtype=np.uint32))
        results.append(
            {
                "id": entry["id"],
                "width": int(feature.shape[1]),
                "height": int(feature.shape[0]),
                "labels_npy": name,
                "times_ms": times_ms,
                "median_ms": statistics.median(times_ms),
                "num_segments": int(len(np.unique(labels))),
                "feature_range": value_range,
                "compactness_passed": m_eff,
            }
        )

    timings = {
        "skimage_version": skimage.__version__,
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "repetitions": reps,
        "range_correction": not args.no_range_correction,
        "images": results,
    }
    tmp = out_dir / ".timings.json.partial"
    tmp.write_text(json.dumps(timings, indent=2))
    tmp.replace(out_dir / "timings.json")
    print(f"skimage {skimage.__version__}: {len(results)} images, timings in {out_dir / 'timings.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
