#!/usr/bin/env python3
"""Kill the controller N times during one real-time run (the bridge restarts it) and
report, per kill, the ticks from the kill to the plant's safe state and how long the
valves stayed safe. Usage: tools/scripts/controller_kills.py [N] (after cargo build --release)."""
import json, os, signal, subprocess, sys, tempfile, time

n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
out = tempfile.mkdtemp(prefix="seat-kills-")
dur = n + 5
bridge = subprocess.Popen(["./target/release/bridge", "run", "--quiet", "--restart-controller", "--max-controller-restarts", str(n + 1),
                           "--duration", str(dur), "--out", out], stderr=subprocess.PIPE)
while not os.path.exists(f"{out}/processes.json"):
    time.sleep(0.01)
time.sleep(0.05)
info = json.load(open(f"{out}/processes.json"))
t0 = info["t0_ns"]
kills = []
for i in range(n):
    target = t0 + (2000 + 1000 * i) * 1_000_000
    while time.clock_gettime_ns(time.CLOCK_MONOTONIC) < target:
        time.sleep(0.0005)
    # the current controller: the bridge's child named controller
    kids = subprocess.run(["pgrep", "-P", str(bridge.pid), "-x", "controller"], capture_output=True, text=True).stdout.split()
    if not kids:
        continue
    now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
    os.kill(int(kids[0]), signal.SIGKILL)
    kills.append((now - t0) // 1_000_000)
bridge.wait()
r = json.load(open(f"{out}/report.json"))
eps = r["safe_state"]["episodes"]
rows = []
for k in kills:
    e = next((e for e in eps if e["start_tick"] + 50 >= k), None)
    rows.append((k, e["start_tick"] - k if e else None, e["ticks"] if e else None))
lost = r["ticks"]["expected"] - r["ticks"]["recorded"]
print(f"kills {len(kills)}, restarts {r['controller_restarts']}, gaps {r['ticks']['gaps']}, samples lost {lost}")
d = [x[1] for x in rows if x[1] is not None]
s = [x[2] for x in rows if x[2] is not None]
print(f"kill -> safe: min {min(d)} max {max(d)} ticks (watchdog {r['header']['watchdog_ticks']}); safe for: min {min(s)} median {sorted(s)[len(s)//2]} max {max(s)} ticks")
for k, a, b in rows:
    print(f"  kill at tick {k}: safe after {a} ticks, for {b} ticks")
