"""isotruss: fault-tolerant, rigidity-preserving control of isoperimetric truss robots.

A thin Python layer over the isotruss Rust crates (truss-model, truss-opt, solvers,
truss-ctl). Everything numeric is computed in Rust; this package converts NumPy arrays,
settings and errors.

Conventions (docs/conventions.md): SI units; poses are ``(D*N,)`` arrays (``(N, D)`` is
accepted as input); vertex, edge and roller *indices* are 0-based, roller *labels* and
failure sets (``broken=[1, 4]`` is R1 and R4) are 1-based as on the ``truss`` command line.

Quick tour::

    import numpy as np, isotruss
    truss = isotruss.Truss.preset("testbed-2d")
    problem = isotruss.Problem.paper(truss, broken=[1])        # R1 broken
    problem.set_state(truss.nominal_pose, np.array([0.02, 0.01]))
    sol = isotruss.solve(problem, solver="sqp-clarabel")
    sol.status, sol.roller_velocities[0]                       # "solved", ~0
    kept = isotruss.Solver("nlopt-slsqp")                     # a backend kept across steps
    kept.solve(problem).objective

See ``help(isotruss.Problem)``, ``help(isotruss.run_loop)``, ``isotruss.PlantProtocol`` and
docs/python.md.
"""

from __future__ import annotations

import json as _json
from typing import Any, Dict, Iterable, Mapping, Optional, Sequence, Union

import numpy as _np

from . import _isotruss
from ._isotruss import (  # noqa: F401  (re-exports)
    DEFAULT_SOLVER,
    AnalysisError,
    Barrier,
    BrokenRollers,
    Controller,
    DetectorError,
    EdgeLengthBounds,
    Estimator,
    EstimatorError,
    FailureDetector,
    ForwardKinematicsEstimator,
    IsotrussError,
    LoopClosure,
    Motion,
    OpenLoopEstimator,
    Piece,
    PlantError,
    Problem,
    ProblemError,
    RigidBody,
    RollerSpeedLimit,
    SimulatedPlant,
    SoftMotion,
    Solution,
    Solver,
    SolverError,
    Truss,
    TrussError,
    polygon_area,
    run_loop,
    solve,
    solvers,
)
from ._plant import PlantProtocol

__version__ = _isotruss.__version__

__all__ = [
    "AnalysisError", "Barrier", "BrokenRollers", "Controller", "DEFAULT_SOLVER",
    "DetectorError", "EdgeLengthBounds", "Estimator", "EstimatorError", "FailureDetector",
    "ForwardKinematicsEstimator", "IsotrussError", "LoopClosure", "Motion",
    "OpenLoopEstimator", "Piece", "PlantError", "PlantProtocol", "Problem", "ProblemError",
    "RigidBody", "RollerSpeedLimit", "SimulatedPlant", "SoftMotion", "Solution", "Solver",
    "SolverError", "Truss", "TrussError", "inspect", "manipulability", "polygon_area",
    "run_loop", "solve", "solvers", "square_path", "step", "table", "track", "workspace",
]

TrussLike = Union[Truss, str]


def _truss(truss: TrussLike) -> Truss:
    return Truss.preset(truss) if isinstance(truss, str) else truss


def _flags(options: Mapping[str, Any]) -> list:
    """Keyword options as ``truss`` command-line flags: ``k_f=2`` → ``--k-f=2``, ``True`` →
    a bare flag, ``False``/``None`` → nothing, a sequence → comma-joined, a mapping
    ``{roller: value}`` → one ``--flag R:V`` per entry."""
    argv = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is None or value is False:
            continue
        if value is True:
            argv.append(flag)
        elif isinstance(value, Mapping):
            for k, v in value.items():
                argv.append(f"{flag}={k}:{v!r}")
        elif isinstance(value, (list, tuple)):
            if value:
                argv.append(flag + "=" + ",".join(repr(v) if isinstance(v, float) else str(v) for v in value))
        elif isinstance(value, float):
            argv.append(f"{flag}={value!r}")
        else:
            argv.append(f"{flag}={value}")
    return argv


def _is_numeric_list(v: list) -> bool:
    if not v:
        return False
    if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return True
    return all(isinstance(x, list) and _is_numeric_list(x) and len(x) == len(v[0]) for x in v)


