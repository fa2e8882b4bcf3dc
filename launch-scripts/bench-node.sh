#!/usr/bin/env bash
# Benchmarks of the live node (issue 3), printed as a markdown table:
#  0. the machine itself: `freeplay bench --stall-probe` spins on the CPU the
#     node's loop would use and counts the gaps when it did not run (host
#     preemption of this VM), over the same 60 s as the loop timing;
#  1. loop timing at 1 kHz over 60 s, idle: step period p50/p99/max, overruns,
#     with `[node] wait = "spin"` (pinned busy-wait) and the default "sleep";
#  2. latency from an airspeed published by an Eclipse Cyclone DDS peer to
#     the first state reflecting it, received by the peer (1000 samples, each
#     at a random phase of the 1 ms step), split at the node's publication
#     (the source timestamp) into in and out, in both wait modes, the peer
#     blocking on a WaitSet (as a user's peer would) and keeping Python's IDL
#     codec off the clock (CDR serialised before the send, states timed on
#     arrival, as a C or C++ peer's negligible codec would be); then, in spin
#     mode, the same peer with Python's codec on the clock (a Python user's
#     peer), to show that share;
#     Then the same over Zenoh, in both wait modes (an eclipse-zenoh peer,
#     also the router);
#  3. capacity at 1 kHz (spin mode, state decimated to 1 Hz), over 10 s each:
#     overruns and the work per step (p99), up to the open-file limit (about
#     ten descriptors a surface, mostly RustDDS sockets);
#  4. recorder overhead: CPU time of the node (whole process, user + system)
#     over 15 s without and with MCAP recording (three alternating pairs,
#     the median reported), and the bytes it recorded;
#  5. the local iceoryx2 path: one-way latency from the real-time thread to
#     `freeplay monitor --bench` (busy-polling) and the sample rate it
#     sustains per surface, 100 surfaces at 1 kHz: three runs of 5 s, the
#     median p99 reported with the others.
# Each latency row waits first for a quiet host: a p99 of 1000 samples is
# their tenth worst, and one burst of this VM's stalls (item 0: up to 80 gaps
# over 1 ms in 5 s here) decides it whatever the node does. Before each row,
# 3 s stall probes of every CPU (`--all-cpus`: the peer and the node's I/O
# threads live beside the step loop's) run until one counts at most 1 gap over 1 ms
# (FREEPLAY_BENCH_QUIET_GAPS), for up to 120 s (FREEPLAY_BENCH_QUIET_WAIT_S),
# then the row runs anyway; the report names each row's probe and the loop's
# own overruns during the row, so a stalled row shows as one.
# --quick: 5 s, 200 samples, two capacity points, 3 s recordings, no quiet
# wait (the CI smoke).
# --into FILE: also write the node section into FILE (BENCHMARKS.md) in
# place of its node section, naming this run's date and commit.
# DDS stays on loopback. Needs .venv (launch-scripts/test.sh makes it).
set -euo pipefail
cd "$(dirname "$0")/.."
quick=""; into=""
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1 ;;
    --into) into=${2:?--into needs a file}; shift ;;
    -h|--help) sed -n '2,/^set -e/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench-node: unknown argument $1 (--quick, --into FILE)" >&2; exit 2 ;;
  esac
  shift
done
cargo build --release --quiet
bin=target/release/freeplay
py=${FREEPLAY_PYTHON:-.venv/bin/python}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-91}
export CYCLONEDDS_URI='<General><Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
timing_s=60; samples=1000; capacity="250 500 1000 1500 1800"; capacity_s=10; record_s=15; local_s=5; local_n=100
# Every surface holds about ten descriptors (RustDDS sockets, iceoryx2
# services): the open-file limit caps the sweep. The node raises its soft
# limit to the hard one itself.
quiet_gaps=${FREEPLAY_BENCH_QUIET_GAPS:-1}; quiet_wait_s=${FREEPLAY_BENCH_QUIET_WAIT_S:-120}
if [ -n "$quick" ]; then timing_s=5; samples=200; capacity="10 100"; capacity_s=2; record_s=3; local_s=2; local_n=10; quiet_wait_s=0; fi
printf '[node]\nwait = "spin"\n' > "$tmp/spin.toml"

