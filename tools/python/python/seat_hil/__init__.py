"""seat-hil from Python: the seat-hil libraries, no second implementation of anything.

- ``simulate(...)`` runs ``seat simulate``'s own loop in this process and returns a `Run`.
- ``open_run(path)`` opens any run folder (``bridge run``, ``seat simulate``, ``bridge
  test``'s ``runs/NN``), samples from samples.csv or samples.parquet.
- ``Rig(...)`` starts ``bridge run`` (a context manager): ``.status()``, ``.set(K1=0.6)``,
  ``.stop()``, ``.wait()`` -> `Run`.
- ``lab_test(...)`` is ``seat test``: the ISO 7096 lab procedure on the simulated seat.

Keyword arguments are the CLI's flags (``mass_kg`` is ``--mass``, ``duration_s``
``--duration``, ``settle_s`` ``--settle``, ``delay_ticks`` ``--delay-ticks``, ...), parsed
and range-checked by the CLI's own code: a bad one raises ``ValueError`` with the line the
binary prints. A keyword left at ``None`` is the CLI's default (or the config's value).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from . import _native
from ._native import RunError, TuneRefused

__all__ = [
    "simulate",
    "open_run",
    "Run",
    "Rig",
    "lab_test",
    "LabReport",
    "RunError",
    "TuneRefused",
]


def _new_out(prefix: str) -> str:
    """A run folder that does not exist yet, in a new temporary folder (kept)."""
    return os.path.join(tempfile.mkdtemp(prefix=prefix), "run")


def simulate(
    excitation=None,
    control=None,
    mass_kg=None,
    duration_s=None,
    seed=None,
    config=None,
    schedule=None,
    out=None,
    **params,
) -> "Run":
    """Runs the seat in this process (``seat simulate``'s loop, no subprocess) and returns
    its `Run`.

    excitation: WNP, EM3, EM6, ISO7096-EM1..EM9, EN13490-IT1..IT4, ISO5007-AG1..AG3,
    ``sine:F:A`` or ``csv:PATH`` [EM3]; control: "active" or "passive" [active]; mass_kg:
    the operator's mass, kg [the config's, 100]; duration_s: s [60]; seed [1]; config: a
    TOML file ([run], [plant], [controller], [excitation]); schedule: a TOML of law changes
    at stamped ticks; out: the run folder (default: a new temporary folder, kept);
    **params: any other flag of ``seat simulate`` (``settle_s``, ``delay_ticks``,
    ``fault=[...]``, ``force=True``).
    """
    out = _new_out("seat-hil-sim-") if out is None else out
    path = _native.simulate(
        excitation=excitation,
        control=control,
        mass_kg=mass_kg,
        duration_s=duration_s,
        seed=seed,
        config=config,
        schedule=schedule,
        out=out,
        **params,
    )
    return Run(path)


def open_run(path, source="auto") -> "Run":
    """Opens a run folder. source: "auto" (samples.parquet when the run wrote one, else
    samples.csv), "csv" or "parquet"."""
    return Run(path, source=source)


class Run:
    """A run folder: its report and its samples.

    report: report.json as a dict (every key, type and unit: docs/report.schema.json).
    samples: a pyarrow Table, one row per tick, SI units in the column names (each
    field's ``unit`` metadata says it); read once, on first use, without a copy.
    """

    def __init__(self, path, source="auto"):
        self.path = Path(path)
        self.source = source
        self.report = json.loads(_native.read_report(os.fspath(self.path)))
        self._samples = None

    def __repr__(self):
        return f"Run({str(self.path)!r}, seat={self.seat!r}, travel_mm={self.travel_mm!r})"

    @property
    def samples(self):
        """The samples as a pyarrow Table (one chunk per column, the module's buffers)."""
        if self._samples is None:
            import pyarrow as pa

            native = _native.read_samples(os.fspath(self.path), self.source)
            self._samples = pa.RecordBatchReader.from_stream(native).read_all()
        return self._samples

    def column(self, name):
        """One column as a numpy array (a view of the table's buffer, no copy)."""
        return self.samples.column(name).chunk(0).to_numpy(zero_copy_only=True)

    def to_pandas(self):
        """The samples as a pandas DataFrame (pandas must be installed)."""
        try:
            import pandas  # noqa: F401
        except ImportError as e:
            raise ImportError("Run.to_pandas needs pandas (pip install pandas)") from e
        return self.samples.to_pandas()

    def to_polars(self):
        """The samples as a polars DataFrame (polars must be installed)."""
        try:
            import polars
        except ImportError as e:
            raise ImportError("Run.to_polars needs polars (pip install polars)") from e
        return polars.from_arrow(self.samples)

    def _metric(self, key):
        return self.report.get(key)

    @property
    def seat(self):
        """SEAT = a_wS / a_wP with ISO 2631-1 Wk (1; paper Section 2.4)."""
        return self._metric("seat")

    @property
    def travel_mm(self):
        """Peak-to-peak relative displacement (x - x_s) over the analysed part, mm."""
        return self._metric("max_rel_disp_mm")

    @property
    def rms_seat_acc_m_s2(self):
        """Unweighted rms of the seat acceleration, m/s^2."""
        return self._metric("rms_seat_acc_m_s2")

    @property
    def wk_rms_seat_acc_m_s2(self):
        """Wk-weighted rms of the seat acceleration a_wS, m/s^2."""
        return self._metric("wk_rms_seat_acc_m_s2")

    @property
    def wk_rms_floor_acc_m_s2(self):
        """Wk-weighted rms of the floor acceleration a_wP, m/s^2."""
        return self._metric("wk_rms_floor_acc_m_s2")

    @property
    def air_nl_min(self):
        """Compressed-air consumption, normal litres per minute."""
        return self._metric("air_consumption_nl_min")

    @property
    def exit_code(self):
        """The run's exit code: 0 clean, 1 cut short, 3 numerical fault, 4 degraded."""
        return self._metric("exit_code")

    @property
    def segments(self):
        """SEAT and travel per segment of the law (a list of dicts, report.json's)."""
        return self._metric("segments")

    @property
    def events(self):
        """The changes of the law, in order (report.json's ``events``)."""
        return self._metric("events")


def _find_bridge(bridge):
    """The bridge binary: named, else $SEAT_HIL_BRIDGE, else this build's, else PATH's."""
    if bridge is not None:
        if not (os.path.isfile(bridge) and os.access(bridge, os.X_OK)):
            raise FileNotFoundError(f"bridge={os.fspath(bridge)!r}: no executable file there")
        return os.fspath(bridge)
    for cand in (os.environ.get("SEAT_HIL_BRIDGE"), _native.BUILT_BRIDGE, shutil.which("bridge")):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    raise FileNotFoundError(
        f"no bridge binary (looked at $SEAT_HIL_BRIDGE, {_native.BUILT_BRIDGE}, PATH): "
        "build it with `cargo build --release --bin bridge` or pass bridge=PATH"
    )


class Rig:
    """A ``bridge run`` of three processes, started with the same keyword arguments as
    `simulate` plus ``bridge run``'s (``mode="lockstep"``, ``rt=True``, ``run="name"``,
    ...). A context manager: leaving the block stops the run (if still going) and waits.

    bridge: the binary (default: $SEAT_HIL_BRIDGE, this build's target/release/bridge,
    else PATH); connect_timeout_s: how long to wait for the run's first live status.
    """

    def __init__(self, out=None, run=None, bridge=None, connect_timeout_s=30.0, **flags):
        self.out = _new_out("seat-hil-rig-") if out is None else os.fspath(out)
        self.run = _native.random_run_name() if run is None else run
        argv = _native.command_line([_find_bridge(bridge), "run"], out=self.out, run=self.run, **flags)
        self._log_dir = tempfile.mkdtemp(prefix="seat-hil-rig-log-")
        self._stdout = open(os.path.join(self._log_dir, "stdout"), "w+b")
        self._stderr = open(os.path.join(self._log_dir, "stderr"), "w+b")
        self._proc = subprocess.Popen(argv, stdout=self._stdout, stderr=self._stderr)
        self._status = None
        self._last = None
        try:
            self._connect(connect_timeout_s)
        except BaseException:
            self._kill()
            raise

    def _stderr_text(self):
        self._stderr.flush()
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace")

    def _error_line(self):
        lines = [l for l in self._stderr_text().splitlines() if l.strip()]
        errors = [l for l in lines if ": error:" in l or "(see --help)" in l]
        return (errors or lines or ["bridge: no message"])[-1]

    def _connect(self, timeout_s):
        """Waits for the first status; a bridge that exits first is its error."""
        until = time.monotonic() + timeout_s
        while True:
            rc = self._proc.poll()
            if rc is not None:
                line = self._error_line()
                if rc == 2:
                    raise ValueError(line)
                raise RunError(f"bridge run exited {rc} before its first status: {line}", self.out)
            if self._status is None:
                try:
                    self._status = _native.StatusReader(self.run)
                except ValueError:
                    self._kill()
                    raise
            _, last = self._status.poll(0.1)
            if last is not None:
                self._last = last
                return
            if time.monotonic() > until:
                raise RunError(f"run {self.run!r}: no live status within {timeout_s} s", self.out)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._status = None
        if self._proc.poll() is None:
            self.stop()
        self._proc.wait()
        self._close()
        return False

    def status(self, timeout_s=0.2):
        """The newest live status (a dict: phase, ticks, t_s, seat_window, travel_window_mm,
        seat_run, travel_run_mm, misses, law {K1, K2, K3, control, ...}, ...), waiting up to
        timeout_s for a new one."""
        if self._status is not None:
            _, last = self._status.poll(timeout_s)
            if last is not None:
                self._last = last
        return self._last

    def set(self, source="python", timeout_s=3.0, **changes):
        """A live change of the law, all or nothing (``K1=0.6``, ``control="passive"``;
        ``bridge set``'s names): returns the stamped tick it is in effect from. A refusal
        raises `TuneRefused` with the controller's reason, a bad value ``ValueError``."""
        applied = _native.tune(self.run, source, timeout_s, **changes)
        return max(tick for _, tick in applied)

    def stop(self):
        """Stops the run as Ctrl-C does (the run is cut short, its folder written)."""
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGINT)

    def wait(self, timeout_s=None) -> Run:
        """Waits for the run to end; returns its `Run`."""
        # The viewer's node goes first: the bridge's namespace clean-up waits for viewers.
        self._status = None
        rc = self._proc.wait(timeout=timeout_s)
        if not os.path.isfile(os.path.join(self.out, "report.json")):
            raise RunError(f"bridge run exited {rc} without a report: {self._error_line()}", self.out)
        return Run(self.out)

    @property
    def returncode(self):
        """The bridge's exit code (None while it runs)."""
        return self._proc.poll()

    def _kill(self):
        self._status = None
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGINT)
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._status = None
        self._close()

    def _close(self):
        for f in (self._stdout, self._stderr):
            if not f.closed:
                f.close()
        shutil.rmtree(self._log_dir, ignore_errors=True)


class LabReport:
    """The lab procedure's report: ``report`` (its report.json as a dict), ``passed``,
    ``path`` (the folder with report.md and the SVGs), ``exit_code`` (0 pass, 1 fail)."""

    def __init__(self, path, exit_code):
        self.path = Path(path)
        self.exit_code = exit_code
        with open(self.path / "report.json", encoding="utf-8") as f:
            self.report = json.load(f)
        self.passed = bool(self.report.get("pass"))

    def __repr__(self):
        return f"LabReport({str(self.path)!r}, passed={self.passed})"


def lab_test(standard="iso7096", klass="EM3", config=None, out=None, **flags) -> LabReport:
    """``seat test``: the ISO 7096 / ISO 10326-1 lab procedure on the simulated seat.

    standard: "iso7096"; klass: the input class (EM1..EM9); config: the seat's run
    configuration; out: the report's folder (default: a new temporary folder, kept);
    **flags: ``quick=True``, ``lab_config=PATH``.
    """
    out = _new_out("seat-hil-lab-") if out is None else out
    code, path = _native.lab_test(standard=standard, klass=klass, config=config, out=out, **flags)
    return LabReport(path, code)
