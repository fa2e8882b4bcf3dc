#!/usr/bin/env bash
# The main job: the live node on its built-in default surface (a stabilator
# with 0.3° of free play), driven through a flight-test airspeed profile that
# crosses the nonlinear flutter speed, with stick raps to excite it. The node
# prints a line per detector state change (airspeed, state, amplitude,
# frequency, flutter margin): watch the flag go up as the airspeed passes the
# LCO onset, well below the linear flutter airspeed (≈ 87 m/s).
#
# Everything is recorded to recordings/<surface>-<UTC time>.mcap; the path is
# printed at the end, with the command that replays it bit for bit.
#
# DDS stays on loopback, in its own domain. --quick shortens the profile and
# records to a temporary directory (the test script's smoke). --offline runs
# the offline analyses instead.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  ""|--quick|--offline) ;;
  -h|--help)
    sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'
    echo
    echo "usage: bash launch-scripts/demo.sh [--quick | --offline | --help]"
    exit 0 ;;
  *) echo "demo.sh: unknown option $1 (try --help)" >&2; exit 2 ;;
esac
cargo build --release --quiet
bin=target/release/freeplay

if [ "${1:-}" = "--offline" ]; then
  $bin flutter
  for v in 1.00 1.12 1.13 1.17 1.30 2.00; do
    $bin simulate --stiffness cubic:0.01,50 --speed "$v" --duration 3e4 --until-steady | sed -n '1p;5,6p'
  done
  exit 0
fi

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-73}"
record_dir=recordings
if [ "${1:-}" = "--quick" ]; then
  record_dir=$(mktemp -d)
  profile="hold:30:1,ramp:30:75:15,hold:75:2"
  raps="--command pulse:0.5:0.05:1 --command pulse:2.5:0.05:1"
else
  profile="hold:30:4,ramp:30:80:1.5,hold:80:6"
  raps=""
  for t in 2 8 14 20 26 32 38; do raps="$raps --command pulse:$t:0.05:1"; done
fi
total=$(python3 -c "
segs='$profile'.split(',')
t=0
for s in segs:
    f=s.split(':')
    t+= float(f[2]) if f[0]=='hold' else abs(float(f[2])-float(f[1]))/float(f[3])
print(int(t)+3)")

echo "freeplay demo: node + flight-test driver (profile $profile), DDS on loopback, domain $ROS_DOMAIN_ID"
$bin run --record-dir "$record_dir" --duration "$total" &
node=$!
trap 'kill -INT $node 2>/dev/null || true' EXIT
sleep 1
# shellcheck disable=SC2086
$bin drive --profile "$profile" $raps
wait $node
trap - EXIT
if [ "${1:-}" = "--quick" ]; then
  # The smoke also checks that what it recorded replays bit for bit.
  $bin replay --check "$record_dir"/*.mcap
  rm -rf "$record_dir"
fi
