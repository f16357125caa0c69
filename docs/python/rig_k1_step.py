"""Drive a lockstep rig (plant, controller, excitation as three processes, `bridge run
--mode lockstep`), change K1 live at t = 20 s, and plot SEAT per segment of the law.

    python docs/python/rig_k1_step.py --out rig_k1_step.png [--duration 40]

Needs the bridge binary (the README's first command builds it). The change is stamped
with the first tick after the request reaches the controller (the run is paced at 4 ×
real time, `--pace`, so that tick is a little after 20 s whatever the machine's speed;
the report's segments start at it; the samples are those of an unpaced lockstep run).
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import seat_hil  # noqa: E402

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--out", default="rig_k1_step.png")
p.add_argument("--duration", type=float, default=40.0)
p.add_argument("--k1", type=float, default=0.6)
p.add_argument("--pace", type=float, default=4.0, help="lockstep at most this many times real time")
a = p.parse_args()

with seat_hil.Rig(mode="lockstep", pace=a.pace, excitation="EM3", duration_s=a.duration) as rig:
    while rig.status()["t_s"] < 20.0:
        pass
    tick = rig.set(K1=a.k1)
    print(f"K1 = {a.k1} from tick {tick} (t = {tick / 1000:.3f} s)")
    run = rig.wait()

for s in run.segments:
    print(f"{s['start_t_s']:7.3f}-{s['end_t_s']:7.3f} s  K1 {s['k1_v_s2_m']:.2f}: SEAT {s['seat']:.3f}, travel {s['max_rel_disp_mm']:.1f} mm")

t = run.column("t_s")
fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
top.plot(t, run.column("seat_acc_m_s2"), lw=0.4, label="seat")
top.plot(t, run.column("floor_acc_m_s2"), lw=0.4, alpha=0.6, label="floor")
top.axvline(tick / 1000, color="k", ls="--")
top.set_ylabel("acceleration, m/s²")
top.legend(loc="upper right")
for s in run.segments:
    bottom.hlines(s["seat"], s["start_t_s"], s["end_t_s"], lw=3)
    bottom.text((s["start_t_s"] + s["end_t_s"]) / 2, s["seat"], f"K1 {s['k1_v_s2_m']:g}", ha="center", va="bottom")
bottom.set_ylabel("SEAT per segment")
bottom.set_xlabel("t, s")
fig.suptitle(f"lockstep rig, EM3: K1 -> {a.k1} at tick {tick}")
fig.tight_layout()
fig.savefig(a.out, dpi=100)
print(f"wrote {a.out}")
