"""The closed loop: controller, SimulatedPlant, estimators, detector, and a plant written in
Python driven by the Rust controller."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import isotruss
from isotruss import (Controller, FailureDetector, ForwardKinematicsEstimator, OpenLoopEstimator,
                      SimulatedPlant, Truss)

REALISE_TOL = 1e-12  # SimulatedPlant's default realisation tolerance (m)
SUBSTEPS = 10


class NumpyPlant:
    """A pure-NumPy re-implementation of the ideal simulated plant: roller displacements d
    integrated in substeps, lengths L0 + Bᵀd realised as positions (Truss.realise with
    continuation from the previous pose), failed rollers still, exact encoders."""

    def __init__(self, truss: Truss, failed=()):
        self.truss = truss
        self.gain = np.ones(truss.num_rollers)
        self.gain[[r - 1 for r in failed]] = 0.0
        self.d = np.zeros(truss.num_rollers)
        self.x = truss.nominal_pose.copy()
        self.calls = 0

    def apply(self, roller_velocities, dt):
        self.calls += 1
        h = dt / SUBSTEPS
        v = self.gain * roller_velocities
        for _ in range(SUBSTEPS):
            self.d = self.d + v * h
            lengths = self.truss.nominal_lengths + self.truss.roller_matrix @ self.d
            self.x = self.truss.realise(lengths, start=self.x, tol=REALISE_TOL)

    def encoders(self):
        return self.d.copy()

    def positions(self):
        return self.x.copy()


@pytest.fixture(scope="module")
def truss():
    return Truss.preset("testbed-2d")


def test_protocol(truss):
    assert isinstance(NumpyPlant(truss), isotruss.PlantProtocol)
    assert isinstance(SimulatedPlant(truss), isotruss.PlantProtocol)


def loop(truss, plant, steps=40, failed=(1,)):
    controller = Controller(truss, known_failures=list(failed))
    estimator = ForwardKinematicsEstimator(truss)
    goals = isotruss.square_path(truss)[:2]
    return isotruss.run_loop(controller, plant, estimator, goals, max_steps=steps)


def test_python_plant_matches_the_simulated_plant(truss):
    ours = loop(truss, NumpyPlant(truss, failed=[1]))
    theirs = loop(truss, SimulatedPlant(truss, failed=[1]))
    assert ours["steps"] == theirs["steps"] > 10
    # Both realise the same lengths to 1e-12 m; the controller amplifies that little over a
    # few dozen well-conditioned periods.
    tol = 1e4 * REALISE_TOL
    np.testing.assert_allclose(ours["traced"], theirs["traced"], atol=tol, rtol=0)
    np.testing.assert_allclose(ours["estimated"], theirs["estimated"], atol=tol, rtol=0)
    np.testing.assert_allclose(ours["commands"], theirs["commands"], atol=tol, rtol=0)
    np.testing.assert_allclose(ours["encoders"], theirs["encoders"], atol=tol, rtol=0)
    assert np.all(ours["commands"][:, 0] == 0.0) or np.all(np.abs(ours["commands"][:, 0]) < 1e-6)
    assert ours["goals_reached"] == theirs["goals_reached"] >= 1


class Boom(RuntimeError):
    pass


class ExplodingPlant(NumpyPlant):
    def apply(self, roller_velocities, dt):
        if self.calls == 3:
            raise Boom("motor driver on fire")
        super().apply(roller_velocities, dt)


def test_an_exception_in_the_python_plant_surfaces_unchanged(truss):
    plant = ExplodingPlant(truss)
    controller = Controller(truss)
    with pytest.raises(Boom, match="motor driver on fire"):
        isotruss.run_loop(controller, plant, OpenLoopEstimator(truss), isotruss.square_path(truss))
    assert plant.calls == 3           # stopped at the failing period, nothing after it
    assert controller.steps == 4      # the controller is still usable
    controller.step(truss.nominal_pose, truss.target_position())


class BadEncoders(NumpyPlant):
    def encoders(self):
        return np.zeros(2)


def test_a_malformed_plant_reading_is_a_value_error(truss):
    with pytest.raises(ValueError, match=r"plant.encoders\(\): expected shape \(6,\)"):
        isotruss.run_loop(Controller(truss), BadEncoders(truss), OpenLoopEstimator(truss),
                          isotruss.square_path(truss))


def test_a_plant_without_positions(truss):
    class Blind:
        def __init__(self):
            self.inner = NumpyPlant(truss)

        def apply(self, u, dt):
            self.inner.apply(u, dt)

        def encoders(self):
            return self.inner.encoders()

    out = isotruss.run_loop(Controller(truss), Blind(), ForwardKinematicsEstimator(truss),
                            isotruss.square_path(truss)[:1], max_steps=5)
    assert out["traced"] is None and out["estimated"].shape == (out["steps"], 2)


def test_the_gil_is_released_during_the_loop(truss):
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(1)
            stop.wait(0.001)

    t = threading.Thread(target=count)
    t.start()
    try:
        loop(truss, SimulatedPlant(truss, failed=[1]), steps=30)
    finally:
        stop.set()
        t.join()
    assert len(ticks) > 5


def test_step_by_step_pieces(truss):
    plant = SimulatedPlant(truss, failed=[1], encoder_step=1e-4, encoder_noise=1e-5, seed=3,
                           motor_time_constant=0.05, speed_factors=[(6, 0.66)])
    controller = Controller(truss, solver="sqp-clarabel", dt=0.5)
    estimator = ForwardKinematicsEstimator(truss, substeps=10, integrator="rk4")
    detector = FailureDetector(truss)
    estimator.reset(truss.nominal_pose, plant.encoders())
    detector.reset(plant.encoders())
    goal = truss.target_position() + np.array([0.05, 0.0])
    for _ in range(30):
        out = controller.step(estimator.estimate, goal)
        plant.apply(out["command"], controller.dt)
        estimator.update(out["xdot"], plant.encoders(), controller.dt)
        for d in detector.update(out["command"], plant.encoders(), controller.dt):
            controller.add_failure(int(d["roller"][1:]))
    assert 1 in detector.failed and 1 in controller.known_failures
    assert plant.time == pytest.approx(15.0)
    assert plant.roller_displacements()[0] == 0.0


def test_closed_loop_errors(truss):
    with pytest.raises(isotruss.PlantError, match="substeps"):
        SimulatedPlant(truss, substeps=0)
    with pytest.raises(isotruss.TrussError):
        SimulatedPlant(truss, failed=[7])
    plant = SimulatedPlant(truss)
    with pytest.raises(ValueError, match=r"roller_velocities: expected shape \(6,\)"):
        plant.apply(np.zeros(5), 0.5)
    with pytest.raises(isotruss.PlantError, match="dt"):
        plant.apply(np.zeros(6), -1.0)
    with pytest.raises(isotruss.SolverError):
        Controller(truss, solver="gurobi")
    with pytest.raises(ValueError, match="estimator settings"):
        ForwardKinematicsEstimator(truss, substeps="many")
    with pytest.raises(isotruss.EstimatorError):
        ForwardKinematicsEstimator(truss, substeps=0)
    with pytest.raises(isotruss.DetectorError):
        FailureDetector(truss, interval=-1.0)
