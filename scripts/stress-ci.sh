#!/usr/bin/env bash
# The test suite on a busy machine: run it RUNS times in a row (default 3) while a CPU hog keeps
# every core busy at normal priority, and print each run's result and wall time.
#
#   bash scripts/stress-ci.sh [RUNS] [-- PYTEST ARGS]     e.g. bash scripts/stress-ci.sh 1 -- -x
#
# Run it before stopping: a suite that fails one run in a few on a loaded CI machine blocks every
# landing. It uses the venv of scripts/setup.sh and the README's test command; HOGS=N sets the
# number of busy loops (default: one per core); logs go to .stress/run-<i>.log. Exit status 0
# only if every run passed.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUNS="${1:-3}"
shift $(( $# > 0 ? 1 : 0 ))
[ "${1:-}" = "--" ] && shift
HOGS="${HOGS:-$(nproc)}"
LOGS="$ROOT/.stress"
mkdir -p "$LOGS"
[ -x .venv/bin/python ] || { echo "stress: no .venv: run bash scripts/setup.sh first" >&2; exit 2; }

hogs=()
stop_hogs() { [ "${#hogs[@]}" -gt 0 ] && kill "${hogs[@]}" 2>/dev/null; wait "${hogs[@]}" 2>/dev/null; hogs=(); }
trap 'stop_hogs; exit 130' INT TERM
trap stop_hogs EXIT

failed=0
summary=()
for i in $(seq 1 "$RUNS"); do
  for _ in $(seq 1 "$HOGS"); do
    python3 -c 'while True: pass' &        # a busy loop at normal priority
    hogs+=($!)
  done
  t0=$SECONDS
  .venv/bin/python -m pytest -q test -p no:cacheprovider "$@" >"$LOGS/run-$i.log" 2>&1
  rc=$?
  wall=$((SECONDS - t0))
  stop_hogs
  result="$(grep -E '^(=+ )?[0-9]+ (passed|failed)|^=+ .*(passed|failed|error)' "$LOGS/run-$i.log" | tail -n 1)"
  line="run $i/$RUNS: exit $rc, $(printf '%d min %02d s' $((wall / 60)) $((wall % 60))), ${result:-no summary}, load during the run: $HOGS hogs"
  echo "stress: $line"
  summary+=("$line")
  if [ "$rc" -ne 0 ]; then
    failed=1
    grep -E '^(FAILED|ERROR) ' "$LOGS/run-$i.log" | sed 's/^/stress:   /'
  fi
done
echo "stress: summary"
printf 'stress:   %s\n' "${summary[@]}"
exit "$failed"
