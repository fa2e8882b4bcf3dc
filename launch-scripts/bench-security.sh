#!/usr/bin/env bash
# The cost of SROS2 security (issue 19): the live node's airspeed → state
# latency, seen by a ros2-client peer (`freeplay bench --latency-peer`,
# the only peer here that can be secured), and the node's CPU over the
# same run, with security off and then on (Enforce, a keystore from
# make-keystore.sh: authentication, AES-GCM on discovery and data).
# Prints Markdown rows for BENCHMARKS.md. On loopback, in a private domain.
#
#   bash launch-scripts/bench-security.sh [SAMPLES]      (default 1500 = 15 s)
set -euo pipefail
cd "$(dirname "$0")/.."
samples=${1:-1500}
bin=target/release/freeplay
[ -x "$bin" ] || cargo build --release --quiet
tmp=$(mktemp -d)
node_pid=""
cleanup() { [ -n "$node_pid" ] && kill "$node_pid" 2>/dev/null || true; rm -rf "$tmp"; }
trap cleanup EXIT
export ROS_DOMAIN_ID=$(( 180 + $$ % 40 )) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
bash launch-scripts/make-keystore.sh "$tmp/ks" /freeplay /freeplay_bench:peer > /dev/null
duration=$(python3 -c "print(int($samples / 100 + 12))")

measure() { # measure off|on
  local mode=$1
  (
    if [ "$mode" = on ]; then
      export ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE="$tmp/ks"
    else
      unset ROS_SECURITY_ENABLE
    fi
    $bin run --no-record --duration "$duration" --summary-json "$tmp/node_$mode.json" > "$tmp/node_$mode.out" 2> "$tmp/node_$mode.err" &
    echo $! > "$tmp/pid"
    sleep 2
    timeout $((duration + 30)) $bin bench --latency-peer "$samples" > "$tmp/lat_$mode.json"
    wait "$(cat "$tmp/pid")"
  )
}
echo "bench-security: $samples samples, security off" >&2
measure off
echo "bench-security: $samples samples, security on (Enforce)" >&2
measure on
python3 - "$tmp" "$duration" <<'PY'
import json, sys
tmp, duration = sys.argv[1], float(sys.argv[2])
row = {}
for mode in ("off", "on"):
    lat = json.load(open(f"{tmp}/lat_{mode}.json"))
    node = json.load(open(f"{tmp}/node_{mode}.json"))
    row[mode] = (lat, node)
    assert lat["secured"] == (mode == "on")
for mode, label in (("off", "security off"), ("on", "SROS2 Enforce (authenticated, AES-GCM)")):
    lat, node = row[mode]
    print(f"| airspeed (ros2-client peer) → first state, sleep, {label}, {lat['measured']} of {lat['samples']} samples | p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms; node CPU {node['cpu_s']:.2f} s over {duration:.0f} s | (the cost of security) |")
(l0, n0), (l1, n1) = row["off"], row["on"]
print(f"| the cost of security, same run | p99 {l1['p99_ms'] - l0['p99_ms']:+.2f} ms, p50 {l1['p50_ms'] - l0['p50_ms']:+.2f} ms, node CPU {100 * (n1['cpu_s'] / n0['cpu_s'] - 1):+.0f} % | (reported, no target) |")
PY
