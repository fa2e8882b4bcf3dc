#!/usr/bin/env bash
# Every benchmark of the project, written as one markdown report
# (BENCHMARKS.md, or the file given): the machine, the date, each figure with
# its target and, where an issue names a peer, the peer's figure measured in
# the same run. About 55 minutes (30 of them the soak; up to 10 more while the host stalls, see bench-node.sh); not part of CI (which runs the --quick
# smoke of each benchmark). Needs .venv (launch-scripts/test.sh makes it).
#
#   launch-scripts/bench-all.sh [--quick] [OUT.md]
#
# --quick: every benchmark in its smoke form, report to a temporary file
# unless OUT.md is given (the CI smoke; figures not meaningful).
set -euo pipefail
cd "$(dirname "$0")/.."
quick=""
if [ "${1:-}" = "--quick" ]; then quick=--quick; shift; fi
out=${1:-BENCHMARKS.md}
if [ -n "$quick" ] && [ $# -eq 0 ]; then out=$(mktemp --suffix=.md); fi
speeds=0.5:4.2:0.01; sweep_tau=3e5; eval_args=""
if [ -n "$quick" ]; then speeds=1.0:1.4:0.1; sweep_tau=3e3; eval_args="--duration 3000 --speeds 1.0:1.4:0.2"; fi
cargo build --release --quiet
bin=target/release/freeplay
py=${FREEPLAY_PYTHON:-.venv/bin/python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
j() { python3 -c "import json,sys; d=json.load(open('$1')); v=eval(sys.argv[1], {}, {'d': d}); print(v)" "$2"; }

echo "bench-all: model benchmarks and replay speed (freeplay bench, with the SciPy peer)" >&2
$bin bench $quick --json --python "$py" > "$tmp/model.json"
echo "bench-all: full cubic bifurcation diagram, τ = 3e5, 371 speeds (default exp-adams, then dp45 at RelTol 1e-7)" >&2
start=$(date +%s.%N); $bin sweep --stiffness cubic:0.01,50 --speeds $speeds --duration $sweep_tau --json > "$tmp/sweep.json"; sweep_s=$(python3 -c "print(f'{$(date +%s.%N) - $start:.1f}')")
start=$(date +%s.%N); $bin sweep --method dp45 --stiffness cubic:0.01,50 --speeds $speeds --duration $sweep_tau --json > "$tmp/sweep_dp45.json"; sweep_dp45_s=$(python3 -c "print(f'{$(date +%s.%N) - $start:.1f}')")
# Airspeeds where the two diagrams classify alike, and their flutter onsets.
agree=$(python3 -c "
import json
a = json.load(open('$tmp/sweep.json'))['series'][0]; b = json.load(open('$tmp/sweep_dp45.json'))['series'][0]
same = sum(p['classification']['class'] == q['classification']['class'] for p, q in zip(a['points'], b['points']))
print(f\"{same} of {len(a['points'])} airspeeds classified alike; onset {a['nonlinear_flutter_speed']} and {b['nonlinear_flutter_speed']}\")")
start=$(date +%s.%N); $bin sweep --stiffness cubic:0.01,50 --speeds $speeds --duration $sweep_tau --until steady --json > "$tmp/steady.json"; steady_s=$(python3 -c "print(f'{$(date +%s.%N) - $start:.1f}')")
echo "bench-all: detector against the offline classifier" >&2
# shellcheck disable=SC2086
$bin detector-eval --json $eval_args > "$tmp/eval.json"
held_args=""; if [ -n "$quick" ]; then held_args="--duration 3000"; fi
# shellcheck disable=SC2086
$bin detector-eval --set held-out --json $held_args > "$tmp/eval_held.json"
echo "bench-all: detector on flights (ramps, turbulence)" >&2
$bin detector-eval --set ramps --json > "$tmp/eval_ramps.json"
$bin detector-eval --set turbulence --json > "$tmp/eval_turbulence.json"
echo "bench-all: flutter clearance from measured data (the live node through 4 test points, then analyze, clean and with sensor noise)" >&2
mkdir -p "$tmp/points"
bash launch-scripts/flight-test.sh --test-points --record-dir "$tmp/points" > "$tmp/points.log" 2>&1 || { cat "$tmp/points.log"; exit 1; }
points_file=$(ls "$tmp"/points/*.mcap)
$bin analyze "$points_file" --json > "$tmp/analyze-0.json"
for noise in 1e-4 1e-3; do
  "$py" launch-scripts/noisy_csv.py "$points_file" stabilator "$tmp/noisy-$noise.csv" --pitch-noise-rad $noise --plunge-noise-m $noise --seed 7 >/dev/null
  $bin analyze "$tmp/noisy-$noise.csv" --signal pitch_rad --signal plunge_m --json > "$tmp/analyze-$noise.json"
done
# One row per noise level: the prediction against the model's linear V_f,
# and the worst mode against the model's eigenvalues at its test point.
clearance=$(python3 -c "
import json
clean = json.load(open('$tmp/analyze-0.json'))
v_f = clean['model_linear_flutter_airspeed_m_s']
model = {round(p['airspeed_m_s']): p['model_modes'] for p in clean['test_points']}
for label, name in [('none (the node\\'s own signals)', '0'), ('1e-4 rad, 1e-4 m', '1e-4'), ('1e-3 rad, 1e-3 m', '1e-3')]:
    d = json.load(open(f'$tmp/analyze-{name}.json'))
    f = d['flutter_prediction']
    df = dz = 0.0
    for p in d['test_points']:
        for m in p['modes']:
            ref = min(model[round(p['airspeed_m_s'])], key=lambda r: abs(r['frequency_hz'] - m['frequency_hz']))
            df = max(df, abs(m['frequency_hz'] / ref['frequency_hz'] - 1))
            dz = max(dz, abs(m['damping_ratio'] - ref['damping_ratio']))
    if f is None:
        print(f\"| sensor noise {label} | no prediction ({len(d['test_points'])} points, modes {[len(p['modes']) for p in d['test_points']]}) | | within 5 % (aim 2 %) |\")
        continue
    lo, hi = f['interval_m_s']
    hi = 'no upper bound' if hi is None else f'{hi:.1f}'
    print(f\"| sensor noise {label} | {f['airspeed_m_s']:.1f} m/s ({lo:.1f}–{hi}), {f['method']}; model V_f {v_f:.1f} m/s: {100 * (f['airspeed_m_s'] / v_f - 1):+.1f} % | {len(d['test_points'])} points; worst mode {100 * df:.2f} % in frequency, {dz:.4f} in ζ | within 5 % (aim 2 %); modes 3 %, ζ 0.01 |\")
")
echo "bench-all: fuzzed decoders (mutated recordings through replay and the log reader; the binary on mutated files)" >&2
fuzz_cases=10000; fuzz_bin=200
if [ -n "$quick" ]; then fuzz_cases=64; fuzz_bin=4; fi
start=$(date +%s.%N)
FREEPLAY_FUZZ_CASES=$fuzz_cases FREEPLAY_FUZZ_BIN_CASES=$fuzz_bin cargo test --release --quiet --test fuzz -- --nocapture --test-threads 2 > "$tmp/fuzz.log" 2>&1 || { cat "$tmp/fuzz.log"; exit 1; }
fuzz_s=$(python3 -c "print(f'{$(date +%s.%N) - $start:.0f}')")
fuzz_replay=$(grep -o -m1 'fuzz: replay of.*' "$tmp/fuzz.log" | sed 's/^fuzz: //')
fuzz_binary=$(grep -o -m1 'fuzz: the binary on.*' "$tmp/fuzz.log" | sed 's/^fuzz: //')
echo "bench-all: node (loop timing, DDS latency with the Cyclone peer, capacity, recorder)" >&2
bash launch-scripts/bench-node.sh $quick > "$tmp/node.md"
echo "bench-all: the live view's cost to the node (off, on, one client)" >&2
bash launch-scripts/bench-view.sh $quick > "$tmp/view.md"
echo "bench-all: the cost of SROS2 security (latency and node CPU, off against Enforce)" >&2
bash launch-scripts/bench-security.sh "$([ -n "$quick" ] && echo 100 || echo 1500)" > "$tmp/security.md"
# The soak: 100 surfaces for 30 minutes (FREEPLAY_SOAK_MINUTES to change);
# the smoke: 10 surfaces for 40 s, rotated every 10 s.
soak_args=(--soak "${FREEPLAY_SOAK_MINUTES:-30}")
if [ -n "$quick" ]; then soak_args=(--soak 0.67 --soak-surfaces 10 --soak-rotate-s 10); fi
echo "bench-all: soak (the live node ${soak_args[*]}, bad inputs, rotation; then replay of every part)" >&2
ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-95} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $bin bench "${soak_args[@]}" --json > "$tmp/soak.json"

{
  echo "# Benchmarks"
  echo
  if [ -n "$quick" ]; then echo "**Quick smoke (\`--quick\`): these figures are not meaningful.**"; echo; fi
  echo "Measured by \`launch-scripts/bench-all.sh\` on $(date -u '+%Y-%m-%d %H:%M UTC'), commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)."
  echo "Machine: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores, $(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo), $(uname -sr)."
  echo
  echo "## Model and replay (\`freeplay bench\`)"
  echo
  echo "| figure | freeplay | peer (same run) | target |"
  echo "|---|---|---|---|"
  echo "| right-hand side, N = 9 | $(j "$tmp/model.json" "f\"{d['rhs_ns']:.1f} ns\"") | | |"
  echo "| RK4 step, N = 9, the node's matrix form (\`integrate::semilinear\`) | $(j "$tmp/model.json" "f\"{d['rk4_step_ns']:.1f} ns\"") | | ≤ 60 ns |"
  echo "| RK4 step, N = 9, generic four-stage form (\`integrate::rk4\`) | $(j "$tmp/model.json" "f\"{d['rk4_generic_step_ns']:.1f} ns\"") | | |"
  echo "| thesis-length run (τ = $(j "$tmp/model.json" "f\"{d['thesis_run']['duration_tau']:g}\""), DP45, RelTol 1e-7, cubic, V = 1.3) | $(j "$tmp/model.json" "f\"{d['thesis_run']['elapsed_s']:.3f} s, amplitude {d['thesis_run']['amplitude_rad']:.6f} rad\"") | $(j "$tmp/model.json" "f\"SciPy solve_ivp RK45 {d['scipy']['elapsed_s']:.1f} s, amplitude {d['scipy']['amplitude_rad']:.6f} rad → {d['speedup_vs_scipy']:.0f}×\" if d['speedup_vs_scipy'] else 'skipped'") | ≥ 200× |"
  echo "| replay --check, 1 surface at 1 kHz | $(j "$tmp/model.json" "f\"{d['replay']['flight_s']:.0f} s of flight in {d['replay']['check_s']:.2f} s = {d['replay']['speed_vs_real_time']:.0f}× real time\"") | | ≥ 1000× |"
  for n in 0 1; do
    echo "| the node's step per surface, $(j "$tmp/model.json" "d['surface_step'][$n]['surfaces']") surface(s) (\`Fleet::step\`: RK4, detector, sample; linear law, 50 m/s), calm → Dryden / von Kármán turbulence (σ_w 2 m/s) | $(j "$tmp/model.json" "(lambda r: f\"{r['calm_ns']:.1f} ns → {r['dryden_ns']:.1f} ns ({100 * (r['dryden_ratio_median'] - 1):+.1f} %) / {r['von_karman_ns']:.1f} ns ({100 * (r['von_karman_ratio_median'] - 1):+.1f} %); the gust's machinery alone (σ_w 1 µm/s: the detector sees still air) {r['machinery_ns']:.1f} ns ({100 * (r['machinery_ratio_median'] - 1):+.1f} %)\")(d['surface_step'][$n])") (fastest round; median of the rounds' ratios) | | within 10 % of calm |"
  done
  echo "| recording size at 1 kHz (zstd 3) | $(j "$tmp/model.json" "f\"{d['replay']['bytes_per_surface_hour'] / 1e6:.0f} MB per surface-hour\"") | | |"
  echo
  echo "## Sweeps and detector"
  echo
  echo "| figure | measured | target |"
  echo "|---|---|---|"
  echo "| full cubic diagram, $(j "$tmp/sweep.json" "len(d['series'][0]['points'])") speeds, τ = $sweep_tau, default exp-adams (tolerances 1e-10) | $sweep_s s | ≤ 60 s (371 speeds, τ = 3e5) |"
  echo "| same, \`--method dp45\`, RelTol 1e-7 (the thesis' ode45 settings) | $sweep_dp45_s s | |"
  echo "| the two diagrams | $agree | |"
  echo "| same, \`--until steady\` | $steady_s s | seconds |"
  echo "| detector vs offline classifier, $(j "$tmp/eval.json" "len(d['cases'])") cases (τ = $(j "$tmp/eval.json" "f\"{d['duration_tau']:g}\"")) | $(j "$tmp/eval.json" "f\"{100 * d['agreement']:.1f} % agreement, {d['false_alarms']} false alarms (any rise of the flag) on {d['stable_cases']} stable cases, {d['rap_false_alarms']} of them on the {d['rap_cases']} rap and step cases; {d['false_alarms_after_first_half']} by the former figure (raised after the first half)\"") | ≥ 95 %, 0 false alarms |"
  echo "| LCO flag latency after the oscillation settles | $(j "$tmp/eval.json" "f\"median {d['latency_cycles_median']:.1f}, worst {d['latency_cycles_max']:.1f} cycles\"") | ≤ 5 cycles |"
  echo "| the LCO state itself (its period named) after settling | $(j "$tmp/eval.json" "f\"median {d['lco_state_latency_cycles_median']:.1f}, worst {d['lco_state_latency_cycles_max']:.1f} cycles\"") | |"
  echo "| flags on stable cases during the transient only; state changes in all | $(j "$tmp/eval.json" "f\"{d['transient_flags']}; {sum(c['state_changes'] for c in d['cases'])}\"") | |"
  echo "| held-out cases (\`detector-eval --set held-out\`: dead bands of 0.5° and 2°, another best-fit cubic, releases from −1.5° and +4°, other raps, 3e-4 rad sensor noise), $(j "$tmp/eval_held.json" "len(d['cases'])") cases | $(j "$tmp/eval_held.json" "f\"{100 * d['agreement']:.1f} % agreement, {d['false_alarms']} false alarms on {d['stable_cases']} stable cases ({d['rap_false_alarms']} on {d['rap_cases']} rap cases); LCO flagged median {d['latency_cycles_median']:.1f}, worst {d['latency_cycles_max']:.1f} cycles after settling\"") | ≥ 95 %, 0 false alarms, ≤ 5 cycles |"
  echo "| airspeed ramps (\`detector-eval --set ramps\`: 0.5–3 m/s² through the free play's onset, δ 0.3–1°, with and without raps; the linear law through V_f with raps), $(j "$tmp/eval_ramps.json" "d['flights']") flights | $(j "$tmp/eval_ramps.json" "f\"{d['false_alarms']} false alarms on {d['stable_flights']} flights; {d['events'] - d['misses']} of {d['events']} sustained oscillations flagged, median {d['latency_median_s']:.1f} s, worst {d['latency_max_s']:.1f} s after their start or rap\"") | 0 false alarms, within 3 s |"
  echo "| turbulence (\`detector-eval --set turbulence\`: light, moderate, severe at stable airspeeds of the linear law, free play and cubic, two seeds; the free play's LCO in gusts), $(j "$tmp/eval_turbulence.json" "d['flights']") flights of 60 s | $(j "$tmp/eval_turbulence.json" "f\"{d['false_alarms'] - d['false_alarms_severe']} false alarms up to moderate, {d['false_alarms_severe']} in severe, on {d['stable_flights']} stable flights; {d['events'] - d['misses']} of {d['events']} sustained oscillations flagged, median {d['latency_median_s']:.1f} s, worst {d['latency_max_s']:.1f} s; published ζ within max(0.02, 30 %) on {d['damping_within']} of {d['damping_flights']} linear-law flights\"") | 0 up to moderate, within 5 s, ζ within max(0.02, 30 %) |"
  echo
  echo "## Fuzzed decoders (\`tests/fuzz.rs\`)"
  echo
  echo "| figure | measured | target |"
  echo "|---|---|---|"
  echo "| mutated recordings (bit flips, overwrites, cuts, splices) through the replay reader and checker, and the foreign-log reader | $fuzz_replay | ≥ 10,000, no panic |"
  echo "| CDR decoders and the configuration parser, random bytes and mutated text | $fuzz_cases cases each, no panic | no panic |"
  echo "| the binary (\`replay --check\`, \`--summary\`, \`analyze\` of a recording and of a CSV) on mutated files | $fuzz_binary | exit 0, 1 or 2 only |"
  echo "| wall time of the run | $fuzz_s s | |"
  echo
  echo "## Flutter clearance from measured data (\`freeplay analyze\`)"
  echo
  echo "The live node flies the linear-law stabilator through 4 test points (52, 61, 70, 79 m/s: 0.6–0.9 of its linear flutter airspeed), two stick raps a point (\`launch-scripts/flight-test.sh --test-points\`); \`analyze\` reads its recording, then the same pitch and plunge with Gaussian sensor noise added (\`launch-scripts/noisy_csv.py\`, as a CSV). Modes are compared with the model's eigenvalues at each point."
  echo
  echo "| signals | predicted flutter airspeed (90 % interval) | modes | target |"
  echo "|---|---|---|---|"
  echo "$clearance"
  echo
  sed 's/^## Node benchmarks.*/## Node (`launch-scripts\/bench-node.sh`)/' "$tmp/node.md"
  echo
  echo "## The live view (\`launch-scripts/bench-view.sh\`)"
  echo
  echo "The node (one surface at 1 kHz, sleep mode) with its view off (\`--no-view\`), on with no client, and on with one client (\`tests/interop/view_client.py read\`: Python \`websockets\`, on the same 2 CPUs) subscribed to every channel and reading as fast as it can, at the default 30 states a second and at every state (\`[view] state_rate_hz = 1000\`)."
  echo
  cat "$tmp/view.md"
  echo
  echo "## Security (\`launch-scripts/bench-security.sh\`)"
  echo
  echo "The live node (sleep mode) and a ros2-client peer (\`freeplay bench --latency-peer\`: distinct airspeeds at 100 Hz, the first state carrying each), with SROS2 off, then Enforce with a keystore from \`make-keystore.sh\` (authentication; discovery, data and metadata AES-GCM; RTPS signed). The Cyclone DDS peer above has no security plugins, so this peer is freeplay's own."
  echo
  echo "| figure | measured | target |"
  echo "|---|---|---|"
  cat "$tmp/security.md"
  echo
  echo "## Soak (\`freeplay bench --soak\`)"
  echo
  echo "$(j "$tmp/soak.json" "f\"The live node (\`freeplay run\`, a child process), {d['surfaces']} surfaces at 1 kHz for {d['minutes']:g} minutes; the airspeed and every surface's command at {d['input_rate_hz']:g} Hz over DDS, one message in ten NaN, negative or absurd; recording rotated every {d['rotate_s']:g} s; states published every 10th step.\"")"
  echo
  echo "| figure | measured | target |"
  echo "|---|---|---|"
  echo "| node RSS growth after warm-up (largest RSS after it less RSS at its end) | $(j "$tmp/soak.json" "f\"{d['rss_growth_after_warm_up_mib']:.3f} MiB ({d['rss_at_warm_up_mib']:.1f} MiB at {d['warm_up_s']:.0f} s, largest {d['rss_max_after_warm_up_mib']:.1f}, final {d['rss_final_mib']:.1f}; trend {d['rss_trend_mib_per_hour']:+.2f} MiB/h over {d['rss_samples']} samples)\"") | < 1 MiB |"
  echo "| queue drops, record drops | $(j "$tmp/soak.json" "f\"{d['queue_drops']}, {d['record_drops']}\"") | 0, 0 |"
  echo "| overruns (worst lateness; step period p99; work per step p99) | $(j "$tmp/soak.json" "f\"{d['overruns']} in {d['steps']} steps ({d['worst_lateness_us']} µs; {d['period_p99_us']} µs; {d['busy_p99_us']} µs)\"") | (the host's stalls: see the node section) |"
  echo "| inputs: sent good + bad; the node accepted, refused | $(j "$tmp/soak.json" "f\"{d['inputs_sent_good']} + {d['inputs_sent_bad']}; {d['inputs_accepted']}, {d['inputs_rejected']}\"") | every bad one refused |"
  echo "| recording; \`replay --check\` of every part in a row | $(j "$tmp/soak.json" "f\"{d['parts']} parts, {d['recording_mib']:.0f} MiB; {'identical' if d['replay_identical'] else 'DIFFERENT'}: {d['replay_steps']} steps, {d['replay_messages_compared']} messages in {d['replay_s']:.0f} s\"") | bit for bit |"
} > "$out"
echo "bench-all: wrote $out" >&2
cat "$out"
