#!/usr/bin/env bash
# The main job. Until the live ROS 2 node lands (issue 3), this runs the
# offline model through the nonlinear flutter boundary of the thesis' cubic
# section: the linear flutter speed, then one time history per airspeed,
# showing rest below the onset and limit-cycle oscillation above it.
# --quick shortens the runs (used by the test script as a smoke).
set -euo pipefail
cd "$(dirname "$0")/.."
duration=3e5
[ "${1:-}" = "--quick" ] && duration=3e4
cargo build --release --quiet
bin=target/release/freeplay

$bin flutter
echo
echo "Cubic pitch spring C1 = 0.01, C3 = 50 (thesis 'user defined'), θ(0) = −3°, τ to $duration:"
printf '  %-6s %-10s %-14s %s\n' "V" "state" "amplitude/°" "fixed points"
for v in 1.00 1.10 1.12 1.13 1.17 1.30 1.60 2.00; do
  $bin simulate --stiffness cubic:0.01,50 --speed "$v" --duration "$duration" --json \
    | FREEPLAY_V="$v" python3 -c '
import json, os, sys
d = json.load(sys.stdin)
s = d["steady"]
n = len(s["pitch_peaks"])
state = "rest" if n == 1 else ("LCO p%d" % (n // 2) if n <= 16 else "irregular")
print("  %-6s %-10s %-14.4f %d" % (os.environ["FREEPLAY_V"], state, s["amplitude"] * 57.29577951308232, n))
'
done
