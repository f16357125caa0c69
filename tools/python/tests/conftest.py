"""Fixtures of the seat_hil tests: the built binaries the Python results are compared with."""

import os
import subprocess
from pathlib import Path

import pytest

from seat_hil import _native


def bin_dir() -> Path:
    """$SEAT_HIL_BIN_DIR, else the target/release this module was built beside."""
    return Path(os.environ.get("SEAT_HIL_BIN_DIR") or Path(_native.BUILT_BRIDGE).parent)


@pytest.fixture(scope="session")
def seat_bin() -> Path:
    p = bin_dir() / "seat"
    if not p.is_file():
        pytest.fail(f"{p}: not built (cargo build --release -p seat-tools)")
    return p


@pytest.fixture(scope="session")
def bridge_bin() -> Path:
    p = bin_dir() / "bridge"
    if not p.is_file():
        pytest.fail(f"{p}: not built (cargo build --release --bin bridge)")
    return p


def cli_error(argv) -> str:
    """The one error line a binary prints for argv (it must exit 2)."""
    r = subprocess.run([str(a) for a in argv], capture_output=True, text=True)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, r.stderr
    return lines[0]
