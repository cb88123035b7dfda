"""Truss: constructors, properties, kinematics, errors; `inspect` against the binary."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

import isotruss
from isotruss import Truss

from conftest import untimed


@pytest.fixture(scope="module")
def testbed():
    return Truss.preset("testbed-2d")


def test_testbed_shapes(testbed):
    assert (testbed.dim, testbed.num_vertices, testbed.num_edges, testbed.num_rollers) == (2, 6, 9, 6)
    assert testbed.vertices.shape == (6, 2)
    assert testbed.nominal_pose.shape == (12,)
    assert testbed.edges.shape == (9, 2)
    assert testbed.rollers.shape == (6, 3)
    assert testbed.roller_labels == ["R1", "R2", "R3", "R4", "R5", "R6"]
    assert testbed.rigidity_matrix().shape == (9, 12)
    assert testbed.jacobian().shape == (12, 6)
    assert testbed.roller_matrix.shape == (9, 6)
    np.testing.assert_allclose(testbed.vertices[5], [1.0, math.sqrt(3.0)])
    assert testbed.target == 5


def test_generators_and_3d():
    assert Truss.strip(3).name == "strip-3"
    assert Truss.lattice(2).num_rollers > 0
    octa = Truss.preset("octahedron-3d")
    assert octa.dim == 3 and octa.num_rollers == 8
    assert Truss.octahedron_chain(2).dim == 3


def test_pose_accepts_flat_and_matrix(testbed):
    flat = testbed.sigma_crit(testbed.nominal_pose)
    assert flat == testbed.sigma_crit(testbed.vertices) == testbed.sigma_crit()


def test_realise_recovers_the_nominal_pose(testbed):
    x = testbed.realise(testbed.nominal_lengths)
    np.testing.assert_allclose(x, testbed.nominal_pose, atol=1e-12)
    np.testing.assert_allclose(testbed.edge_lengths(x), testbed.nominal_lengths, atol=1e-11)


def test_manipulability_drops_with_a_failure(testbed):
    assert 0 < testbed.manipulability(failed=[1]) < testbed.manipulability()


def test_from_arrays_rebuilds_the_testbed(testbed):
    passive = np.zeros((3, 3), dtype=bool)
    for t, (tri, roll) in enumerate(zip(testbed.triangles, [2, 2, 2])):
        passive[t, roll] = True
    built = Truss.from_arrays(testbed.vertices, testbed.triangles.tolist(), passive.tolist(),
                              testbed.fixed.tolist(), testbed.target, name="copy")
    assert built.name == "copy"
    np.testing.assert_array_equal(built.jacobian(), testbed.jacobian())
    np.testing.assert_array_equal(built.rollers, testbed.rollers)


def test_toml_and_pickle_round_trip(testbed):
    again = Truss.from_toml_str(testbed.to_toml())
    np.testing.assert_array_equal(again.nominal_pose, testbed.nominal_pose)
    restored = pickle.loads(pickle.dumps(again))
    np.testing.assert_array_equal(restored.jacobian(), testbed.jacobian())
    assert pickle.loads(pickle.dumps(testbed)).name == "testbed-2d"


def test_from_toml_file(tmp_path, testbed):
    path = tmp_path / "mine.toml"
    path.write_text(testbed.to_toml())
    assert Truss.from_toml(path).num_rollers == 6
    with pytest.raises(isotruss.TrussError, match="missing.toml"):
        Truss.from_toml(tmp_path / "missing.toml")


def test_failure_set_label():
    assert Truss.failure_set_label([1, 4]) == "R1+R4"
    assert Truss.failure_set_label([]) == "nominal"


def test_unknown_preset_is_a_truss_error(cli_error):
    with pytest.raises(isotruss.TrussError) as e:
        Truss.preset("testbed-9d")
    assert str(e.value) == cli_error("inspect", "--preset", "testbed-9d")
    assert isinstance(e.value, isotruss.IsotrussError)


@pytest.mark.parametrize("bad, message", [
    (np.zeros(11), r"expected shape \(12,\) or \(6, 2\), got \(11,\)"),
    (np.zeros((6, 3)), r"got \(6, 3\)"),
    (np.zeros(12, dtype=np.int64), r"float64 array of shape \(12,\) or \(6, 2\), got dtype int64"),
    (np.full(12, np.nan), r"entry 0 is NaN"),
    ("pose", r"expected a float64 array"),
])
def test_bad_poses_are_value_errors(testbed, bad, message):
    with pytest.raises(ValueError, match=message):
        testbed.sigma_crit(bad)


def test_bad_roller_label(testbed):
    with pytest.raises(isotruss.TrussError, match="R7|7"):
        testbed.manipulability(failed=[7])


def test_degenerate_arrays_are_truss_errors():
    with pytest.raises(isotruss.TrussError):
        Truss.from_arrays([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], [[0, 1, 2]], [[False, False, True]],
                          [[0, 0], [0, 1], [1, 1]], 2)


def test_inspect_matches_the_binary(cli):
    for preset in ["testbed-2d", "octahedron-3d", "strip-3"]:
        assert untimed(isotruss.inspect(preset, raw=True)) == untimed(cli("inspect", "--preset", preset))
    report = isotruss.inspect("testbed-2d")
    assert isinstance(report["jacobian"], np.ndarray)
