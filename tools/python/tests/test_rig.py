"""seat_hil.Rig: a lockstep `bridge run` with a live change, against seat simulate."""

import time

import pytest

import seat_hil
from conftest import cli_error

RUN = dict(excitation="EM3", control="active", duration_s=12, seed=3)
# Lockstep runs as fast as the host allows (unpaced, a 12 s run ended on a quiet host
# before the set reached it: stamped at tick 11,839, t = 12.3 s never came). Paced at
# 1 × real time the run waits for the script whatever the host's speed; its samples are
# those of any lockstep run.
PACE = 1.0


def wait_for_t(rig, t_s, timeout_s=60):
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        s = rig.status()
        if s["t_s"] >= t_s:
            return s
    pytest.fail(f"the rig did not reach t = {t_s} s")


def test_lockstep_rig_with_a_live_set_equals_simulate(tmp_path, bridge_bin):
    with seat_hil.Rig(mode="lockstep", pace=PACE, out=tmp_path / "rig", bridge=bridge_bin, **RUN) as rig:
        s = wait_for_t(rig, 4.0)
        assert s["mode"] == "lockstep" and s["phase"] == "run"
        assert s["law"]["K1"] == 0.4 and s["law"]["control"] == "active"
        tick = rig.set(K1=0.6, k3_v_m=5.0)
        assert tick >= 4000
        later = wait_for_t(rig, tick / 1000 + 0.5)
        assert later["law"]["K1"] == 0.6 and later["law"]["changed_at_tick"] == tick
        with pytest.raises(ValueError) as e:
            rig.set(K1=500)
        assert str(e.value) == "bridge: error: K1 = 500: must be in [0, 100] V·s²/m"
        run = rig.wait()
    assert run.exit_code == 0 and run.report["mode"] == "lockstep"
    assert [e["tick"] for e in run.events] == [tick, tick]
    assert len(run.segments) == 2 and run.segments[1]["k1_v_s2_m"] == 0.6
    # Lockstep + the session's schedule = the in-process loop + that schedule, bit for bit.
    sim = seat_hil.simulate(out=tmp_path / "sim", schedule=run.path / "schedule.toml", **RUN)
    assert (sim.path / "samples.csv").read_bytes() == (run.path / "samples.csv").read_bytes()
    assert sim.segments == run.segments


def test_rig_stop_cuts_the_run_short(tmp_path, bridge_bin):
    rig = seat_hil.Rig(mode="lockstep", out=tmp_path / "rig", bridge=bridge_bin, excitation="EM3", duration_s=600)
    wait_for_t(rig, 1.0)
    rig.stop()
    run = rig.wait(timeout_s=60)
    assert run.report["cut_short"] is True and run.exit_code == 1
    assert 1000 < run.report["ticks"]["recorded"] < 600_001


def test_bad_rig_arguments_raise_the_bridge_line(tmp_path, bridge_bin):
    want = cli_error([bridge_bin, "run", "--mass", "-5", "--out", tmp_path / "cli"])
    with pytest.raises(ValueError) as e:
        seat_hil.Rig(mass_kg=-5, out=tmp_path / "py", bridge=bridge_bin)
    assert str(e.value) == want
    with pytest.raises(ValueError, match="unexpected argument '--no-such'"):
        seat_hil.Rig(no_such=1, out=tmp_path / "py2", bridge=bridge_bin)
