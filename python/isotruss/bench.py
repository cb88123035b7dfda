"""The solver benchmark suite from Python: time and verify any Python callable on the
suite's problems, beside isotruss's own backends (docs/benchmarks.md).

A *solver* is a callable ``solver(problem) -> dict`` taking a :class:`BenchProblem` and
returning at least ``z`` (the point, ``(n,)``) and ``status`` (``"solved"``,
``"almost_solved"``, ``"iteration_limit"``, ``"infeasible"`` or ``"numerical_failure"``:
what the solver claims), optionally ``iterations``. It reads the problem through
``problem.start``, ``problem.data()`` (``P, q, A_eq, b_eq, A_in, b_in``),
``problem.objective(z)`` (value and gradient), ``problem.ineq(z)`` (``g(z) ≥ 0`` and its
Jacobian) and ``problem.eq(z)`` (``h(z) = 0``). Raising :class:`NotImplementedError`
reports the problem as unsupported (not failed).

The point is then measured by truss-opt (``problem.measure``) and judged by the suite's
rule (``problem.success``): every constraint within the tolerance and the objective within
it, relatively, of the best known, at 1e-3, 1e-6 and 1e-9, the call within the time limit.
On a problem proven infeasible (``problem.infeasible``: its file carries a certificate,
checked when loaded) the rule is instead that the solver returned status ``"infeasible"``.

Example::

    from isotruss import bench
    problems = bench.load("out/problems/hs.json")
    result = bench.run(problems, {"scipy-slsqp": bench.scipy_slsqp}, backends=["sqp-clarabel"])
    result["summary"][0]["accuracies"][0]["success_rate"]
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _isotruss

BenchProblem = _isotruss.BenchProblem

#: Accuracy names and tolerances, in the order of every ``success`` list.
ACCURACIES = (("low", 1e-3), ("medium", 1e-6), ("high", 1e-9))

#: Statuses that claim a solution.
SOLVED = ("solved", "almost_solved")

#: Violation above which a claimed success is reported ``constraint_violation`` (the
#: backends' default verification tolerance).
VERIFY_TOL = 1e-6

Solver = Callable[[Any], Mapping[str, Any]]


def load(paths: Union[str, Path, Iterable[Union[str, Path]]], size_cap: int = 100) -> List[Any]:
    """The problems of one or more problem files (``truss bench --suite --write-problems``),
    those on trusses above ``size_cap`` triangles left out."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: List[Any] = []
    for p in paths:
        out.extend(BenchProblem.load(str(p), size_cap))
    return out


def _record(problem: Any, name: str, outcome: str, reason: Optional[str] = None) -> Dict[str, Any]:
    n = len(ACCURACIES)
    return {
        "problem": problem.id, "subset": problem.subset, "solver": name, "outcome": outcome,
        "reason": reason, "claimed_status": None, "status": None, "objective": None,
        "best_known": problem.best_known, "max_violation": None, "iterations": None,
        "time_us": None, "over_time_limit": False, "success": [False] * n,
        "claimed_unverified": [False] * n,
    }


def run_callable(problem: Any, name: str, solver: Solver, repeats: int = 3,
                 time_limit: float = 1.0) -> Dict[str, Any]:
    """One Python solver on one problem, as the suite runs a backend: one untimed call,
    ``repeats`` timed ones (median recorded), the first timed point measured and judged."""
    if problem.best_known is None and not problem.infeasible:
        return _record(problem, name, "no-reference", "no backend found a verified solution")
    results, times = [], []
    for _ in range(max(repeats, 1) + 1):
        t0 = time.perf_counter()
        try:
            out = solver(problem)
        except NotImplementedError as e:
            return _record(problem, name, "unsupported", str(e) or "not supported")
        except Exception as e:  # a solver crash is a failure, recorded with its message
            return _record(problem, name, "error", f"{type(e).__name__}: {e}")
        times.append(time.perf_counter() - t0)
        results.append(out)
        if times[-1] > time_limit:
            break
    timed = times[1:] if len(times) > 1 else times
    first = results[1] if len(results) > 1 else results[0]
    time_us = statistics.median(timed) * 1e6
    z = np.asarray(first.get("z"), dtype=np.float64).reshape(-1)
    claimed = str(first.get("status", "numerical_failure"))
    objective, violation = problem.measure(z) if z.shape == (problem.num_vars,) else (np.inf, np.inf)
    over = time_us > time_limit * 1e6
    success = [not over and s for s in problem.success(objective, violation, claimed)]
    rec = _record(problem, name, "ran", "over the time limit" if over else None)
    rec.update(
        claimed_status=claimed,
        status="constraint_violation" if claimed in SOLVED and violation > VERIFY_TOL else claimed,
        objective=float(objective), max_violation=float(violation),
        iterations=int(first.get("iterations", 0)), time_us=time_us, over_time_limit=over,
        success=success, claimed_unverified=[claimed in SOLVED and not s for s in success],
    )
    return rec


