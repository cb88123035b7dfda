"""A workspace sweep of the testbed: the nominal robot and each single roller failure, with
the reachable regions drawn. Pass a Dask scheduler address to run the jobs on a cluster.

    python python/examples/workspace_sweep.py [--directions 36] [--scheduler tcp://host:8786]
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from isotruss import Truss, studies  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--directions", type=int, default=36)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--out", default="workspace.png")
    args = parser.parse_args()
    truss = Truss.preset("testbed-2d")
    sets = [()] + [(r,) for r in range(1, truss.num_rollers + 1)]
    client = None
    if args.scheduler:
        from distributed import Client
        client = Client(args.scheduler)
    regions = studies.workspace(truss, sets, args.directions, client=client)
    nominal = regions["nominal"]["area_m2"]
    fig, ax = plt.subplots(figsize=(6, 6))
    for label, region in regions.items():
        b = np.vstack([region["boundary"], region["boundary"][:1]])
        ax.plot(b[:, 0], b[:, 1], lw=2 if label == "nominal" else 1, label=f"{label}: {region['area_m2']:.4f} m²")
        print(f"{label:<8} {region['area_m2']:.5f} m²  ({100 * region['area_m2'] / nominal:.1f} % of nominal)")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title(f"testbed-2d workspace, {args.directions} directions (DTCBF sweep)")
    fig.savefig(args.out, dpi=150, bbox_inches="tight")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
