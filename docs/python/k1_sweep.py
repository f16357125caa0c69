"""Sweep K1 (the acceleration gain of Eq 10) and plot SEAT and travel against it, EM3, to a
PNG: one in-process run per K1, each with a config whose [controller] sets k1_v_s2_m.

    python docs/python/k1_sweep.py --out k1_sweep.png [--duration 60]
"""

import argparse
import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import seat_hil  # noqa: E402

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--out", default="k1_sweep.png")
p.add_argument("--duration", type=float, default=60.0, help="s per run [60]")
p.add_argument("--excitation", default="EM3")
a = p.parse_args()

k1s = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8]
cfg_dir = tempfile.mkdtemp(prefix="k1-sweep-")
runs = []
for k1 in k1s:
    cfg = os.path.join(cfg_dir, f"k1-{k1}.toml")
    with open(cfg, "w") as f:
        f.write(f"[controller]\nk1_v_s2_m = {k1}\n")
    runs.append(seat_hil.simulate(excitation=a.excitation, duration_s=a.duration, config=cfg))
    print(f"K1 = {k1:.2f} V s²/m: SEAT {runs[-1].seat:.3f}, travel {runs[-1].travel_mm:.1f} mm")

passive = seat_hil.simulate(excitation=a.excitation, duration_s=a.duration, control="passive")
fig, ax = plt.subplots(figsize=(6.4, 4.0))
ax.plot(k1s, [r.seat for r in runs], "o-", label="active (K2, K3 of Table A1)")
ax.axhline(passive.seat, color="gray", ls="--", label="passive")
ax.set_xlabel("K1, V·s²/m")
ax.set_ylabel("SEAT (ISO 2631-1 Wk)")
ax.set_title(f"{a.excitation}, {a.duration:g} s, seed 1: SEAT against K1")
ax2 = ax.twinx()
ax2.plot(k1s, [r.travel_mm for r in runs], "s:", color="tab:red", label="travel")
ax2.set_ylabel("peak-to-peak travel, mm", color="tab:red")
ax.legend(loc="upper right")
fig.tight_layout()
fig.savefig(a.out, dpi=100)
print(f"wrote {a.out}")
