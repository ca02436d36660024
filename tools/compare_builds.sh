#!/usr/bin/env bash
# Every shipped scenario with two builds of `sim`, and whether their reports
# (all but `timing`) and trajectories are identical: a behaviour check for a
# refactoring. Extra arguments go to both runs (e.g. --learned).
#
#   tools/compare_builds.sh OLD_SIM NEW_SIM OUT [sim args...]
set -uo pipefail
cd "$(dirname "$0")/.."
old=$1; new=$2; out=$3; shift 3
printf '%-28s %-7s %-7s %8s %8s  %s\n' scenario old new "old" "new" "report and trajectory"
differ=0
for f in scenarios/*.toml; do
  name=$(basename "$f" .toml)
  "$old" "$f" --frames none --quiet --out "$out/$name/old" "$@" >/dev/null 2>&1
  "$new" "$f" --frames none --quiet --out "$out/$name/new" "$@" >/dev/null 2>&1
  python3 - "$out/$name" "$name" <<'PY' || differ=1
import json, sys, filecmp
d, name = sys.argv[1], sys.argv[2]
a, b = (json.load(open(f"{d}/{k}/report.json")) for k in ("old", "new"))
wall = [r["timing"]["wall_time_secs"] for r in (a, b)]
for r in (a, b):
    r.pop("timing")
same = a == b and filecmp.cmp(f"{d}/old/trajectory.csv", f"{d}/new/trajectory.csv", shallow=False)
keys = [k for k in a if a.get(k) != b.get(k)]
verdict = "identical" if same else "DIFFER " + ",".join(keys)
passed = lambda r: "passed" if r["passed"] else "failed"
print(f"{name:28s} {passed(a):7s} {passed(b):7s} {wall[0]:7.1f}s {wall[1]:7.1f}s  {verdict}")
sys.exit(0 if same else 1)
PY
done
exit $differ