def _finite(v: Any) -> Any:
    """JSON-safe: non-finite floats as large finite ones (the summaries only compare them)."""
    if isinstance(v, float) and not np.isfinite(v):
        return 1e308 if v > 0 else -1e308
    return v


def summary(records: Sequence[Mapping[str, Any]], solvers: Sequence[str], time_limit: float = 1.0) -> List[Dict[str, Any]]:
    """The suite's summaries per solver (success rate, claimed-but-unverified count, shifted
    geometric mean, performance profile ``[[τ, ρ], …]`` and wins per accuracy), computed by
    the same Rust code as ``truss bench --suite``."""
    clean = [{k: _finite(v) for k, v in r.items()} for r in records]
    return json.loads(_isotruss.bench_summary(json.dumps(clean), list(solvers), time_limit))


def run(problems: Sequence[Any], solvers: Mapping[str, Solver], backends: Sequence[str] = (),
        repeats: int = 3, time_limit: float = 1.0) -> Dict[str, Any]:
    """Every isotruss backend in ``backends`` and every Python solver in ``solvers`` on
    every problem. Returns ``{"records": [...], "summary": [...]}`` (records in problem
    order, then backends, then Python solvers)."""
    records = []
    for p in problems:
        for b in backends:
            records.append(dict(p.run_backend(b, repeats, time_limit)))
        for name, solver in solvers.items():
            records.append(run_callable(p, name, solver, repeats, time_limit))
    names = list(backends) + list(solvers)
    return {"records": records, "summary": summary(records, names, time_limit)}


def scipy_slsqp(problem: Any, max_iter: int = 100, ftol: float = 1e-10) -> Dict[str, Any]:
    """SciPy's SLSQP (the paper's solver) on a suite problem, with exact gradients and
    Jacobians. The iteration cap is the project's default (100)."""
    from scipy.optimize import minimize

    d = problem.data()
    cons = []
    if d["A_eq"].shape[0]:
        A, b = d["A_eq"], d["b_eq"]
        cons.append({"type": "eq", "fun": lambda z: A @ z - b, "jac": lambda z: A})
    if d["A_in"].shape[0]:
        A, b = d["A_in"], d["b_in"]
        finite = np.isfinite(b)
        A, b = A[finite], b[finite]
        if A.shape[0]:
            cons.append({"type": "ineq", "fun": lambda z: b - A @ z, "jac": lambda z: -A})
    if d["num_ineq"]:
        cons.append({"type": "ineq", "fun": lambda z: problem.ineq(z)[0], "jac": lambda z: problem.ineq(z)[1]})
    if d["num_eq"]:
        cons.append({"type": "eq", "fun": lambda z: problem.eq(z)[0], "jac": lambda z: problem.eq(z)[1]})
    res = minimize(lambda z: problem.objective(z), problem.start, jac=True, method="SLSQP",
                   constraints=cons, options={"maxiter": max_iter, "ftol": ftol})
    status = "solved" if res.success else ("iteration_limit" if res.status == 9 else "numerical_failure")
    return {"z": res.x, "status": status, "iterations": int(res.nit)}


