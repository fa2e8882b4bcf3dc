#!/usr/bin/env bash
# The live view's cost to the node: its CPU (user + system, % of one core)
# and step-loop timing with the view off, on with no client, and on with one
# client subscribed to every channel and reading as fast as it can, at the
# default 30 states a second and at every state (1 kHz). One surface (the
# built-in default), 20 s a run (3 s with --quick). Prints markdown rows.
# Needs .venv (launch-scripts/test.sh makes it). DDS on loopback only.
#
#   launch-scripts/bench-view.sh [--quick]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=20
if [ "${1:-}" = "--quick" ]; then seconds=3; fi
bin=target/release/freeplay
py=${FREEPLAY_PYTHON:-.venv/bin/python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-97}

# run LABEL VIEW_ARGS CLIENT STATE_RATE: one run; prints a table row.
n=0
run() {
  local label=$1 view=$2 client=$3 rate=$4
  n=$((n + 1))
  local name=run$n
  printf '[view]\nstate_rate_hz = %s\n' "$rate" > "$tmp/view.toml"
  # shellcheck disable=SC2086
  $bin run --duration "$seconds" --no-record --config "$tmp/view.toml" $view --summary-json "$tmp/$name.json" 2> "$tmp/$name.err" > /dev/null &
  local pid=$!
  local received="–"
  if [ "$client" = yes ]; then
    local addr=""
    for _ in $(seq 100); do
      addr=$(grep -o -m1 'on http://[0-9.:]*' "$tmp/$name.err" | sed 's|on http://||' || true)
      [ -n "$addr" ] && break
      sleep 0.1
    done
    timeout $((seconds + 30)) "$py" tests/interop/view_client.py read "ws://$addr" --seconds $((seconds - 1)) --out "$tmp/$name.client.json"
    received=$("$py" -c "import json,sys; r=json.load(open(sys.argv[1]))['received']; print(f\"{sum(r.values())} messages ({r.get('/stabilator/state', 0)} states)\")" "$tmp/$name.client.json")
  fi
  wait "$pid"
  "$py" - "$tmp/$name.json" "$seconds" "$label" "$received" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); s = float(sys.argv[2])
print(f"| {sys.argv[3]} | {100 * d['cpu_s'] / s:.1f} % | {d['overruns']} | {d['period_p99_us']} µs | {d['busy_p99_us']} µs | {sys.argv[4]} |")
PY
}

echo "| the view | node CPU (% of one core) | overruns | step period p99 | work per step p99 | the client got, in $((seconds - 1)) s |"
echo "|---|---|---|---|---|---|"
run "off" "--no-view" no 30
run "on, no client" "--view-listen 127.0.0.1:0" no 30
run "on, one client at 30 states/s" "--view-listen 127.0.0.1:0" yes 30
run "on, one client at every state (1 kHz)" "--view-listen 127.0.0.1:0" yes 1000
