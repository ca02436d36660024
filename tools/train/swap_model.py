#!/usr/bin/env python3
"""A model folder with one network replaced, to try a retrained network closed loop.

    python3 tools/train/train.py litter --data $DATA/train_v3 ... --out $DATA/litter_new
    python3 tools/train/swap_model.py $DATA/litter_new/manifest.json --out $DATA/models_try
    CLEANBOT_MODELS=$DATA/models_try sim run scenarios/dim_room_sweep.toml --learned

Copies assets/models (or --models) to --out, then puts the network of a
manifest entry in place of the shipped network of the same name (or of
`--as`), and checks its sha256. The manifest is any file with a `models`
list in the format of assets/models/manifest.json, such as the one
`train.py --out DIR` writes; the network file is the entry's `file` beside
that manifest unless `--onnx` names it. `--name` picks the entry when the
manifest holds several (default: the only one, or the first).
"""
import argparse
import hashlib
import json
import os
import shutil

REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("manifest", help="a JSON file with a `models` list (e.g. DIR/manifest.json from train.py --out DIR)")
    ap.add_argument("--name", default=None, help="the entry to take (default: the first)")
    ap.add_argument("--as", dest="as_name", default=None, metavar="SHIPPED",
                    help="replace this shipped network instead of the entry's namesake "
                         "(e.g. a `segmenter` run as wall_floor_fcn_doorways)")
    ap.add_argument("--onnx", default=None, help="the network file (default: the entry's `file` beside the manifest)")
    ap.add_argument("--models", default=os.path.join(REPO, "assets", "models"), help="the folder to start from")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    entries = json.load(open(args.manifest))["models"]
    if args.name is None:
        entry = entries[0]
    else:
        found = [m for m in entries if m["name"] == args.name]
        if not found:
            raise SystemExit(f"{args.manifest} has no entry `{args.name}` ({', '.join(m['name'] for m in entries)})")
        entry = found[0]
    onnx = args.onnx or os.path.join(os.path.dirname(os.path.abspath(args.manifest)),
                                     entry.get("onnx_file", entry["file"]))
    digest = hashlib.sha256(open(onnx, "rb").read()).hexdigest()
    if digest != entry["sha256"]:
        raise SystemExit(f"{onnx}: sha256 {digest}, the manifest says {entry['sha256']}")
    if os.path.realpath(args.out) == os.path.realpath(args.models):
        raise SystemExit("--out must be a new folder, not the one it copies (--models)")
    man = json.load(open(os.path.join(args.models, "manifest.json")))
    target = args.as_name or entry["name"]
    shipped = next((m for m in man["models"] if m["name"] == target), None)
    if shipped is None:
        raise SystemExit(f"{args.models} has no network `{target}` to replace")
    new = {k: v for k, v in entry.items() if k != "onnx_file"}
    new["name"], new["file"] = target, shipped["file"]
    if os.path.exists(args.out):
        shutil.rmtree(args.out)
    shutil.copytree(args.models, args.out)
    man["models"] = [new if m["name"] == target else m for m in man["models"]]
    shutil.copy(onnx, os.path.join(args.out, new["file"]))
    man_path = os.path.join(args.out, "manifest.json")
    with open(man_path + ".tmp", "w") as f:
        json.dump(man, f, indent=2)
        f.write("\n")
    os.replace(man_path + ".tmp", man_path)
    print(f"{args.out}: {target} <- {onnx}")


if __name__ == "__main__":
    main()