field() { python3 -c "import json,sys; print(json.load(open('$1'))['$2'])"; }
# A latency row's cell: the total, then its two parts by the state's source
# timestamp (the node's time of publication): in = the peer's write to the
# node's publication (transport in, the wait for the next step boundary,
# uniform over 0-1 ms, the step), out = publication to the peer's receipt.
lat() { python3 -c "import json; d=json.load(open('$1')); f=lambda k: f\"{d[k]:.2f}\" if d.get(k) is not None else 'n/a'; print(f\"p50 {f('p50_ms')} ms, p99 {f('p99_ms')} ms, max {f('max_ms')} ms (in: p50 {f('in_p50_ms')}, p99 {f('in_p99_ms')}; out: p50 {f('out_p50_ms')}, p99 {f('out_p99_ms')} ms)\")"; }
# Waits for a quiet host (see the header) and says what it found, into $1.
quiet() {
  local waited=0 start probe gaps
  if [ "$quiet_wait_s" -eq 0 ]; then echo "no quiet wait (--quick)" > "$1"; return; fi
  start=$(date +%s)
  while :; do
    $bin bench --stall-probe 3 --all-cpus > "$tmp/quiet.json"
    gaps=$(field "$tmp/quiet.json" gaps_over_1ms)
    waited=$(( $(date +%s) - start ))
    if [ "$gaps" -le "$quiet_gaps" ] || [ "$waited" -ge "$quiet_wait_s" ]; then break; fi
    echo "bench-node: the host stalls ($gaps gaps over 1 ms in 3 s); waiting for a quiet spell (${waited} of ${quiet_wait_s} s)" >&2
  done
  if [ "$gaps" -le "$quiet_gaps" ]; then probe="host quiet after ${waited} s: $gaps gaps over 1 ms in a 3 s probe of every CPU"
  else probe="host never quiet in ${waited} s: $gaps gaps over 1 ms in the last 3 s probe of every CPU"; fi
  echo "$probe" > "$1"
}
# The host during a latency row: its quiet probe, and the node's loop.
host() { python3 -c "import json; s=json.load(open('$1')); print(f\"{open('$2').read().strip()}; the loop meanwhile {s['overruns']} overruns, worst lateness {s['worst_lateness_us']} µs\")" 2>/dev/null || echo "n/a"; }

# 0. The machine, then 1. loop timing in both wait modes, back to back.
$bin bench --stall-probe "$timing_s" > "$tmp/probe.json"
$bin run --no-record --config "$tmp/spin.toml" --duration "$timing_s" --summary-json "$tmp/timing_spin.json" > /dev/null 2>&1
$bin run --no-record --duration "$timing_s" --summary-json "$tmp/timing.json" > /dev/null 2>&1
# 2. Latency, both wait modes (a WaitSet peer, its Python codec off the
#    clock), then spin with the peer's Python codec on the clock.
for mode in spin sleep spin_pycodec; do
  if [ "$mode" = sleep ]; then cfg=(); else cfg=(--config "$tmp/spin.toml"); fi
  if [ "$mode" = spin_pycodec ]; then peer=(--python-codec); else peer=(); fi
  quiet "$tmp/quiet_$mode.txt"
  $bin run --no-record "${cfg[@]}" --duration $((samples / 100 + 15)) --summary-json "$tmp/node_$mode.json" > /dev/null 2>&1 &
  node=$!
  "$py" launch-scripts/latency_peer.py --domain "$ROS_DOMAIN_ID" --samples "$samples" "${peer[@]}" > "$tmp/latency_$mode.json"
  kill -INT "$node" 2>/dev/null || true
  wait "$node" || true