def casadi_available() -> bool:
    """Whether the optional ``casadi`` package can be imported."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def casadi_ipopt(problem: Any, max_iter: int = 100, tol: float = 1e-9) -> Dict[str, Any]:
    """CasADi's IPOPT on a suite problem. The linear data are symbolic; the nonlinear
    terms (the barrier row of a step problem, an HS problem's callbacks) enter through
    ``casadi.Callback`` objects with their exact Jacobians. Raises ``ImportError`` without
    casadi."""
    import casadi as ca

    d = problem.data()
    n = problem.num_vars

    class _Fn(ca.Callback):
        """A vector function of z with its Jacobian, from the problem's callbacks."""

        def __init__(self, name: str, fn: Callable, m: int):
            ca.Callback.__init__(self)
            self.fn, self.m = fn, m
            self.construct(name, {"enable_fd": False})

        def get_n_in(self): return 1
        def get_n_out(self): return 1
        def get_sparsity_in(self, i): return ca.Sparsity.dense(n, 1)
        def get_sparsity_out(self, i): return ca.Sparsity.dense(self.m, 1)
        def eval(self, arg): return [ca.DM(self.fn(np.asarray(arg[0]).reshape(-1))[0])]
        def has_jacobian(self): return True

        def get_jacobian(self, name, inames, onames, opts):
            outer = self

            class _Jac(ca.Callback):
                def __init__(self):
                    ca.Callback.__init__(self)
                    self.construct(name, opts)

                def get_n_in(self): return 2
                def get_n_out(self): return 1
                def get_sparsity_in(self, i):
                    return ca.Sparsity.dense(n, 1) if i == 0 else ca.Sparsity.dense(outer.m, 1)
                def get_sparsity_out(self, i): return ca.Sparsity.dense(outer.m, n)
                def eval(self, arg):
                    return [ca.DM(np.atleast_2d(outer.fn(np.asarray(arg[0]).reshape(-1))[1]))]

            self._jac = _Jac()
            return self._jac

    z = ca.MX.sym("z", n)
    f = 0.5 * ca.mtimes([z.T, ca.DM(d["P"]), z]) + ca.mtimes(ca.DM(d["q"]).T, z)
    keep = []
    if d["nonlinear_objective"]:
        obj = _Fn("f", lambda x: (np.atleast_1d(problem.objective(x)[0] - 0.5 * x @ d["P"] @ x - d["q"] @ x),
                                 np.atleast_2d(problem.objective(x)[1] - d["P"] @ x - d["q"])), 1)
        keep.append(obj)
        f = f + obj(z)
    g, lbg, ubg = [], [], []
    if d["A_eq"].shape[0]:
        g.append(ca.mtimes(ca.DM(d["A_eq"]), z)); lbg += list(d["b_eq"]); ubg += list(d["b_eq"])
    if d["A_in"].shape[0]:
        g.append(ca.mtimes(ca.DM(d["A_in"]), z)); lbg += [-np.inf] * len(d["b_in"]); ubg += list(d["b_in"])
    if d["num_ineq"]:
        gi = _Fn("g", problem.ineq, d["num_ineq"]); keep.append(gi)
        g.append(gi(z)); lbg += [0.0] * d["num_ineq"]; ubg += [np.inf] * d["num_ineq"]
    if d["num_eq"]:
        he = _Fn("h", problem.eq, d["num_eq"]); keep.append(he)
        g.append(he(z)); lbg += [0.0] * d["num_eq"]; ubg += [0.0] * d["num_eq"]
    nlp = {"x": z, "f": f, "g": ca.vertcat(*g) if g else ca.MX(0, 1)}
    opts = {"ipopt.max_iter": max_iter, "ipopt.tol": tol, "ipopt.print_level": 0, "print_time": False,
            "ipopt.hessian_approximation": "limited-memory", "ipopt.bound_relax_factor": 0.0,
            "ipopt.constr_viol_tol": 1e-10}
    solver = ca.nlpsol("s", "ipopt", nlp, opts)
    res = solver(x0=problem.start, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    ok = stats.get("success", False)
    ret = stats.get("return_status", "")
    status = "solved" if ok else ("iteration_limit" if "Maximum_Iterations" in ret else
                                  "infeasible" if "Infeasible" in ret else "numerical_failure")
    return {"z": np.asarray(res["x"]).reshape(-1), "status": status,
            "iterations": int(stats.get("iter_count", 0))}


def reference_solvers() -> Dict[str, Solver]:
    """The reference solvers available here: SciPy SLSQP, and CasADi IPOPT when casadi is
    installed."""
    out: Dict[str, Solver] = {"scipy-slsqp": scipy_slsqp}
    if casadi_available():
        out["casadi-ipopt"] = casadi_ipopt
    return out
