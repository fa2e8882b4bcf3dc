#!/usr/bin/env bash
# A multi-surface flight test: the node steps three surfaces with different
# free play (launch-scripts/flight-test.toml); the driver flies a test-point
# sequence (stabilised holds at rising airspeeds, accelerations between them,
# a 1° stick rap on the stabilator at each point); everything is recorded,
# and the recording is replayed bit for bit at the end.
#
#   launch-scripts/flight-test.sh [--quick] [--test-points] [--record-dir DIR] [--real-time-factor F]
#
# --quick: 1 s test points into a temporary directory (the CI smoke).
# --real-time-factor F: the node steps F times faster than the wall clock
#   (default 10; 1 = real time), in simulated time that the driver follows
#   on /clock, so every hold and ramp lasts its simulated seconds.
# --test-points: a flutter clearance instead: the linear-law surface
#   (launch-scripts/test-points.toml) at 52, 61, 70 and 79 m/s (0.6–0.9 of
#   its linear flutter airspeed), raps at 2 s and 4 s into each 6 s point;
#   then `freeplay analyze` prints the modes and the predicted flutter
#   airspeed and writes the V–g plot next to the recording.
# DDS stays on loopback, in its own domain.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/freeplay
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-74}"
hold=6; accel=2; dir=recordings; cleanup=""; mode=fleet; rtf=10
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) hold=1; accel=10; dir=$(mktemp -d); cleanup=$dir ;;
    --test-points) mode=points ;;
    --record-dir) dir=$2; shift ;;
    --real-time-factor) rtf=$2; shift ;;
    *) echo "usage: $0 [--quick] [--test-points] [--record-dir DIR] [--real-time-factor F]"; exit 2 ;;
  esac
  shift
done
points=(35 45 55 65 75)
config=launch-scripts/flight-test.toml
if [ "$mode" = points ]; then
  points=(52 61 70 79); accel=5; config=launch-scripts/test-points.toml
  [ "$hold" -ge 6 ] || hold=6   # ERA needs whole decays: --quick shortens nothing here
fi
profile=""; raps=""; t=0; prev=""
for u in "${points[@]}"; do
  if [ -n "$prev" ]; then
    profile="$profile,ramp:$prev:$u:$accel"
    t=$(python3 -c "print($t + ($u - $prev) / $accel)")
  fi
  profile="${profile:+$profile,}hold:$u:$hold"
  if [ "$mode" = points ]; then
    raps="$raps --command pulse:$(python3 -c "print($t + 2)"):0.05:1 --command pulse:$(python3 -c "print($t + 4)"):0.05:-1"
  else
    raps="$raps --command pulse:$(python3 -c "print($t + $hold / 2)"):0.05:1"
  fi
  t=$(python3 -c "print($t + $hold)")
  prev=$u
done
total=$(python3 -c "print(int($t) + 3)")
before=$(ls "$dir"/*.mcap 2>/dev/null | sort || true)
if [ "$mode" = points ]; then
  echo "flutter clearance: linear-law stabilator at ${points[*]} m/s, $hold s each, raps at 2 s and 4 s; recording to $dir"
else
  echo "flight test: test points ${points[*]} m/s, $hold s each; surfaces stabilator 0.3°, elevator 1.0°, rudder 0.05°; recording to $dir"
fi
# The driver first: it sends the profile's first values, which start the
# node (--start-on-input), then flies the profile on the node's /clock.
# shellcheck disable=SC2086
$bin drive --use-sim-time true --profile "$profile" --surface stabilator $raps &
driver=$!
trap 'kill -INT $driver 2>/dev/null || true' EXIT
echo "(the node at ${rtf}x real time: $total s of simulated time)"
$bin run --config "$config" --record-dir "$dir" --duration "$total" --real-time-factor "$rtf" --sim-time --start-on-input
wait $driver
trap - EXIT
new=$(comm -13 <(echo "$before") <(ls "$dir"/*.mcap | sort))
# shellcheck disable=SC2086
$bin replay --check --parts $new
if [ "$mode" = points ]; then
  # shellcheck disable=SC2086
  plot="${new%.mcap}-vg.png"
  $bin analyze $new --plot "$plot"
  echo "V–g plot: $plot"
fi
[ -z "$cleanup" ] || rm -rf "$cleanup"
