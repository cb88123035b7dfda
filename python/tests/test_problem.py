"""Problem, pieces and solve: against the binary bit for bit, conformance properties from
Python (hypothesis), and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import isotruss
from isotruss import (Barrier, BrokenRollers, LoopClosure, Motion, Problem, RigidBody,
                      RollerSpeedLimit, EdgeLengthBounds, SoftMotion, Truss)

from conftest import untimed

BACKENDS = isotruss.solvers()
TOL = 1e-6  # truss-opt's verification tolerance, as in solvers/src/conformance.rs
TRUSSES = {name: Truss.preset(name) for name in ["testbed-2d", "octahedron-3d"]}


def test_solvers_come_from_the_registry(cli_error):
    assert isotruss.DEFAULT_SOLVER in BACKENDS
    message = cli_error("step", "--velocity", "0.02,0.01", "--solver", "ipopt")
    assert message.endswith(", ".join(BACKENDS))
    with pytest.raises(isotruss.SolverError) as e:
        isotruss.solve(Problem.paper(TRUSSES["testbed-2d"]), solver="ipopt")
    assert str(e.value) == message


@pytest.mark.parametrize("solver", BACKENDS)
def test_paper_problem_with_r1_broken(solver):
    truss = TRUSSES["testbed-2d"]
    problem = Problem.paper(truss, broken=[1])
    problem.set_state(truss.nominal_pose, np.array([0.02, 0.01]))
    sol = isotruss.solve(problem, solver=solver)
    assert sol.status == "solved" and sol.solved
    assert abs(sol.roller_velocities[0]) < 1e-6
    assert sol.xdot.shape == (12,) and sol.iterations >= 1 and sol.solve_time > 0
    assert set(sol.violations) == set(problem.pieces)
    np.testing.assert_allclose(truss.jacobian() @ sol.roller_velocities, sol.xdot, atol=1e-6)


# (command-line options, the same as Problem.controller settings, the same as isotruss.step keywords)
STEP_CASES = [
    ([], {}, {}),
    (["--broken", "1"], {"broken": [1]}, {"broken": [1]}),
    (["--broken", "1,4", "--prediction", "euler"], {"broken": [1, 4], "prediction": "euler"},
     {"broken": [1, 4], "prediction": "euler"}),
    (["--no-barrier", "--speed-limit"], {"barrier": False, "speed_limit": True},
     {"no_barrier": True, "speed_limit": True}),
    (["--soft-motion", "--k-f", "2.5"], {"soft_motion": True, "k_f": 2.5}, {"soft_motion": True, "k_f": 2.5}),
]


@pytest.mark.parametrize("solver", BACKENDS)
@pytest.mark.parametrize("options, settings_, keywords", STEP_CASES)
def test_step_matches_the_binary_bit_for_bit(cli, solver, options, settings_, keywords):
    expected = cli("step", "--velocity=-0.02,0.01", "--solver", solver, *options)
    # The same step through the Python API: Problem.controller + solve …
    truss = TRUSSES["testbed-2d"]
    problem = Problem.controller(truss, **settings_)
    problem.set_state(truss.nominal_pose, [-0.02, 0.01])
    sol = isotruss.solve(problem, solver=solver)
    assert sol.status == expected["status"] and sol.claimed_status == expected["claimed_status"]
    assert sol.xdot.tolist() == expected["xdot"]
    assert sol.roller_velocities.tolist() == expected["roller_velocities"]
    assert sol.objective == expected["objective"]
    assert sol.iterations == expected["iterations"]
    assert sol.max_violation == expected["max_violation"]
    assert [[k, v] for k, v in sol.violations.items()] == expected["violations"]
    assert problem.barrier_values(sol.xdot) == expected["barrier"]
    # … and through isotruss.step (the command's own report code, in-process).
    report = isotruss.step("testbed-2d", velocity=[-0.02, 0.01], solver=solver, raw=True, **keywords)
    assert untimed(report) == untimed(expected)


@pytest.mark.parametrize("solver", BACKENDS)
def test_a_kept_solver_gives_the_fresh_backends_first_answer(solver):
    truss = TRUSSES["testbed-2d"]
    problem = Problem.paper(truss, broken=[1])
    problem.set_state(truss.nominal_pose, [0.02, 0.01])
    kept = isotruss.Solver(solver)
    assert kept.name == solver
    a, b = isotruss.solve(problem, solver=kept), isotruss.solve(problem, solver=solver)
    assert a.xdot.tolist() == b.xdot.tolist() and a.objective == b.objective
    assert kept.solve(problem).solved
    with pytest.raises(isotruss.SolverError):
        isotruss.Solver("ipopt")


@pytest.mark.parametrize("solver", BACKENDS)
def test_solving_by_name_answers_as_a_fresh_backend_whatever_came_before(solver):
    # By name, every call gets what a fresh backend (truss step) answers, bit for bit, whatever
    # was solved before. A backend kept between calls would not: sqp-clarabel's cached QP
    # sparsity pattern and in-place updates change the last bits.
    cases = []
    for name, velocity in [("testbed-2d", [0.02, 0.01]), ("octahedron-3d", [0.01, -0.02, 0.01])]:
        truss = TRUSSES[name]
        for settings_ in ({}, {"broken": [1]}, {"barrier": False, "speed_limit": True}):
            problem = Problem.controller(truss, **settings_)
            problem.set_state(truss.nominal_pose, velocity)
            cases.append(problem)
    for _ in range(2):
        for problem in cases:
            reused = isotruss.solve(problem, solver=solver)
            fresh = isotruss.solve(problem, solver=isotruss.Solver(solver))
            assert reused.status == fresh.status
            assert reused.xdot.tolist() == fresh.xdot.tolist()
            assert reused.objective == fresh.objective and reused.iterations == fresh.iterations


def test_composed_problem_equals_the_paper():
    truss = TRUSSES["testbed-2d"]
    pieces = [Motion(), RigidBody(), LoopClosure(), BrokenRollers([1]), Barrier(prediction="euler")]
    composed, paper = Problem(truss, pieces), Problem.paper(truss, broken=[1])
    assert composed.pieces == paper.pieces
    for p in (composed, paper):
        p.set_state(truss.nominal_pose, [0.02, 0.01])
    a, b = isotruss.solve(composed), isotruss.solve(paper)
    assert a.xdot.tolist() == b.xdot.tolist() and a.objective == b.objective


def test_every_piece_composes():
    truss = TRUSSES["testbed-2d"]
    pieces = [SoftMotion(weight=1e3), RigidBody(), LoopClosure(), Barrier(), RollerSpeedLimit(0.08),
              EdgeLengthBounds(min=0.1)]
    p = Problem(truss, pieces, k_f=0.5)
    p.set_state(truss.nominal_pose, [0.01, 0.0])
    sol = isotruss.solve(p, warm_start=np.zeros(p.num_vars))
    assert sol.solved and np.all(np.abs(sol.roller_velocities) <= 0.08 + 1e-9)
    assert "Problem" in repr(p) and "solved" in repr(sol)
    assert "DTCBF" in (isotruss.Problem.__doc__ or "") or "pieces" in (isotruss.Problem.__doc__ or "")


def test_problem_errors():
    truss = TRUSSES["testbed-2d"]
    with pytest.raises(isotruss.ProblemError, match="no state"):
        isotruss.solve(Problem.paper(truss))
    with pytest.raises(ValueError, match="prediction"):
        Barrier(prediction="rk45")
    with pytest.raises(isotruss.ProblemError, match="alpha|α"):
        Barrier(alpha=2.0)
    with pytest.raises(isotruss.TrussError):
        Problem(truss, [BrokenRollers([9])])
    p = Problem.paper(truss)
    with pytest.raises(ValueError, match=r"velocity: expected shape \(2,\), got \(3,\)"):
        p.set_state(truss.nominal_pose, [0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match="velocity: entry 1 is NaN"):
        p.set_state(truss.nominal_pose, [0.1, float("nan")])
    with pytest.raises(ValueError, match="warm_start"):
        p.set_state(truss.nominal_pose, [0.01, 0.0])
        isotruss.solve(p, warm_start=np.zeros(3))
    with pytest.raises(ValueError, match="controller settings"):
        Problem.controller(truss, dtt=0.5)


# ---- conformance properties from Python ------------------------------------------------

@st.composite
def scenarios(draw):
    name = draw(st.sampled_from(sorted(TRUSSES)))
    truss = TRUSSES[name]
    d = np.array(draw(st.lists(st.floats(-0.05, 0.05), min_size=truss.num_rollers, max_size=truss.num_rollers)))
    x = truss.realise(truss.nominal_lengths + truss.roller_matrix @ d)
    speed = draw(st.floats(0.0, 0.05))
    angle = draw(st.floats(0.0, 2 * np.pi))
    v = np.zeros(truss.dim)
    v[0], v[1] = speed * np.cos(angle), speed * np.sin(angle)
    broken = draw(st.lists(st.integers(1, truss.num_rollers), max_size=2, unique=True))
    return truss, x, v, broken


PROPERTY = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("solver", BACKENDS)
@PROPERTY
@given(scenario=scenarios())
def test_broken_rollers_do_not_move(solver, scenario):
    truss, x, v, broken = scenario
    problem = Problem.controller(truss, broken=broken)
    problem.set_state(x, v)
    sol = isotruss.solve(problem, solver=solver)
    if sol.solved:
        for r in broken:
            assert abs(sol.roller_velocities[r - 1]) <= TOL


@pytest.mark.parametrize("solver", BACKENDS)
@PROPERTY
@given(scenario=scenarios())
def test_barrier_holds_on_the_true_next_state(solver, scenario):
    truss, x, v, broken = scenario
    dt, sigma_min, alpha = 0.5, 0.05, 0.2
    problem = Problem(truss, [Motion(), RigidBody(), LoopClosure(), BrokenRollers(broken),
                              Barrier(sigma_min, alpha, prediction="kinematic")])
    problem.set_state(x, v, dt=dt)
    sol = isotruss.solve(problem, solver=solver)
    if sol.solved:
        lengths = truss.edge_lengths(x) + dt * truss.roller_matrix @ sol.roller_velocities
        x_next = truss.realise(lengths, start=x)
        h0 = truss.sigma_crit(x) - sigma_min
        h1 = truss.sigma_crit(x_next) - sigma_min
        assert h1 >= (1 - alpha) * h0 - TOL