done
# 2b. The same over Zenoh (rmw_zenoh's keys; the eclipse-zenoh peer is the
#     router too), both wait modes.
zport=$((17000 + RANDOM % 2000))
for mode in spin sleep; do
  printf '[node]\nrmw = "zenoh"\nlocal_samples = false\nzenoh_connect = ["tcp/127.0.0.1:%s"]\n' "$zport" > "$tmp/zenoh_$mode.toml"
  if [ "$mode" = spin ]; then printf 'wait = "spin"\n' >> "$tmp/zenoh_$mode.toml"; fi
  rm -f "$tmp/zready"
  quiet "$tmp/quiet_z$mode.txt"
  "$py" launch-scripts/zenoh_latency_peer.py --endpoint "tcp/127.0.0.1:$zport" --domain "$ROS_DOMAIN_ID" --samples "$samples" --ready-file "$tmp/zready" > "$tmp/zlatency_$mode.json" &
  zpeer=$!
  for _ in $(seq 100); do [ -e "$tmp/zready" ] && break; sleep 0.1; done
  RMW_IMPLEMENTATION=rmw_zenoh_cpp $bin run --no-record --config "$tmp/zenoh_$mode.toml" --duration $((samples / 100 + 15)) --summary-json "$tmp/node_z$mode.json" > /dev/null 2>&1 &
  node=$!
  wait "$zpeer" || true
  kill -INT "$node" 2>/dev/null || true
  wait "$node" || true
done
# 3. Capacity.
best=0; rows=""
for n in $capacity; do
  python3 - "$n" > "$tmp/cap.toml" <<'PY'
import sys
n = int(sys.argv[1])
# No iceoryx2 samples here: their services take descriptors too, and the
# open-file limit would stop the sweep near 1400 surfaces instead of 1900.
print('[node]\nstate_decimation = 1000\nstatus_rate_hz = 1.0\nqueue_capacity = 1048576\nwait = "spin"\nlocal_samples = false\n')
for i in range(n):
    print(f'[[fleet.surfaces]]\nname = "s{i}"\nstiffness = "freeplay:{0.05 + 0.95 * i / max(n - 1, 1):.4f}"\ntheta0_deg = 1.0\n')
PY
  rm -f "$tmp/cap.json"
  if ! $bin run --no-record --config "$tmp/cap.toml" --duration "$capacity_s" --summary-json "$tmp/cap.json" > /dev/null 2> "$tmp/cap.err"; then
    rows="$rows| $n | did not start: $(tail -1 "$tmp/cap.err") (open-file limit $(ulimit -n)) |\n"
    continue
  fi
  over=$(field "$tmp/cap.json" overruns); p99=$(field "$tmp/cap.json" period_p99_us); drops=$(field "$tmp/cap.json" queue_drops)
  busy=$(field "$tmp/cap.json" busy_p99_us); busy_max=$(field "$tmp/cap.json" busy_max_us)
  rows="$rows| $n | work per step p99 $busy µs (max $busy_max µs); $over overruns, period p99 $p99 µs, $drops queue drops |\n"
  # Capacity: the work fits the step (p99 under half of it, leaving room for
  # the host); overruns are listed beside it, since this VM's stalls
  # (item 0) cause them whatever the load.
  if [ "$busy" -lt 500 ]; then best=$n; fi
done

# 4. Recorder overhead: three pairs of runs, alternating, the median pair
#    reported (one pair swings by ±10 % on this shared VM).
pairs=""
for i in 1 2 3; do
  $bin run --no-record --duration "$record_s" --summary-json "$tmp/norec$i.json" > /dev/null 2>&1
  rm -rf "$tmp/rec"
  $bin run --record-dir "$tmp/rec" --duration "$record_s" --summary-json "$tmp/rec$i.json" > /dev/null 2>&1
  pairs="$pairs $(field "$tmp/norec$i.json" cpu_s):$(field "$tmp/rec$i.json" cpu_s)"
