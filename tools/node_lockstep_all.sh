#!/usr/bin/env bash
# Every shipped scenario twice, in process and through a navigator node in
# lockstep, and whether their reports (all but `timing`) and trajectories are
# identical. Needs release builds of `sim` (--features sim/offload) and
# `cleanbot-node`.
#
#   tools/node_lockstep_all.sh [OUT]      (default target/node_lockstep)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/node_lockstep}"
endpoint="tcp/127.0.0.1:7471"
rm -rf "$out"
mkdir -p "$out"
target/release/cleanbot-node --listen "$endpoint" --models assets/models 2> "$out/node.log" &
node_pid=$!
trap 'kill $node_pid 2>/dev/null || true' EXIT
differ=0
printf '%-28s %-8s %9s %9s  %s\n' scenario result "in proc" "via node" "report and trajectory"
for f in scenarios/*.toml; do
  name=$(basename "$f" .toml)
  status_a=0; status_b=0
  target/release/sim "$f" --frames none --quiet --out "$out/$name/in_process" 2>/dev/null || status_a=$?
  target/release/sim "$f" --frames none --quiet --out "$out/$name/node" --navigator "$endpoint" 2>/dev/null || status_b=$?
  same=$(python3 - "$out/$name" <<'PY'
import json, sys, filecmp
d = sys.argv[1]
a, b = (json.load(open(f"{d}/{k}/report.json")) for k in ("in_process", "node"))
wall = [r["timing"]["wall_time_secs"] for r in (a, b)]
for r in (a, b):
    r.pop("timing")
same = a == b and filecmp.cmp(f"{d}/in_process/trajectory.csv", f"{d}/node/trajectory.csv", shallow=False)
print(("identical" if same else "DIFFER"), "%.1f %.1f" % tuple(wall), "passed" if a["passed"] else "failed")
PY
)
  read -r verdict wa wb passed <<<"$same"
  printf '%-28s %-8s %8ss %8ss  %s\n' "$name" "$passed" "$wa" "$wb" "$verdict"
  [ "$verdict" = identical ] || differ=1
  [ "$status_a" = "$status_b" ] || differ=1
done
exit $differ
