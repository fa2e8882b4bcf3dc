#!/usr/bin/env bash
# Regenerates the committed recordings (recordings/*.mcap) with the live node
# and the flight-test driver, 10 times faster than real time in simulated
# time that the driver follows on /clock (--real-time-factor F to change;
# 1 = real time, about 1.5 minutes), then checks each with `freeplay replay
# --check`.
#
# Regenerate ONLY after a deliberate change of the model or of the outputs
# (and say so in the commit). A failing replay of an unchanged recording is a
# regression: fix the code, not the recording.
#
#   launch-scripts/make-recordings.sh [--out DIR] [--real-time-factor F] [NAME…]    (default: all of them, into recordings/)
#
# DDS stays on loopback, in a private domain.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/freeplay
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-77}"
out=recordings; rtf=10
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --real-time-factor) rtf=$2; shift 2 ;;
    *) break ;;
  esac
done
mkdir -p "$out"

# name | seconds of node time | driver arguments ("" = no driver: the
# configured initial airspeed holds)
table=(
  "linear-flutter|18|--profile hold:70:2,ramp:70:95:2.5,hold:95:6 --surface stabilator --command pulse:1:0.05:1 --command pulse:12.5:0.05:1"
  "cubic-v1.3|15|"
  "cubic-v1.0|15|"
  "freeplay-ramp|19|--profile hold:47.1238898038469:2,ramp:47.1238898038469:81.68140899333463:2.5,hold:81.68140899333463:2"
  "two-surfaces|14|--profile hold:62.83185307179586:12 --surface left --command step:5:1"
  "freeplay-turbulence|18|--profile hold:40:2,turb:moderate,ramp:40:70:2.5,turb:1.0,hold:70:4"
)

want=("$@")
for row in "${table[@]}"; do
  IFS='|' read -r name seconds drive <<<"$row"
  if [ ${#want[@]} -gt 0 ] && [[ ! " ${want[*]} " == *" $name "* ]]; then
    continue
  fi
  tmp=$(mktemp -d)
  echo "== $name ($seconds s)"
  # With a driver: it starts first and sets the node's start
  # (--start-on-input), then follows the node's /clock.
  start=()
  if [ -n "$drive" ]; then
    # shellcheck disable=SC2086
    timeout $((seconds + 30)) $bin drive --use-sim-time true $drive >/dev/null 2>&1 &
    driver=$!
    start=(--start-on-input)
  fi
  $bin run --config "launch-scripts/recordings/$name.toml" --duration "$seconds" --real-time-factor "$rtf" --sim-time "${start[@]}" --record-dir "$tmp" >"$tmp/node.out" 2>"$tmp/node.err" \
    || { cat "$tmp/node.err"; exit 1; }
  if [ -n "$drive" ]; then kill $driver 2>/dev/null || true; wait $driver 2>/dev/null || true; fi
  files=("$tmp"/*.mcap)
  if [ ${#files[@]} -ne 1 ]; then echo "expected one file, got ${files[*]}"; exit 1; fi
  mv "${files[0]}" "$out/$name.mcap"
  grep -E "STABLE|LCO|IRREGULAR|DIVERGENT" "$tmp/node.out" | head -8 || true
  $bin replay --check "$out/$name.mcap"
  ls -l "$out/$name.mcap"
  rm -rf "$tmp"
done
