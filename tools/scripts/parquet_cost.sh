#!/usr/bin/env bash
# What samples.parquet costs (issue 14): interleaved real-time runs of one bridge (built
# with --features parquet) with `--parquet on` and `--parquet off`, cyclictest beside each
# as the host floor; then the file sizes of a 600 s lockstep run.
# RT=1 (default): the rig with --rt (SCHED_FIFO 80, mlockall, pinned) and cyclictest at
# the same priority; RT=0: both at normal priority.
# ORDER="off on" reverses the order within each pair.
# Usage: B=target/release D=30 N=3 RT=1 OUT=/tmp/pqcost tools/scripts/parquet_cost.sh
set -u
RT=${RT:-1}
if [ "$RT" = 1 ]; then rt=(--rt); ctrt=(-m -p 80); else rt=(); ctrt=(); fi
here=$(cd "$(dirname "$0")" && pwd)
B=${B:-target/release}; D=${D:-30}; N=${N:-3}; OUT=${OUT:-/tmp/pqcost}; mkdir -p "$OUT"
for i in $(seq 1 "$N"); do
  for v in ${ORDER:-on off}; do
    cyclictest "${ctrt[@]}" -q -t1 -i1000 -l$((D*1000)) -h 20000 --histfile="$OUT/ct-$v-$i.hist" >/dev/null 2>&1 &
    ct=$!
    "$B/bridge" run --excitation EM3 --control active --duration "$D" --parquet "$v" "${rt[@]}" \
      --run "pqc$$-$v-$i" --out "$OUT/$v-$i" --quiet >"$OUT/$v-$i.log" 2>&1
    wait $ct
    echo "$v $i cyclictest: $(python3 "$here/cyclictest_hist.py" "$OUT/ct-$v-$i.hist")"
    python3 - "$OUT/$v-$i" <<'PY'
import json, sys
d = sys.argv[1]
r = json.load(open(d + '/report.json')); c = json.load(open(d + '/recorder.json'))
l = r['latency_ns']
f = lambda h: f"p50 {l[h]['p50']/1e3:.0f} p99 {l[h]['p99']/1e3:.0f} p99.9 {l[h]['p999']/1e3:.0f} max {l[h]['max']/1e3:.0f} µs"
pq = c['parquet']
print(f"   parquet thread {c['parquet_thread_cpu_s']*1e3:.1f} ms CPU"
      + (f" (the writer's share {pq['writer_cpu_s']*1e3:.1f} ms)" if pq else " (no parquet)")
      + f", bridge {r['cpu']['bridge_pct_of_core']:.2f} % of a core; misses {r['deadline_misses']}"
      f" {r['deadline_misses_by_cause']} gaps {r['ticks']['gaps']}; s2c {f('sensor_to_command')};"
      f" host probe {f('host_probe_lateness')}; steal {r['host']['steal_pct']:.2f} %")
PY
  done
done
"$B/bridge" run --mode lockstep --excitation EM3 --control active --duration 600 \
  --run "pqc$$-600" --out "$OUT/lock600" --quiet >"$OUT/lock600.log" 2>&1
python3 - "$OUT/lock600" <<'PY'
import json, sys
c = json.load(open(sys.argv[1] + '/recorder.json'))
p = c['parquet']
print(f"600 s lockstep: {c['rows']} rows; samples.csv {c['csv_bytes']/1e6:.1f} MB, samples.parquet "
      f"{p['bytes']/1e6:.1f} MB ({p['bytes']/c['csv_bytes']*100:.0f} %), {p['row_groups']} row groups; "
      f"parquet thread {c['parquet_thread_cpu_s']:.2f} s CPU, of which the writer {p['writer_cpu_s']:.2f} s")
PY
