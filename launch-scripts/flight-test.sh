#!/usr/bin/env bash
# A multi-surface flight test: the node steps three surfaces with different
# free play (launch-scripts/flight-test.toml); the driver flies a test-point
# sequence (stabilised holds at rising airspeeds, accelerations between them,
# a 1° stick rap on the stabilator at each point); everything is recorded,
# and the recording is replayed bit for bit at the end.
#
#   launch-scripts/flight-test.sh [--quick] [--record-dir DIR]
#
# --quick: 1 s test points into a temporary directory (the CI smoke).
# DDS stays on loopback, in its own domain.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/freeplay
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-74}"
hold=6; accel=2; dir=recordings; cleanup=""
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) hold=1; accel=10; dir=$(mktemp -d); cleanup=$dir ;;
    --record-dir) dir=$2; shift ;;
    *) echo "usage: $0 [--quick] [--record-dir DIR]"; exit 2 ;;
  esac
  shift
done
points=(35 45 55 65 75)
profile=""; raps=""; t=0; prev=""
for u in "${points[@]}"; do
  if [ -n "$prev" ]; then
    profile="$profile,ramp:$prev:$u:$accel"
    t=$(python3 -c "print($t + ($u - $prev) / $accel)")
  fi
  profile="${profile:+$profile,}hold:$u:$hold"
  raps="$raps --command pulse:$(python3 -c "print($t + $hold / 2)"):0.05:1"
  t=$(python3 -c "print($t + $hold)")
  prev=$u
done
total=$(python3 -c "print(int($t) + 3)")
before=$(ls "$dir"/*.mcap 2>/dev/null | sort || true)
echo "flight test: test points ${points[*]} m/s, $hold s each; surfaces stabilator 0.3°, elevator 1.0°, rudder 0.05°; recording to $dir"
$bin run --config launch-scripts/flight-test.toml --record-dir "$dir" --duration "$total" &
node=$!
trap 'kill -INT $node 2>/dev/null || true' EXIT
sleep 1
# shellcheck disable=SC2086
$bin drive --profile "$profile" --surface stabilator $raps
wait $node
trap - EXIT
new=$(comm -13 <(echo "$before") <(ls "$dir"/*.mcap | sort))
# shellcheck disable=SC2086
$bin replay --check --parts $new
[ -z "$cleanup" ] || rm -rf "$cleanup"
