#!/usr/bin/env python3
"""A model folder with one network replaced, to try an experiment closed loop.

    python3 tools/train/swap_model.py assets/models/experiments/litter_subpixel.json --out DIR
    CLEANBOT_MODELS=DIR sim run scenarios/dim_room_sweep.toml --learned

Copies assets/models to DIR, then puts the record's network (its `models[0]`
entry, whose `file` lies beside the record unless `--onnx` names it) in
place of the shipped network of the same name, and checks its sha256.
"""
import argparse
import hashlib
import json
import os
import shutil

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("record", help="a JSON record with a `models` list (assets/models/experiments/*.json)")
    ap.add_argument("--onnx", default=None, help="the network file (default: the entry's `onnx_file` beside the record)")
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"), help="the folder to start from")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    entry = json.load(open(args.record))["models"][0]
    onnx = args.onnx or os.path.join(os.path.dirname(os.path.abspath(args.record)), entry["onnx_file"])
    digest = hashlib.sha256(open(onnx, "rb").read()).hexdigest()
    if digest != entry["sha256"]:
        raise SystemExit(f"{onnx}: sha256 {digest}, the record says {entry['sha256']}")
    if os.path.exists(args.out):
        shutil.rmtree(args.out)
    shutil.copytree(args.models, args.out, ignore=shutil.ignore_patterns("experiments"))
    man_path = os.path.join(args.out, "manifest.json")
    man = json.load(open(man_path))
    if not any(m["name"] == entry["name"] for m in man["models"]):
        raise SystemExit(f"{args.models} has no network `{entry['name']}` to replace")
    shipped = {k: v for k, v in entry.items() if k != "onnx_file"}
    man["models"] = [shipped if m["name"] == entry["name"] else m for m in man["models"]]
    shutil.copy(onnx, os.path.join(args.out, entry["file"]))
    with open(man_path + ".tmp", "w") as f:
        json.dump(man, f, indent=1)
    os.replace(man_path + ".tmp", man_path)
    print(f"{args.out}: {entry['name']} <- {onnx}")


if __name__ == "__main__":
    main()