def _arrays(obj: Any) -> Any:
    """JSON report → dicts whose numeric lists (and rectangular lists of lists) are float64
    arrays; everything else as decoded."""
    if isinstance(obj, dict):
        return {k: _arrays(v) for k, v in obj.items()}
    if isinstance(obj, list):
        if _is_numeric_list(obj):
            return _np.asarray(obj, dtype=_np.float64)
        return [_arrays(v) for v in obj]
    return obj


def _report(subcommand: str, truss: TrussLike, options: Mapping[str, Any], raw: bool) -> Dict[str, Any]:
    text = _isotruss.cli_json(subcommand, _truss(truss), _flags(options))
    data = _json.loads(text)
    return data if raw else _arrays(data)


def inspect(truss: TrussLike = "testbed-2d", *, raw: bool = False) -> Dict[str, Any]:
    """``truss inspect --json``: geometry, rollers, σ_crit, manipulability and J at the
    nominal pose. ``raw=True`` keeps JSON lists instead of arrays."""
    return _report("inspect", truss, {}, raw)


def step(truss: TrussLike = "testbed-2d", *, velocity: Sequence[float], raw: bool = False, **options: Any) -> Dict[str, Any]:
    """``truss step --json``: one control step at the nominal pose with target velocity
    ``velocity``; options as the command's (``solver``, ``broken``, ``prediction``,
    ``no_barrier``, ``speed_limit``, ``soft_motion``, ``dt``, ``k_f``, ``sigma_min``,
    ``alpha``)."""
    return _report("step", truss, {"velocity": list(velocity), **options}, raw)


def track(truss: TrussLike = "testbed-2d", *, raw: bool = False, **options: Any) -> Dict[str, Any]:
    """``truss track --json``: the square path in simulation. Options as the command's, in
    snake case: ``mode`` ("open"/"closed"), ``broken=[1]``, ``unaware``, ``detect``,
    ``degrade={6: 0.66}``, ``fail_at={1: 10.0}``, ``ideal``, ``seed``, ``side``,
    ``max_steps``, ``solver``, ``prediction``, … Keys: ``rmse_mm``, ``endpoint_mm``,
    ``steps``, ``halted_steps``, ``barrier_min``, ``completed``, ``corners_reached``,
    ``median_solve_us``, ``solver``, ``detections``, ``speed_factors``."""
    return _report("track", truss, options, raw)


def table(truss: TrussLike = "testbed-2d", *, raw: bool = False, **options: Any) -> Dict[str, Any]:
    """``truss table --json``: the paper's Table I scenarios (``seeds``, ``detection``,
    ``solver``, …). Keys: ``truss``, ``solver``, ``seeds``, ``scenarios``."""
    return _report("table", truss, {"quiet": True, **options}, raw)


def workspace(truss: TrussLike = "testbed-2d", *, raw: bool = False, **options: Any) -> Dict[str, Any]:
    """``truss workspace --json``: workspace regions by radial sweep and reachability, per
    failure set, and the DTCBF against the fixed threshold (``directions``, ``barrier``,
    ``method``, ``failures``, ``broken``, ``solver``, ``reach_solver``, …)."""
    return _report("workspace", truss, {"quiet": True, **options}, raw)


def manipulability(truss: TrussLike = "testbed-2d", *, raw: bool = False, **options: Any) -> Dict[str, Any]:
    """``truss manipulability --json``: manipulability and condition number along the square
    path with each roller failed in turn (``side``, ``max_steps``, ``solver``, …)."""
    return _report("manipulability", truss, options, raw)


def square_path(truss: Truss, side: float = 0.45) -> _np.ndarray:
    """The corners of the standard square path (docs/conventions.md §3) as ``(5, D)`` goals
    for ``run_loop``: side ``side`` centred on the target's nominal position, counter-clockwise
    from the lower-left corner and closed."""
    c = truss.target_position()
    h = side / 2.0
    goals = _np.tile(c, (5, 1))
    for i, (dx, dy) in enumerate([(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)]):
        goals[i, 0] += dx
        goals[i, 1] += dy
    return goals
