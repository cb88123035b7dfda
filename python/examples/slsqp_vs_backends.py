"""One control step (testbed-2d, R1 broken, the paper's problem) solved by
scipy.optimize.minimize(method="SLSQP") and by every isotruss backend, side by side with
times and objectives.

The SciPy version states the problem from the Truss's matrices (a few lines of NumPy):
minimise ‖R ẋ‖² + k_f ΔLᵀ R ẋ subject to the motion, rigid-body, loop-closure and broken-roller
rows, and the DTCBF with the paper's Euler prediction σ_crit(R(x + Δt ẋ)) − σ_min ≥
(1 − α)(σ_crit(R(x)) − σ_min).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

import isotruss
from isotruss import Problem, Truss

DT, K_F, SIGMA_MIN, ALPHA = 0.5, 1.0, 0.05, 0.2


def scipy_step(truss: Truss, x: np.ndarray, v: np.ndarray, broken):
    R = truss.rigidity_matrix(x)
    dL = truss.edge_lengths(x) - truss.nominal_lengths
    D, n = truss.dim, x.size
    A_move = np.zeros((D, n))
    A_move[:, D * truss.target:D * truss.target + D] = np.eye(D)
    A_fixed = np.zeros((len(truss.fixed), n))
    for row, (vertex, axis) in enumerate(truss.fixed):
        A_fixed[row, D * vertex + axis] = 1.0
    tri = np.arange(truss.num_edges) // 3
    A_loop = np.stack([R[tri == t].sum(axis=0) for t in range(truss.num_edges // 3)])
    A_broken = (np.linalg.pinv(truss.roller_matrix) @ R)[[r - 1 for r in broken]]
    A = np.vstack([A_move, A_fixed, A_loop, A_broken])
    b = np.concatenate([v, np.zeros(A.shape[0] - D)])
    h0 = truss.sigma_crit(x) - SIGMA_MIN
    cons = [{"type": "eq", "fun": lambda z: A @ z - b, "jac": lambda z: A},
            {"type": "ineq", "fun": lambda z: truss.sigma_crit(x + DT * z) - SIGMA_MIN - (1 - ALPHA) * h0}]
    P, q = 2 * R.T @ R, K_F * R.T @ dL
    t0 = time.perf_counter()
    res = minimize(lambda z: 0.5 * z @ P @ z + q @ z, np.zeros(n), jac=lambda z: P @ z + q,
                   constraints=cons, method="SLSQP", options={"ftol": 1e-12, "maxiter": 100})
    return res, time.perf_counter() - t0


def main() -> None:
    truss = Truss.preset("testbed-2d")
    x, v = truss.nominal_pose, np.array([0.02, 0.01])
    res, t = scipy_step(truss, x, v, broken=[1])
    rows = [("scipy SLSQP", "solved" if res.success else res.message, res.fun, res.nit, t)]
    problem = Problem.paper(truss, broken=[1])
    problem.set_state(x, v)
    for name in isotruss.solvers():
        times = []
        for _ in range(20):
            sol = isotruss.solve(problem, solver=name)
            times.append(sol.solve_time)
        rows.append((name, sol.status, sol.objective, sol.iterations, float(np.median(times))))
    print(f"{'solver':<18} {'status':<10} {'objective':>14} {'iter':>5} {'time (µs)':>10}")
    for name, status, f, it, t in rows:
        print(f"{name:<18} {str(status):<10} {f:>14.6e} {it:>5} {t * 1e6:>10.0f}")


if __name__ == "__main__":
    main()
