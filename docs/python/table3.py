"""The paper's Table 3 (SEAT and maximum relative displacement, passive and active, WNP /
EM3 / EM6) for one seed, from Python: six in-process runs of `seat simulate`'s loop.

    python docs/python/table3.py                 # the paper's length: 1,205 s per run
    python docs/python/table3.py --duration 30   # a quick look (CI)

SEAT is the report's (ISO 2631-1 Wk over the run after the 5 s settle); the displacement is
the run's peak-to-peak travel. `seat paper` gives the paper's own averaging (8 seeds, 120 s
travel windows).
"""

import argparse

import seat_hil

PAPER = {  # signal: (passive SEAT, passive mm, active SEAT, active mm), Table 3
    "WNP": (0.484, 71.0, 0.356, 69.0),
    "EM3": (0.766, 84.0, 0.491, 74.0),
    "EM6": (0.389, 10.0, 0.349, 13.0),
}

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--duration", type=float, default=1205.0, help="s per run [1205]")
p.add_argument("--seed", type=int, default=1001)
a = p.parse_args()

print(f"{'signal':6} {'control':8} {'SEAT':>6} {'paper':>6} {'travel mm':>10} {'paper':>6}")
for signal, paper in PAPER.items():
    for i, control in enumerate(["passive", "active"]):
        run = seat_hil.simulate(excitation=signal, control=control, duration_s=a.duration, seed=a.seed)
        print(f"{signal:6} {control:8} {run.seat:6.3f} {paper[2 * i]:6.3f} {run.travel_mm:10.1f} {paper[2 * i + 1]:6.1f}")