done
read -r cpu_off cpu_on overhead all_overheads <<<"$(python3 -c "
import sys
pairs = [tuple(map(float, p.split(':'))) for p in sys.argv[1:]]
ratios = sorted((100 * (on - off) / off, off, on) for off, on in pairs)
mid = ratios[len(ratios) // 2]
print(f'{mid[1]:.3f} {mid[2]:.3f} {mid[0]:+.1f}% ' + '/'.join(f'{r[0]:+.1f}%' for r in ratios))
" $pairs)"
rec_bytes=$(python3 -c "import json; print(json.load(open('$tmp/rec1.json'))['recording']['bytes'])")
per_hour=$(python3 -c "print(f'{$rec_bytes * 3600 / $record_s / 1e6:.0f} MB')")

# 5. Local path.
python3 - "$local_n" > "$tmp/local.toml" <<'PY'
import sys
n = int(sys.argv[1])
print("[node]\nstate_decimation = 1000\nstatus_rate_hz = 1.0\n")
for i in range(n):
    print(f'[[fleet.surfaces]]\nname = "local{i}"\nstiffness = "freeplay:0.3"\ntheta0_deg = 1.0\n')
PY
$bin run --no-record --config "$tmp/local.toml" --duration $((3 * local_s + 10)) > /dev/null 2>&1 &
node=$!
sleep 2
for i in 1 2 3; do $bin monitor --bench "$local_s" --json > "$tmp/local$i.json"; done
kill -INT "$node" 2>/dev/null || true
wait "$node" || true
# The run with the median p99 stands for the three.
python3 - "$tmp" <<'PY'
import json, shutil, sys
rs = [json.load(open(f"{sys.argv[1]}/local{i}.json")) for i in (1, 2, 3)]
rs.sort(key=lambda r: r["latency_p99_us"])
median = rs[1]
median["p99_runs"] = "/".join(f"{r['latency_p99_us']:.1f}" for r in rs)
for key in ("latency_p50_us", "latency_p99_us", "latency_max_us"):
    median[key] = round(median[key], 1)
json.dump(median, open(f"{sys.argv[1]}/local.json", "w"))
PY

{
echo "## Node benchmarks ($(date -u +%Y-%m-%d), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs))"
echo
echo "| figure | measured | target |"
echo "|---|---|---|"
echo "| the machine: a bare spin loop on the loop's CPU, ${timing_s} s (\`freeplay bench --stall-probe\`) | $(field "$tmp/probe.json" gaps_over_1ms) gaps over 1 ms, $(field "$tmp/probe.json" gaps_over_100us) over 100 µs, worst $(field "$tmp/probe.json" worst_gap_us) µs | (the floor under the rows below) |"
echo "| loop at 1 kHz, ${timing_s} s idle, \`wait = \"spin\"\`: step period p50 / p99 / max | $(field "$tmp/timing_spin.json" period_p50_us) / $(field "$tmp/timing_spin.json" period_p99_us) / $(field "$tmp/timing_spin.json" period_max_us) µs, $(field "$tmp/timing_spin.json" overruns) overruns, worst lateness $(field "$tmp/timing_spin.json" worst_lateness_us) µs | p99 ≤ 100 µs error, no overrun |"
echo "| same, default \`wait = \"sleep\"\` | $(field "$tmp/timing.json" period_p50_us) / $(field "$tmp/timing.json" period_p99_us) / $(field "$tmp/timing.json" period_max_us) µs, $(field "$tmp/timing.json" overruns) overruns, worst lateness $(field "$tmp/timing.json" worst_lateness_us) µs | |"
echo "| airspeed (Cyclone peer on a WaitSet, sent at a random phase of the step, its Python codec off the clock) → first state reflecting it, spin, $(field "$tmp/latency_spin.json" measured) of $samples samples | $(lat "$tmp/latency_spin.json") | p50 ≤ 1.0 ms, p99 ≤ 1.5 ms |"
echo "| same, sleep, $(field "$tmp/latency_sleep.json" measured) of $samples samples | $(lat "$tmp/latency_sleep.json") | p50 ≤ 1.0 ms, p99 ≤ 1.5 ms |"
echo "| same over Zenoh (rmw_zenoh keys and attachments; an eclipse-zenoh peer-mode session linked to the node directly, as an rmw_zenoh node is, its callback timestamping), spin, $(field "$tmp/zlatency_spin.json" measured) of $samples samples | $(lat "$tmp/zlatency_spin.json") | p50 ≤ 1.0 ms, p99 ≤ 1.5 ms |"
echo "| same over Zenoh, sleep, $(field "$tmp/zlatency_sleep.json" measured) of $samples samples | $(lat "$tmp/zlatency_sleep.json") | p50 ≤ 1.0 ms, p99 ≤ 1.5 ms |"
echo "| same, spin, the peer with Python's IDL codec on the clock (a Python user's peer), $(field "$tmp/latency_spin_pycodec.json" measured) of $samples samples | $(lat "$tmp/latency_spin_pycodec.json") | (the peer's own share) |"
echo "| capacity at 1 kHz (spin, no iceoryx2; work per step p99 under 500 µs; ${capacity_s} s each) | $best surfaces (open-file limit $(ulimit -Hn); every surface's DDS endpoints, its reset server among them, hold descriptors) | ≥ 1000 (aim 10,000) |"
echo "| recorder overhead, 1 surface, ${record_s} s, median of 3 pairs: node CPU without / with recording | $cpu_off s / $cpu_on s ($overhead; all pairs $all_overheads) | ≤ +5 % |"
echo "| recording size at 1 kHz (zstd 3) | $per_hour per surface-hour | |"
echo "| local iceoryx2 path, $(field "$tmp/local.json" surfaces) surfaces at 1 kHz, 3 × ${local_s} s: real-time thread → monitor, one way | p50 $(field "$tmp/local.json" latency_p50_us) µs, p99 $(field "$tmp/local.json" latency_p99_us) µs (the median of three runs: $(field "$tmp/local.json" p99_runs) µs), max $(field "$tmp/local.json" latency_max_us) µs; $(python3 -c "import json; d=json.load(open('$tmp/local.json')); print(f\"{d['rate_per_surface_hz']:.0f} samples/s per surface, {d['lost_samples']} lost\")") | p99 ≤ 50 µs at 1 kHz × 100 surfaces |"
echo
# Where the time goes, by the state's stamp (its step's deadline):
# the wait for the next boundary is the floor, uniform over the 1 ms step.
split() { python3 -c "import json; d=json.load(open('$1')); f=lambda k, s=1: f\"{s * d[k]:.{1 if s == 100 else 2}f}\" if d.get(k) is not None else 'n/a'; print(f\"boundary wait p50 {f('wait_p50_ms')} / p99 {f('wait_p99_ms')} ms; {f('missed_boundary_fraction', 100)} % of airspeeds reached the node after that boundary (a step later); the step's deadline to the peer's receipt p50 {f('after_step_p50_ms')} / p99 {f('after_step_p99_ms')} ms\")"; }
echo "Where the time goes, by each state's stamp (the deadline of the step that applied the airspeed). DDS, spin: $(split "$tmp/latency_spin.json"); sleep: $(split "$tmp/latency_sleep.json"). Zenoh, spin: $(split "$tmp/zlatency_spin.json"); sleep: $(split "$tmp/zlatency_sleep.json")."
echo
echo "The host during each latency row (see the script's header): DDS, spin: $(host "$tmp/node_spin.json" "$tmp/quiet_spin.txt"); sleep: $(host "$tmp/node_sleep.json" "$tmp/quiet_sleep.txt"); spin, Python codec: $(host "$tmp/node_spin_pycodec.json" "$tmp/quiet_spin_pycodec.txt"). Zenoh, spin: $(host "$tmp/node_zspin.json" "$tmp/quiet_zspin.txt"); sleep: $(host "$tmp/node_zsleep.json" "$tmp/quiet_zsleep.txt")."
echo
echo "Capacity, each point:"
echo
echo "| surfaces | work per step, overruns, period, drops |"
echo "|---|---|"
printf "%b" "$rows"
} > "$tmp/section.md"
cat "$tmp/section.md"
# --into: this section in place of FILE's node section (as bench-all.sh
# heads it), saying that it is this run's and not the file's.
if [ -n "$into" ]; then
  python3 - "$into" "$tmp/section.md" "$(date -u '+%Y-%m-%d %H:%M UTC')" "$(git rev-parse --short HEAD 2>/dev/null || echo unknown)" <<'PY'
import re, sys
path, section, when, commit = sys.argv[1:]
text = open(path).read()
body = open(section).read().split("\n", 1)[1]
new = f"## Node (`launch-scripts/bench-node.sh`)\n\nThis section: `launch-scripts/bench-node.sh --into` on {when}, commit {commit}, after the rest of the file.\n{body}"
pattern = re.compile(r"^## Node \(.*?(?=^## |\Z)", re.S | re.M)
if not pattern.search(text):
    sys.exit(f"bench-node: {path} has no node section (## Node (...)) to replace")
text = pattern.sub(lambda m: new.rstrip("\n") + "\n\n", text, count=1)
open(path, "w").write(text)
print(f"bench-node: wrote the node section into {path}", file=sys.stderr)
PY
fi
