#!/usr/bin/env bash
# The README's main job N times (default 20) with the bridge binary alone (issue 20): per
# run its exit code, misses, safe-state ticks by cause, budget violations by cause, the
# host probe's p99 and the run's steal, one line each in OUT/results.txt.
#   tools/scripts/main-job-exits.sh OUT [N]
set -u
out=${1:?output folder}; n=${2:-20}
bin=${SEAT_HIL_BIN_DIR:-$(cd "$(dirname "$0")/../.." && pwd)/target/release}
mkdir -p "$out/bin" && cp "$bin/bridge" "$out/bin/" || exit 2
cd "$out" || exit 2
for i in $(seq -w 1 "$n"); do
  rm -rf "out/em3-$i"
  ./bin/bridge run --quiet --excitation EM3 --control active --duration 60 --out "out/em3-$i" 2> "err-$i.txt"
  rc=$?
  python3 - "$i" "$rc" <<'PY' >> results.txt
import json, sys
i, rc = sys.argv[1], sys.argv[2]
r = json.load(open(f"out/em3-{i}/report.json"))
h = r.get("host") or {}
p99 = (h.get("lateness_ns") or {}).get("p99", 0) / 1e3
print(i, "exit", rc, "misses", r["deadline_misses"], "safe", r["safe_state_ticks_by_cause"],
      "budget", r["budget_violations_by_cause"], "host_p99_us", round(p99, 1),
      "steal", h.get("steal_pct"), "degraded", r["degraded_reasons"], "notices", len(r["notices"]))
PY
done
cat results.txt
