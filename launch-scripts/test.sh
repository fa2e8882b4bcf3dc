#!/usr/bin/env bash
# Every test of the project, from a clean checkout: installs the Python peers
# into .venv, builds, runs the Rust tests, then a fast smoke of every
# benchmark and of the demo. This is the README's test command; .ci/run calls it.
set -euo pipefail
cd "$(dirname "$0")/.."

log() { printf '\n== %s\n' "$*"; }

log "python peers (.venv, from PyPI)"
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r launch-scripts/requirements-test.txt
export FREEPLAY_PYTHON="$PWD/.venv/bin/python"

log "tmux (the monitor's terminal test drives it)"
if ! command -v tmux >/dev/null; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
  $sudo apt-get update -qq && $sudo apt-get install -y -qq tmux
fi
tmux -V

log "iproute2 and util-linux (tests/two_hosts.rs makes network namespaces)"
if ! command -v ip >/dev/null || ! command -v nsenter >/dev/null || ! command -v unshare >/dev/null; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
  $sudo apt-get update -qq && $sudo apt-get install -y -qq iproute2 util-linux
fi
ip -V

log "openssl (tests/security.rs makes an SROS2 keystore with launch-scripts/make-keystore.sh)"
if ! command -v openssl >/dev/null; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
  $sudo apt-get update -qq && $sudo apt-get install -y -qq openssl
fi
openssl version

log "chromium (tests/view.rs loads the node's page in it, headless)"
if ! command -v chromium >/dev/null; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
  $sudo apt-get update -qq && $sudo apt-get install -y -qq chromium
fi
chromium --version

log "build"
cargo build --release --all-targets

log "clippy (warnings are errors)"
cargo clippy --release --all-targets -- -D warnings

log "cargo test"
# The tests that start nodes (DDS, iceoryx2, real-time threads) run one at
# a time: on a 2-core machine they would compete for the CPUs they measure.
# Every other test runs in parallel.
node_tests="interop services security zenoh record cli monitor two_hosts view"
parallel=()
for f in tests/*.rs; do
  name=$(basename "$f" .rs)
  case " $node_tests " in *" $name "*) ;; *) parallel+=(--test "$name") ;; esac
done
serial=()
for name in $node_tests; do serial+=(--test "$name"); done
out=$(mktemp)
trap 'rm -f "$out"' EXIT
set +e
{
  timeout 1800 cargo test --release --lib --bins "${parallel[@]}" 2>&1
  first=$?
  timeout 1800 cargo test --release "${serial[@]}" -- --test-threads=1 2>&1
  second=$?
  exit $(( first != 0 ? first : second ))
} | tee "$out"
status=${PIPESTATUS[0]}
set -e
count() { awk -v what="$1" '/^test result:/ { for (i = 1; i < NF; i++) if ($(i + 1) ~ "^" what) n += $i } END { print n + 0 }' "$out"; }
passed=$(count passed)
failed=$(count failed)
if [ "$status" -ne 0 ]; then
  echo "tests: ${passed:-0} passed, ${failed:-?} failed"
  exit "$status"
fi

log "benchmark smoke: every benchmark, quick (figures not meaningful)"
# A hang catcher: at 462b98d the quick run outgrew 600 s in CI (killed while
# progressing, in the node section's recorder step), not a timing gate.
timeout 900 bash launch-scripts/bench-all.sh --quick

log "recording generator smoke (one recording, to a temporary directory)"
rec_tmp=$(mktemp -d)
timeout 300 bash launch-scripts/make-recordings.sh --out "$rec_tmp" cubic-v1.0
rm -rf "$rec_tmp"

log "demo smoke"
timeout 300 bash launch-scripts/demo.sh --quick

log "flight-test smoke"
timeout 300 bash launch-scripts/flight-test.sh --quick

log "replay check of the committed recordings (script)"
timeout 300 bash launch-scripts/replay-check.sh recordings

echo
echo "tests: ${passed} passed, ${failed} failed"
