"""The paper's square path with R1 broken: failure-unaware open loop, failure-aware open
loop and closed loop, on the simulated testbed, with a matplotlib figure.

    python python/examples/square_path_r1_broken.py [--out square_r1.png]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import isotruss  # noqa: E402
from isotruss import Controller, ForwardKinematicsEstimator, OpenLoopEstimator, SimulatedPlant, Truss  # noqa: E402


def run(truss, aware: bool, closed: bool):
    plant = SimulatedPlant(truss, failed=[1])
    controller = Controller(truss, known_failures=[1] if aware else [])
    estimator = ForwardKinematicsEstimator(truss) if closed else OpenLoopEstimator(truss)
    return isotruss.run_loop(controller, plant, estimator, isotruss.square_path(truss), max_steps=600)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="square_r1.png")
    args = parser.parse_args()
    truss = Truss.preset("testbed-2d")
    goals = isotruss.square_path(truss)
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(goals[:, 0], goals[:, 1], "k--", lw=1, label="square path")
    for name, aware, closed in [("OL-U", False, False), ("OL-A", True, False), ("CL", True, True)]:
        out = run(truss, aware, closed)
        traced = out["traced"]
        ax.plot(traced[:, 0], traced[:, 1], label=f"{name}: {out['goals_reached']}/5 corners (estimated), "
                f"{out['halted_steps']} halts, min σ_crit {out['barrier_min']:.3f}")
        print(f"{name}: {out['steps']} periods, {out['goals_reached']} of 5 corners, "
              f"median solve {np.median(out['solve_times_us']):.0f} µs")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("testbed-2d, R1 broken")
    ax.legend(fontsize=8)
    fig.savefig(args.out, dpi=150, bbox_inches="tight")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
