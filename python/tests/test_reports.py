"""track / table / workspace / manipulability: the same report as `truss … --json`, bit for
bit (wall-clock keys aside)."""

from __future__ import annotations

import numpy as np
import pytest

import isotruss
from isotruss import Truss

from conftest import untimed


def test_track_matches_the_binary(cli):
    expected = cli("track", "--broken", "1", "--max-steps", "60", "--seed", "2")
    ours = isotruss.track("testbed-2d", broken=[1], max_steps=60, seed=2, raw=True)
    assert untimed(ours) == untimed(expected)
    arrays = isotruss.track("testbed-2d", broken=[1], max_steps=60, seed=2)
    assert isinstance(arrays["endpoint_mm"], np.ndarray)
    assert arrays["endpoint_mm"].tolist() == expected["endpoint_mm"]


def test_track_options_map_to_flags(cli):
    expected = cli("track", "--mode", "open", "--unaware", "--degrade", "6:0.66", "--fail-at", "1:5.0",
                   "--max-steps", "30", "--ideal", "--prediction", "euler")
    ours = isotruss.track(Truss.preset("testbed-2d"), mode="open", unaware=True, degrade={6: 0.66},
                          fail_at={1: 5.0}, max_steps=30, ideal=True, prediction="euler", raw=True)
    assert untimed(ours) == untimed(expected)


def test_a_truss_built_from_arrays_goes_through_a_description(cli, tmp_path):
    t = Truss.from_toml_str(Truss.preset("testbed-2d").to_toml())
    path = tmp_path / "testbed-copy.toml"
    path.write_text(t.to_toml())
    expected = cli("track", "--truss", str(path), "--max-steps", "20")
    assert untimed(isotruss.track(t, max_steps=20, raw=True)) == untimed(expected)


def test_table_matches_the_binary(cli):
    expected = cli("table", "--seeds", "1", "--quiet")
    assert untimed(isotruss.table("testbed-2d", seeds=1, raw=True)) == untimed(expected)


def test_workspace_matches_the_binary(cli):
    args = dict(directions=8, method="sweep", failures="single", barrier="both")
    expected = cli("workspace", "--directions", "8", "--method", "sweep", "--failures", "single",
                   "--barrier", "both", "--quiet")
    ours = isotruss.workspace("testbed-2d", raw=True, **args)
    assert untimed(ours) == untimed(expected)


def test_manipulability_matches_the_binary(cli):
    expected = cli("manipulability", "--max-steps", "40")
    ours = isotruss.manipulability("testbed-2d", max_steps=40, raw=True)
    assert untimed(ours) == untimed(expected)


def test_report_errors():
    with pytest.raises(ValueError, match="--side"):
        isotruss.track("testbed-2d", side=-1.0)
    with pytest.raises(isotruss.SolverError, match="unknown solver"):
        isotruss.track("testbed-2d", solver="cplex")
    with pytest.raises(isotruss.TrussError):
        isotruss.track("no-such-truss")
    with pytest.raises(ValueError, match="see `truss --help`"):
        isotruss.track("testbed-2d", colour="blue")
