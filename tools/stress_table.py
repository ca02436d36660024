#!/usr/bin/env python3
"""Every shipped scenario fault-free and under a stress profile, side by side.

    python3 tools/stress_table.py [--sim target/release/sim] [--out runs/stress]

The stress profile: 20 % of frames dropped, a 300 ms latency spike every
10 s, one 3 s camera blackout (from 20 s) and one slip burst (1.5 s of 60 %
slip, from 30 s). Each run goes to OUT/<scenario>/{clean,stress}/; the table
(collisions, litter share or distance along the wall, watchdog stops, frames
lost and refused, pass) is printed and written to OUT/stress.md. A run whose
report is complete is not run again.
"""
import argparse
import json
import os
import subprocess
import sys

STRESS = [
    "faults.drop_probability=0.2",
    "faults.latency_spike_every_secs=10.0",
    "faults.latency_spike_secs=0.3",
    "faults.blackouts=[{at_secs = 20.0, duration_secs = 3.0}]",
    "faults.slip_bursts=[{at_secs = 30.0, duration_secs = 1.5, slip = 0.6}]",
]

ROOT = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def run(sim, scenario, out, sets):
    report = os.path.join(out, "report.json")
    if os.path.exists(report):
        with open(report) as f:
            r = json.load(f)
        if r.get("status") in ("passed", "failed"):
            return r
    cmd = [sim, os.path.join(ROOT, "scenarios", scenario + ".toml"), "--quiet", "--frames", "none", "--out", out]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with open(report) as f:
        return json.load(f)


def progress(r):
    if r.get("litter"):
        l = r["litter"]
        return f"{l['collected_reachable']}/{l['reachable']} litter"
    crit = {c["name"]: c["measured"] for c in r.get("criteria", [])}
    if "distance_along_wall_m" in crit:
        return f"{crit['distance_along_wall_m']:.2f} m"
    return "-"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim", default=os.path.join(ROOT, "target/release/sim"))
    ap.add_argument("--out", default="runs/stress")
    args = ap.parse_args()
    scenarios = sorted(f[:-5] for f in os.listdir(os.path.join(ROOT, "scenarios")) if f.endswith(".toml"))
    rows = [
        "| scenario | run | passed | collisions | litter / distance | watchdog stops | frames lost | frames refused |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sc in scenarios:
        for label, sets in (("fault-free", []), ("stress", STRESS)):
            r = run(args.sim, sc, os.path.join(args.out, sc, label), sets)
            f = r.get("faults", {})
            rows.append(
                f"| {sc} | {label} | {'yes' if r.get('passed') else 'no'} | {len(r.get('collisions', []))} | "
                f"{progress(r)} | {len(f.get('watchdog_stops_secs', []))} | {f.get('frames_lost', 0)} | "
                f"{f.get('frames_refused', 0)} |"
            )
            print(rows[-1], file=sys.stderr)
    table = "\n".join(rows) + "\n"
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "stress.md"), "w") as f:
        f.write(table)
    print(table)


if __name__ == "__main__":
    main()
