"""Overhead of ``isotruss.solve`` over the Rust step it wraps.

For each backend, the paper's step (testbed-2d, R1 broken, v = (0.02, 0.01) m/s) is solved
``--repeats`` times from Python. Each call's wall time (time.perf_counter_ns around
``isotruss.solve``), once with a kept ``isotruss.Solver`` (as a Rust controller keeps its
backend) and once by name (a fresh backend per call, as ``truss step``: built, solved, dropped), is paired with
``Solution.step_time``, the wall time of the Rust
``NlpSolver::solve`` call measured inside the extension (by name: with the backend's
construction and drop); the difference is the binding's
cost: backend lookup, argument conversion, releasing and re-taking the GIL, building the
Solution object. Medians are printed (never asserted in a test).

    python python/benchmarks/solve_overhead.py [--repeats 2000] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import isotruss
from isotruss import Problem, Truss


def measure(problem: Problem, solver, repeats: int) -> dict:
    for _ in range(50):  # warm-up
        isotruss.solve(problem, solver=solver)
    calls, steps = [], []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        sol = isotruss.solve(problem, solver=solver)
        t1 = time.perf_counter_ns()
        calls.append((t1 - t0) / 1e3)
        steps.append(sol.step_time * 1e6)
    overhead = [c - s for c, s in zip(calls, steps)]
    return {
        "solver": solver if isinstance(solver, str) else solver.name,
        "backend": "fresh per call (by name)" if isinstance(solver, str) else "kept (isotruss.Solver)",
        "python_call_median_us": statistics.median(calls),
        "rust_step_median_us": statistics.median(steps),
        "overhead_median_us": statistics.median(overhead),
        "overhead_p90_us": float(np.percentile(overhead, 90)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    truss = Truss.preset("testbed-2d")
    problem = Problem.paper(truss, broken=[1])
    problem.set_state(truss.nominal_pose, np.array([0.02, 0.01]))
    rows = []
    for name in isotruss.solvers():
        rows.append(measure(problem, isotruss.Solver(name), args.repeats))
        rows.append(measure(problem, name, args.repeats))
    if args.json:
        print(json.dumps(rows))
        return
    print(f"{'backend':<18} {'how':<26} {'Python call':>12} {'Rust step':>10} {'overhead':>9} {'p90':>7}  (µs, medians of {args.repeats})")
    for r in rows:
        print(f"{r['solver']:<18} {r['backend']:<26} {r['python_call_median_us']:>12.1f} {r['rust_step_median_us']:>10.1f} "
              f"{r['overhead_median_us']:>9.2f} {r['overhead_p90_us']:>7.2f}")


if __name__ == "__main__":
    main()
