#!/usr/bin/env bash
# The viewer's cost (issue 11, item 4): N pairs of real-time runs of the same length and
# seed, alternated without / with a `bridge watch` attached (in a detached 80x24 tmux
# session, as an operator's terminal would hold it), cyclictest beside each run as an
# independent host floor, the rig's own host probe from report.json. Prints one line per
# run (misses, budget violations, safe ticks, latencies, host floors, the viewer's CPU)
# and the medians per variant; the terminal's (tmux server's) CPU beside the viewer's, misses split
# into the rig's causes and the machine's, and the run's steal.
# Usage: B=target/release D=30 N=4 OUT=/tmp/watch-cost [VIEWER_WRAP="chrt -i 0"] tools/scripts/watch_cost.sh
set -u
here=$(cd "$(dirname "$0")" && pwd)
B=${B:-target/release}; D=${D:-30}; N=${N:-4}; OUT=${OUT:-/tmp/watch-cost}
SEED=${SEED:-11}; EXC=${EXC:-EM3}
mkdir -p "$OUT"
sock="watchcost$$"
cleanup() { tmux -L "$sock" kill-server 2>/dev/null || true; }
trap cleanup EXIT
cpu_s() { # utime + stime of /proc/PID/stat, s
  awk -v hz="$(getconf CLK_TCK)" '{ sub(/.*\) /, ""); split($0, f, " "); print (f[12] + f[13]) / hz }' "/proc/$1/stat"
}
for i in $(seq 1 "$N"); do
  for v in without with; do
    run="wc$$-$v-$i"; dir="$OUT/$v-$i"; rm -rf "$dir"
    wpid=""; c0=0; t0=0
    if [ $v = with ]; then
      tmux -L "$sock" new-session -d -s "$run" -x 80 -y 24 "exec ${VIEWER_WRAP:-} $B/bridge watch $run"
      sleep 0.5
      wpid=$(tmux -L "$sock" display -p -t "$run" '#{pane_pid}')
      tpid=$(tmux -L "$sock" display -p -t "$run" '#{pid}')  # the terminal: tmux's server
      c0=$(cpu_s "$wpid"); tc0=$(cpu_s "$tpid"); t0=$(date +%s.%N)
    fi
    if command -v cyclictest >/dev/null; then
      cyclictest -t1 -m -q -i1000 -l$((D*1000)) -h 20000 --histfile="$OUT/ct-$v-$i.hist" >/dev/null 2>&1 &
      ct=$!
    else ct=""; fi
    "$B/bridge" run --run "$run" --excitation "$EXC" --seed "$SEED" --control active \
      --duration "$D" --out "$dir" --quiet >"$dir.log" 2>&1
    [ -n "$ct" ] && wait "$ct"
    wcpu="-"; tcpu="-"
    if [ -n "$wpid" ]; then
      sleep 0.3  # the viewer takes the last status
      c1=$(cpu_s "$wpid"); tc1=$(cpu_s "$tpid"); t1=$(date +%s.%N)
      wcpu=$(python3 -c "print(f'{100*($c1-$c0)/($t1-$t0):.2f}')")
      tcpu=$(python3 -c "print(f'{100*($tc1-$tc0)/($t1-$t0):.2f}')")
      tmux -L "$sock" send-keys -t "$run" q
      sleep 0.3; tmux -L "$sock" kill-session -t "$run" 2>/dev/null || true
    fi
    ctl="-"
    [ -f "$OUT/ct-$v-$i.hist" ] && ctl=$(python3 "$here/cyclictest_hist.py" "$OUT/ct-$v-$i.hist")
    python3 - "$dir" "$v" "$i" "$wcpu" "$tcpu" "$ctl" <<'PY' | tee -a "$OUT/summary.txt"
import json, sys
d, v, i, wcpu, tcpu, ct = sys.argv[1:]
r = json.load(open(d + '/report.json'))
l = r['latency_ns']
us = lambda x: f"{x/1e3:.0f}"
s2c, late = l['sensor_to_command'], l['tick_lateness']
host = r.get('host') or {}
probe = host.get('lateness_ns') or {}
# The rig's own causes and the machine's (seat_bridge::attribution::Cause).
RIG = {"rig_contention", "plant", "plant_compute", "controller", "controller_compute", "loop"}
MACHINE = {"host", "host_steal", "host_other_process"}
print(f"{v:7} {i} misses {r['deadline_misses']:5} budget {r['budget_violations']:5} "
      f"safe {r['safe_state']['ticks']:5} s2c p50/p99/p99.9 {us(s2c['p50'])}/{us(s2c['p99'])}/{us(s2c['p999'])} µs "
      f"tick-late p99 {us(late['p99'])} µs probe p99 {us(probe.get('p99', 0))} µs "
      f"viewer cpu {wcpu} % terminal cpu {tcpu} % "
      f"rig {sum(v for k, v in r['deadline_misses_by_cause'].items() if k in RIG)} "
      f"machine {sum(v for k, v in r['deadline_misses_by_cause'].items() if k in MACHINE)} "
      f"steal {host.get('steal_pct', 0):.2f} % | cyclictest {ct}")
PY
  done
done
python3 - "$OUT/summary.txt" <<'PY'
import re, statistics, sys
rows = [l.split() for l in open(sys.argv[1]) if l.strip()]
for v in ("without", "with"):
    rs = [r for r in rows if r[0] == v]
    if not rs: continue
    m = lambda k: statistics.median(float(r[r.index(k) + 1]) for r in rs)
    cpu = [float(r[r.index('cpu') + 1]) for r in rs if r[r.index('cpu') + 1] != '-']
    term = [float(r[r.index('terminal') + 2]) for r in rs if 'terminal' in r and r[r.index('terminal') + 2] != '-']
    print(f"median {v:7}: misses {m('misses'):.0f} (rig {m('rig'):.0f}, machine {m('machine'):.0f}) "
          f"budget {m('budget'):.0f} safe {m('safe'):.0f} "
          + (f"viewer cpu {statistics.median(cpu):.2f} % of one core" if cpu else "")
          + (f", its terminal (tmux server) {statistics.median(term):.2f} %" if term else ""))
PY
