#!/usr/bin/env bash
# Issue 24's injected-cause tests, N times (default 10): another process's busy loop on
# the plant's CPU (host_other_process, named), a busy bridge thread (rig_contention,
# named), SIGSTOP of the plant (the plant's share printed). They assert >= 90 % of the
# window on the true cause, which the host moves, so they are ignored by the test command
# and measured here. Prints one line per run and test, then the pass counts.
#   tools/scripts/cause-tests.sh [N]
set -uo pipefail
n=${1:-10}
cd "$(dirname "$0")/../.."
cargo test --release -p seat-systests --test rig --no-run >/dev/null 2>&1 || { echo "cause-tests: build failed"; exit 1; }
bin=$(ls -t target/release/deps/rig-* | grep -v '\.d$' | head -1)
declare -A pass
for i in $(seq 1 "$n"); do
  for t in another_process_holding_the_plants_cpu_is_named a_busy_thread_of_the_bridge_is_the_rigs_contention a_stopped_plant_is_blamed_on_the_plant; do
    out=$("$bin" --exact "timing::$t" --include-ignored --nocapture 2>&1)
    ok=no
    echo "$out" | grep -q "test result: ok. 1 passed" && ok=yes
    if [ "$t" = a_stopped_plant_is_blamed_on_the_plant ] && [ $ok = yes ]; then
      # The suite asks for one plant miss; the >= 90 % share is judged here.
      ok=$(echo "$out" | awk '/plant.s share:/ {print ($3 * 10 >= $5 * 9 && $5 >= 1) ? "yes" : "no"; exit}')
    fi
    if [ "$ok" = yes ]; then r=pass; pass[$t]=$(( ${pass[$t]:-0} + 1 )); else r=FAIL; fi
    echo "run $i $t: $r $(echo "$out" | grep -m1 -E "share|of [0-9]+" | cut -c1-160)"
  done
done
for t in "${!pass[@]}"; do echo "cause-tests: $t: ${pass[$t]} of $n"; done
