#!/usr/bin/env bash
# The navigator node and the simulator on two hosts of a network: two Linux
# network namespaces joined by a veth pair (10.77.0.1 the node, 10.77.0.2 the
# robot), with `tc netem` adding delay and loss on both ends where the kernel
# has it (default 20 ms +- 10 ms and 1 % loss each way). Runs `sim bench link`
# across it and prints the table.
#
#   sudo tools/netns_link.sh [--quick] [--netem "delay 20ms 10ms loss 1%"]
#
# Needs root (ip netns), release builds of `sim` (with --features sim/offload)
# and `cleanbot-node` in target/release.
set -euo pipefail
cd "$(dirname "$0")/.."

quick=""
netem="delay 20ms 10ms loss 1%"
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick="--quick" ;;
    --netem) netem="$2"; shift ;;
    *) echo "usage: $0 [--quick] [--netem SPEC]" >&2; exit 2 ;;
  esac
  shift
done
[ "$(id -u)" = 0 ] || { echo "error: network namespaces need root" >&2; exit 1; }
for b in target/release/sim target/release/cleanbot-node; do
  [ -x "$b" ] || { echo "error: $b is missing: cargo build --release --features sim/offload -p sim -p cleanbot-node" >&2; exit 1; }
done

node_ns="cleanbot_node_$$"
robot_ns="cleanbot_robot_$$"
node_pid=""
cleanup() {
  [ -n "$node_pid" ] && kill "$node_pid" 2>/dev/null || true
  ip netns del "$node_ns" 2>/dev/null || true
  ip netns del "$robot_ns" 2>/dev/null || true
}
trap cleanup EXIT

ip netns add "$node_ns"
ip netns add "$robot_ns"
ip link add "cbn$$" type veth peer name "cbr$$"
ip link set "cbn$$" netns "$node_ns"
ip link set "cbr$$" netns "$robot_ns"
ip -n "$node_ns" addr add 10.77.0.1/24 dev "cbn$$"
ip -n "$robot_ns" addr add 10.77.0.2/24 dev "cbr$$"
for ns in "$node_ns" "$robot_ns"; do ip -n "$ns" link set lo up; done
ip -n "$node_ns" link set "cbn$$" up
ip -n "$robot_ns" link set "cbr$$" up

ip netns exec "$node_ns" target/release/cleanbot-node --listen tcp/10.77.0.1:7447 --models assets/models \
  2> target/netns_node.log &
node_pid=$!
bench() {
  ip netns exec "$robot_ns" env XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}" \
    target/release/sim bench link $quick --endpoint "$1" --out "$2"
}

echo "== veth between two network namespaces, unshaped"
bench tcp/10.77.0.1:7447 target/netns_link/plain

if [ -n "$netem" ]; then
  # shellcheck disable=SC2086
  if err=$(ip netns exec "$node_ns" tc qdisc add dev "cbn$$" root netem $netem 2>&1) \
     && err=$(ip netns exec "$robot_ns" tc qdisc add dev "cbr$$" root netem $netem 2>&1); then
    echo "== the same with netem $netem, each way"
    bench tcp/10.77.0.1:7447 target/netns_link/netem
  else
    # No netem: a user-space relay in the robot's namespace delays each
    # direction instead (loss cannot be emulated above TCP).
    echo "== this kernel refuses netem ($err)"
    echo "== the same through tools/delay_relay.py: 20 ms +- 10 ms each way, no loss"
    ip netns exec "$robot_ns" python3 tools/delay_relay.py 7448 10.77.0.1:7447 --delay-ms 20 --jitter-ms 10 &
    relay_pid=$!
    sleep 1
    bench tcp/127.0.0.1:7448 target/netns_link/relay
    kill "$relay_pid" 2>/dev/null || true
  fi
fi
