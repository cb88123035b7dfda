"""The reference solvers' table of docs/benchmarks.md: SciPy SLSQP and (when casadi is
installed) CasADi IPOPT beside sqp-clarabel on the hs subset and on a seeded sample of the
paper subset (60 problems with a best known objective and every proven-infeasible one).

    python docs/benchmarks/reference_solvers.py

Needs the isotruss package (pip install ./python) and scipy; casadi is optional.
"""

import pathlib
import random
import tempfile
import time

import isotruss
from isotruss import _isotruss, bench


def main() -> None:
    d = pathlib.Path(tempfile.mkdtemp())
    _isotruss.cli_json(
        "bench", isotruss.Truss.preset("testbed-2d"),
        ["--suite", "--subset", "hs,paper", "--no-rollouts", "--suite-repeats", "1",
         "--multistart", "1", "--quiet", "--write-problems", str(d)])
    hs = bench.load(d / "hs.json")
    paper = bench.load(d / "paper.json")
    random.seed(1)
    sample = random.sample([p for p in paper if p.best_known is not None], 60)
    sample += [p for p in paper if p.infeasible]
    for name, problems in (("hs", hs), ("paper sample", sample)):
        t0 = time.time()
        out = bench.run(problems, bench.reference_solvers(), backends=["sqp-clarabel"],
                        repeats=1, time_limit=1.0)
        print(f"{name}: {len(problems)} problems, {time.time() - t0:.1f} s")
        for s in out["summary"]:
            cells = [f"{a['accuracy']} {100 * a['success_rate']:.1f}% "
                     f"(claimed, unverified {a['claimed_unverified']}, "
                     f"sgm {a['shifted_geomean_us'] or float('nan'):.1f} µs)"
                     for a in s["accuracies"]]
            print(f"  {s['solver']:<14} {s['problems']} problems: " + "; ".join(cells))


if __name__ == "__main__":
    main()
