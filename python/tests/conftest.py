"""Shared fixtures: the `truss` binary of this workspace, for bit-for-bit comparisons."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

#: Report keys that are wall-clock measurements, never reproducible between two runs.
TIMING_KEYS = {"solve_time_us", "median_solve_us", "runtime_s", "median_us", "mean_us", "p99_us", "max_us"}


def truss_binary() -> Path:
    """`$ISOTRUSS_TRUSS_BIN`, else `$CARGO_TARGET_DIR/release/truss`, else `target/release/truss`."""
    if os.environ.get("ISOTRUSS_TRUSS_BIN"):
        return Path(os.environ["ISOTRUSS_TRUSS_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "release" / "truss"


def _truss_command(*args: str) -> subprocess.CompletedProcess:
    exe = truss_binary()
    if not exe.exists():
        pytest.skip(f"the truss binary is not built at {exe} (cargo build --release -p truss-ctl)")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=REPO)


@pytest.fixture(scope="session")
def cli():
    """Run `truss <args> --json` and return the decoded report."""

    def run(*args: str) -> dict:
        out = _truss_command(*args, "--json")
        if out.returncode != 0:
            raise RuntimeError(out.stderr.strip())
        return json.loads(out.stdout)

    return run


@pytest.fixture(scope="session")
def cli_error():
    """Run `truss <args>` expecting failure; return its one-line message without `error: `."""

    def run(*args: str) -> str:
        out = _truss_command(*args)
        assert out.returncode == 2, out
        line = out.stderr.strip()
        assert line.startswith("error: ") and "\n" not in line
        return line[len("error: "):]

    return run


def untimed(obj):
    """`obj` without wall-clock keys, recursively."""
    if isinstance(obj, dict):
        return {k: untimed(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [untimed(v) for v in obj]
    return obj
