#!/usr/bin/env bash
# The rig's cost and misses, two builds interleaved (issue 24): PAIRS pairs (default 3) of
# D-second runs (default 60) of the README's main job, OLD then NEW, each with cyclictest
# (rt-tests) beside it as an independent host floor, and its own CPU time: what one bare
# 1 kHz waker costs on this host, the unit of the rig's cost. Per run: misses, the rig's CPU (with
# and without the probe), the probe's, per member, misses by cause; then the NEW/OLD ratios
# of each pair and their median.
#   OLD=/path/main/target/release NEW=target/release tools/scripts/ab_cost.sh OUT
# OLD_ARGS / NEW_ARGS: extra flags of each variant's `bridge run` (e.g. NEW_ARGS="--spin-us 0",
# OLD=NEW: one build, two settings).
set -u
here=$(cd "$(dirname "$0")" && pwd)
out=${1:?output folder}; D=${D:-60}; PAIRS=${PAIRS:-3}
mkdir -p "$out"
for i in $(seq 1 "$PAIRS"); do
  for v in old new; do
    if [ $v = old ]; then B=$OLD; X=${OLD_ARGS:-}; else B=$NEW; X=${NEW_ARGS:-}; fi
    # cyclictest's own CPU time (its children's rusage, s) into ct-V-I.cpu: what one bare
    # 1 kHz waker costs on this host in the same window, the floor of the rig's cost.
    python3 -c 'import resource, subprocess, sys
subprocess.run(sys.argv[2:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
r = resource.getrusage(resource.RUSAGE_CHILDREN)
open(sys.argv[1], "w").write(f"{r.ru_utime + r.ru_stime}\n")' "$out/ct-$v-$i.cpu" \
      cyclictest -t1 -i1000 -l$((D*1000)) -q -h 20000 --histfile="$out/ct-$v-$i.hist" &
    ct=$!
    # shellcheck disable=SC2086 # the extra flags split into words on purpose
    "$B/bridge" run --excitation EM3 --control active --duration "$D" --out "$out/$v-$i" --quiet $X >"$out/$v-$i.log" 2>&1
    echo "exit $?" >> "$out/$v-$i.log"
    wait $ct
    echo "$v $i cyclictest: $(python3 "$here/cyclictest_hist.py" "$out/ct-$v-$i.hist"); its CPU $(python3 -c "print(f'{100 * float(open(\"$out/ct-$v-$i.cpu\").read()) / $D:.2f}')") % of a core"
  done
done
python3 - "$out" "$PAIRS" <<'PY'
import json, sys, statistics
out, pairs = sys.argv[1], int(sys.argv[2])
def row(v, i):
    r = json.load(open(f"{out}/{v}-{i}/report.json"))
    c = r["cpu"]
    by = {k: n for k, n in r.get("deadline_misses_by_cause", {}).items() if n}
    print(f"{v} {i}: exit {r['exit_code']} misses {r['deadline_misses']} safe {r['safe_state']['ticks']} "
          f"rig cpu {c['total_pct_of_core']:.2f} % (without probe {c.get('total_without_probe_pct_of_core', 0):.2f}, "
          f"probe {c.get('host_probe_pct_of_core', 0):.2f}; plant {c.get('plant_pct_of_core', 0):.2f} "
          f"controller {c.get('controller_pct_of_core', 0):.2f} excitation {c.get('excitation_pct_of_core', 0):.2f} "
          f"bridge {c['bridge_pct_of_core']:.2f}) host p99 {r['host']['lateness_ns']['p99']/1e3:.0f} µs "
          f"steal {r['host']['steal_pct']:.2f} % by cause {by}")
    ct = 100.0 * float(open(f"{out}/ct-{v}-{i}.cpu").read()) / r["wall_time_s"]
    print(f"{v} {i}: rig cpu / one bare 1 kHz waker (cyclictest beside it, {ct:.2f} %): "
          f"{c['total_pct_of_core'] / ct:.1f} wakers")
    return r["deadline_misses"], c["total_pct_of_core"]
ratios_m, ratios_c = [], []
for i in range(1, pairs + 1):
    (mo, co), (mn, cn) = row("old", i), row("new", i)
    ratios_m.append((mn + 1) / (mo + 1)); ratios_c.append(cn / co)
    print(f"pair {i}: misses new/old {(mn+1)/(mo+1):.2f} (+1 each), cpu new/old {cn/co:.2f}")
print(f"median of {pairs} pairs: misses ×{statistics.median(ratios_m):.2f}, rig cpu ×{statistics.median(ratios_c):.2f}")
PY
