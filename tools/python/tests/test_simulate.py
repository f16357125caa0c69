"""seat_hil.simulate / open_run / Run against the `seat` binary and the files they wrote."""

import csv
import json
import math
import struct
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import seat_hil
from conftest import cli_error

FLAGS = dict(excitation="EM3", control="active", mass_kg=90, duration_s=8, seed=7)
CLI = ["--excitation", "EM3", "--control", "active", "--mass", "90", "--duration", "8", "--seed", "7"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return seat_hil.simulate(out=tmp_path_factory.mktemp("sim") / "py", **FLAGS)


def test_simulate_equals_seat_simulate(run, seat_bin, tmp_path):
    out = tmp_path / "cli"
    subprocess.run([seat_bin, "simulate", *CLI, "--out", out], check=True, capture_output=True)
    assert (run.path / "samples.csv").read_bytes() == (out / "samples.csv").read_bytes()
    cli = json.loads((out / "report.json").read_text())
    assert run.report["inputs"] == cli["inputs"] and run.report["ticks"] == cli["ticks"]
    for key in ("seat", "max_rel_disp_mm", "air_consumption_nl_min", "segments"):
        assert run.report[key] == cli[key], key
    # The one figure measured to differ: rms_seat_acc_m_s2 by 1 ulp (0.9212259638795904 in
    # the module, ...903 from the binary and from a Python loop over samples.csv) — open,
    # see the issue-25 note; held to 4 ulp here so any larger drift fails.
    for key in ("rms_seat_acc_m_s2", "rms_floor_acc_m_s2", "wk_rms_seat_acc_m_s2", "wk_rms_floor_acc_m_s2"):
        assert abs(run.report[key] - cli[key]) <= 4 * math.ulp(cli[key]), key


def csv_columns(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], list(zip(*rows[1:]))


@pytest.mark.parametrize("source", ["csv", "parquet", "auto"])
def test_samples_equal_samples_csv_bit_for_bit(run, source):
    t = seat_hil.open_run(run.path, source=source).samples
    names, cols = csv_columns(run.path / "samples.csv")
    assert t.column_names == names
    assert t.num_rows == len(cols[0]) == 8001
    for name, text in zip(names, cols):
        got = t.column(name)
        assert got.num_chunks == 1
        if pa.types.is_floating(got.type):
            want = np.array([struct.unpack("<Q", struct.pack("<d", float(x)))[0] for x in text], dtype=np.uint64)
            assert np.array_equal(got.to_numpy().view(np.uint64), want), name
        else:
            assert got.to_pylist() == [int(x) for x in text], name


def test_parquet_and_samples_are_one_table(run):
    assert seat_hil.open_run(run.path, source="csv").samples.equals(
        pq.read_table(run.path / "samples.parquet").select(run.samples.column_names)
    )


def test_run_attributes_are_the_report(run):
    r = run.report
    assert run.seat == r["seat"] and 0.2 < run.seat < 1.5
    assert run.travel_mm == r["max_rel_disp_mm"]
    assert run.wk_rms_seat_acc_m_s2 == r["wk_rms_seat_acc_m_s2"]
    assert run.air_nl_min == r["air_consumption_nl_min"]
    assert run.exit_code == 0 and r["mode"] == "in-process"
    assert run.samples.schema.field("seat_acc_m_s2").metadata[b"unit"] == b"m/s^2"


def test_columns_are_views_not_copies(run):
    a = run.column("seat_acc_m_s2")
    b = run.column("seat_acc_m_s2")
    assert a.dtype == np.float64 and len(a) == 8001
    assert not a.flags.owndata and np.shares_memory(a, b)
    assert run.column("tick").dtype == np.uint64


def test_to_pandas(run):
    pd = pytest.importorskip("pandas")
    df = run.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 8001
    assert np.array_equal(df["rel_disp_m"].to_numpy(), run.column("rel_disp_m"))


def test_to_polars(run):
    pl = pytest.importorskip("polars")
    df = run.to_polars()
    assert isinstance(df, pl.DataFrame) and df.height == 8001


def test_works_without_pandas_or_polars(run):
    code = f"""
import sys
sys.modules["pandas"] = None
sys.modules["polars"] = None
import seat_hil
r = seat_hil.open_run({str(run.path)!r})
assert r.samples.num_rows == 8001 and r.column("t_s")[-1] == 8.0
for f in (r.to_pandas, r.to_polars):
    try:
        f()
    except ImportError as e:
        print(e)
    else:
        raise SystemExit("no ImportError")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "needs pandas" in r.stdout and "needs polars" in r.stdout


@pytest.mark.parametrize(
    "kwargs, flags",
    [
        (dict(mass_kg=-5), ["--mass", "-5"]),
        (dict(duration_s="abc"), ["--duration", "abc"]),
        (dict(seed=-1), ["--seed", "-1"]),
        (dict(excitation="EM99"), ["--excitation", "EM99"]),
        (dict(control="semi"), ["--control", "semi"]),
        (dict(duration_s=float("inf")), ["--duration", "inf"]),
        (dict(no_such_flag=1), ["--no-such-flag", "1"]),
    ],
)
def test_bad_arguments_raise_the_cli_line(kwargs, flags, seat_bin, tmp_path):
    want = cli_error([seat_bin, "simulate", *flags, "--out", tmp_path / "cli"])
    with pytest.raises(ValueError) as e:
        seat_hil.simulate(out=tmp_path / "py", **kwargs)
    assert str(e.value) == want
    assert not (tmp_path / "py").exists()


def test_open_run_refuses_what_is_not_a_run(tmp_path, run):
    with pytest.raises(ValueError, match="report.json"):
        seat_hil.open_run(tmp_path)
    with pytest.raises(ValueError, match="no such folder"):
        seat_hil.open_run(tmp_path / "absent")
    with pytest.raises(ValueError, match="must be auto, csv or parquet"):
        seat_hil.open_run(run.path, source="xls").samples


def test_lab_test(tmp_path, seat_bin):
    lab = seat_hil.lab_test(klass="EM3", out=tmp_path / "lab", quick=True)
    assert lab.exit_code in (0, 1) and lab.passed == (lab.exit_code == 0)
    assert lab.report["conditions"]["class"] == "EM3"
    assert (tmp_path / "lab" / "report.md").is_file()
    want = cli_error([seat_bin, "test", "--class", "EM99", "--out", tmp_path / "cli", "--quick"])
    with pytest.raises(ValueError) as e:
        seat_hil.lab_test(klass="EM99", out=tmp_path / "bad", quick=True)
    assert str(e.value) == want
