#!/usr/bin/env bash
# A 20 s real-time run with faked causes: SIGSTOP the plant for 20 ms at ~6 s and ~14 s,
# the controller for 3 ms at ~11 s; prints the attribution. Usage: B=target/release OUT=/tmp/fake
set -u
B=${B:-target/release}; OUT=${OUT:-/tmp/fake}
"$B/bridge" run --excitation EM3 --control active --duration 20 --run fake$$ --out "$OUT" --quiet >/dev/null 2>&1 &
bp=$!
sleep 1
for c in $(cat /proc/$bp/task/*/children); do
  n=$(cat /proc/$c/comm); [ "$n" = plant ] && P=$c; [ "$n" = controller ] && C=$c
done
sleep 5; kill -STOP "$P"; sleep 0.02; kill -CONT "$P"
sleep 5; kill -STOP "$C"; sleep 0.003; kill -CONT "$C"
sleep 3; kill -STOP "$P"; sleep 0.02; kill -CONT "$P"
wait $bp
python3 - "$OUT" <<'PY'
import json, sys
r = json.load(open(sys.argv[1] + '/report.json'))
for k in ['deadline_misses_by_cause', 'budget_violations_by_cause', 'safe_state_ticks_by_cause', 'safe_state_episodes']:
    print(k, r[k])
PY
