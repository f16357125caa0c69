#!/usr/bin/env bash
# Issue 23's table: N rounds, each of the link's own floor (seat-link-ping over the veth
# pair, DURATION s of 1 ms pings), a remote run and a local run of DURATION s (bridge run
# at defaults plus FLAGS), interleaved in that order so each round shares one window.
# Every run carries its own host probe; steal is read from /proc/stat around each run.
# As root. Prints one table row per measurement (Markdown).
#   bridge/tunnel/scripts/link-pairs.sh OUT N DURATION [bridge run flags…]
set -euo pipefail
out=$1; n=$2; dur=$3; shift 3
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
steal() { awk '/^cpu /{print $9, $2+$3+$4+$5+$6+$7+$8+$9}' /proc/stat; }
row() { # name dir steal0 steal1 [ping]
  python3 - "$@" <<'PY'
import json, sys
name, d, s0, s1 = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4].split()
st = 100.0 * (int(s1[0]) - int(s0[0])) / max(1, int(s1[1]) - int(s0[1]))
if name.startswith("ping"):
    line = open(f"{d}/ping.txt").read().strip()
    print(f"| {name} | {line.split(': ', 1)[1]} | | | | steal {st:.2f} % |")
    sys.exit()
r = json.load(open(f"{d}/report.json"))
rt = r["latency_ns"]["sensor_to_command"]
us = lambda v: f"{v / 1e3:,.0f}"
probe = r["latency_ns"].get("host_probe_lateness", {})
eps = {}
for e in r["safe_state_episodes"]:
    eps[e["cause"]] = eps.get(e["cause"], 0) + 1
mc = ", ".join(f"{k} {v}" for k, v in sorted(r["deadline_misses_by_cause"].items()) if v)
print(f"| {name} | p50 {us(rt['p50'])} / p99 {us(rt['p99'])} / p99.9 {us(rt['p999'])} µs "
      f"| misses {r['deadline_misses']} ({mc}) | budget {r['budget_violations']} "
      f"| safe episodes {sum(eps.values())} {eps or ''} | probe p99 {us(probe.get('p99', 0))} µs, steal {st:.2f} % |")
PY
}
echo "| run | round trip | misses (by cause) | budget violations | safe episodes (by cause) | host |"
echo "|---|---|---|---|---|---|"
for i in $(seq 1 "$n"); do
  s0=$(steal); "$here/two-hosts.sh" "$out/ping$i" --ping --count "$((dur * 1000))" >/dev/null; s1=$(steal)
  row "ping $i" "$out/ping$i" "$s0" "$s1"
  s0=$(steal); "$here/two-hosts.sh" "$out/remote$i" --duration "$dur" "$@" >/dev/null 2>&1 || true; s1=$(steal)
  row "remote $i" "$out/remote$i" "$s0" "$s1"
  s0=$(steal); "$here/two-hosts.sh" "$out/local$i" --local --duration "$dur" "$@" >/dev/null 2>&1 || true; s1=$(steal)
  row "local $i" "$out/local$i" "$s0" "$s1"
done
