"""Issue 25, item 2: `seat_hil.simulate` of 1,205 s of EM3 against `seat simulate`'s own
loop time for the same run, interleaved A B A B, with the ratio per pair.

    python tools/python/bench/speed.py [--pairs 3] [--duration 1205] [--seat target/release/seat]

A: `seat simulate` (a process); its loop time is report.json `wall_time_s` (the loop and
its recording), its whole time the process's wall time. B: `seat_hil.simulate` in this
process; its time is the call's wall time (everything: parse, loop, report, plots), and
`wall_time_s` of its report. Then `Run.to_pandas()` of B's samples (one read of the file).
The host's floor beside them: the 1-minute load average before each run and the CPUs.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import seat_hil
from seat_hil import _native

p = argparse.ArgumentParser()
p.add_argument("--pairs", type=int, default=3)
p.add_argument("--duration", type=float, default=1205.0)
p.add_argument("--seat", default=str(Path(_native.BUILT_BRIDGE).parent / "seat"))
a = p.parse_args()

flags = dict(excitation="EM3", control="active", duration_s=a.duration, seed=1)
cli = ["--excitation", "EM3", "--control", "active", "--duration", f"{a.duration:g}", "--seed", "1"]
tmp = Path(tempfile.mkdtemp(prefix="seat-hil-speed-"))
print(f"host: {os.cpu_count()} CPUs; EM3 {a.duration:g} s, {a.pairs} pairs A B")
ratios, ratios_loop = [], []
for i in range(a.pairs):
    load_a = os.getloadavg()[0]
    t0 = time.perf_counter()
    subprocess.run([a.seat, "simulate", *cli, "--out", tmp / f"a{i}"], check=True, capture_output=True)
    a_proc = time.perf_counter() - t0
    a_loop = json.loads((tmp / f"a{i}" / "report.json").read_text())["wall_time_s"]
    load_b = os.getloadavg()[0]
    t0 = time.perf_counter()
    run = seat_hil.simulate(out=tmp / f"b{i}", **flags)
    b_call = time.perf_counter() - t0
    b_loop = run.report["wall_time_s"]
    ratios.append(b_call / a_loop)
    ratios_loop.append(b_loop / a_loop)
    print(
        f"pair {i + 1}: A seat simulate loop {a_loop:.2f} s (process {a_proc:.2f} s, load {load_a:.2f}) | "
        f"B seat_hil.simulate call {b_call:.2f} s (its loop {b_loop:.2f} s, load {load_b:.2f}) | "
        f"B call / A loop {b_call / a_loop:.3f}, B loop / A loop {b_loop / a_loop:.3f}"
    )
    shutil.rmtree(tmp / f"a{i}")
    if i + 1 < a.pairs:
        shutil.rmtree(tmp / f"b{i}")
print(f"median B call / A loop {statistics.median(ratios):.3f}; B loop / A loop {statistics.median(ratios_loop):.3f}")
last = seat_hil.open_run(tmp / f"b{a.pairs - 1}")
t0 = time.perf_counter()
table = last.samples
t_read = time.perf_counter() - t0
t0 = time.perf_counter()
try:
    df = last.to_pandas()
    t_pd = time.perf_counter() - t0
    print(f"samples: {table.num_rows} rows read in {t_read:.2f} s; to_pandas {t_pd:.3f} s")
except ImportError:
    print(f"samples: {table.num_rows} rows read in {t_read:.2f} s (no pandas)")
shutil.rmtree(tmp)
