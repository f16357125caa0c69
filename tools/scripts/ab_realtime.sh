#!/usr/bin/env bash
# Interleaved real-time runs of two builds (OLD, NEW: their target/release folders), with
# cyclictest (rt-tests) beside each as an independent host floor. D seconds per run.
# Usage: OLD=/path/old/target/release NEW=target/release D=30 OUT=/tmp/ab tools/scripts/ab_realtime.sh
set -u
here=$(cd "$(dirname "$0")" && pwd)
D=${D:-30}; OUT=${OUT:-/tmp/ab}; mkdir -p "$OUT"
for i in 1 2; do
  for v in old new; do
    if [ $v = old ]; then B=$OLD; else B=$NEW; fi
    cyclictest -t1 -i1000 -l$((D*1000)) -q -h 20000 --histfile="$OUT/ct-$v-$i.hist" >/dev/null 2>&1 &
    ct=$!
    "$B/bridge" run --excitation EM3 --control active --duration "$D" --out "$OUT/$v-$i" --quiet >"$OUT/$v-$i.log" 2>&1
    wait $ct
    echo "$v $i cyclictest: $(python3 "$here/cyclictest_hist.py" "$OUT/ct-$v-$i.hist")"
    python3 - "$OUT/$v-$i" <<'PY'
import json, sys
r = json.load(open(sys.argv[1] + '/report.json'))
l = r['latency_ns']
f = lambda h: f"p50 {l[h]['p50']/1e3:.0f} p99 {l[h]['p99']/1e3:.0f} p99.9 {l[h]['p999']/1e3:.0f} µs"
print(f"   misses {r['deadline_misses']} budget {r['budget_violations']} safe {r['safe_state']['ticks']} "
      f"gaps {r['ticks']['gaps']} cpu {r['cpu']['total_pct_of_core']:.1f}%  s2c {f('sensor_to_command')}")
if r.get('deadline_misses_by_cause'): print('   by cause', r['deadline_misses_by_cause'])
PY
  done
done
