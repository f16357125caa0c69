#!/usr/bin/env bash
# The README's test command N times in this checkout (issue 20 item 3: "10 of 10, and 10
# of 10 beside a CPU hog"), one line per run in OUT/results.txt: exit code, wall seconds,
# the load average before and after, the failing tests by name. With `hog`, one busy loop
# of another process at nice 0 runs beside every run (started here, stopped by its PID).
#   tools/scripts/test-command-runs.sh OUT [N] [hog]
set -u
out=$(mkdir -p "${1:?output folder}" && cd "$1" && pwd); n=${2:-10}; hog=${3:-}
cd "$(dirname "$0")/../.." || exit 2
cargo test --workspace --release --no-run > "$out/build.txt" 2>&1 || { echo "build failed"; exit 2; }
hog_pid=
if [ "$hog" = hog ]; then
  sh -c 'while :; do :; done' & hog_pid=$!
  trap 'kill "$hog_pid" 2>/dev/null' EXIT
fi
for i in $(seq -w 1 "$n"); do
  load0=$(cut -d' ' -f1 /proc/loadavg); t0=$(date +%s)
  cargo test --workspace --release > "$out/run-$i.txt" 2>&1
  rc=$?
  failed=$(grep -E '^    [a-z_:]+$|^test .* FAILED$' "$out/run-$i.txt" | sed 's/^test //; s/ \.\.\. FAILED//; s/^ *//' | sort -u | tr '\n' ' ')
  passed=$(grep -oE '[0-9]+ passed' "$out/run-$i.txt" | awk '{s += $1} END {print s}')
  echo "$i exit $rc secs $(($(date +%s) - t0)) passed $passed load $load0..$(cut -d' ' -f1 /proc/loadavg) ${hog:+hog }failed: ${failed:-none}" | tee -a "$out/results.txt"
done
