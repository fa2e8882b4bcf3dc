#!/usr/bin/env bash
# Replays every recording in a directory (default recordings/) with
# `freeplay replay --check`, the parts of a rotated run together. For CI:
# exits non-zero if any recording differs (1) or cannot be read (2), after
# checking them all.
#
#   launch-scripts/replay-check.sh [DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-recordings}
bin=${FREEPLAY_BIN:-target/release/freeplay}
[ -x "$bin" ] || cargo build --release --quiet
shopt -s nullglob
files=("$dir"/*.mcap)
if [ ${#files[@]} -eq 0 ]; then echo "replay-check: no .mcap files in $dir"; exit 2; fi
# Group the files by run (its run_id: the host's start time), parts in order.
groups=$(for f in "${files[@]}"; do
  "$bin" replay --summary --json "$f" | python3 -c "import json,sys; d=json.load(sys.stdin); print(d['run_id'], d['metadata']['part'], sys.argv[1])" "$f" || echo "unreadable 0 $f"
done | sort -k1,1 -k2,2n | awk '{ if ($1 != run) { if (line) print line; line = $3; run = $1 } else line = line " " $3 } END { print line }')
status=0; n=0; bad=0
while read -r run; do
  [ -n "$run" ] || continue
  n=$((n + 1))
  # shellcheck disable=SC2086
  if ! "$bin" replay --check --parts $run; then bad=$((bad + 1)); status=1; fi
done <<<"$groups"
echo "replay-check: $((n - bad)) of $n recording(s) in $dir replay bit for bit"
exit $status
