"""Studies that outgrow one machine: workspace sweeps as independent jobs.

Each (failure set, direction) sweep is deterministic and independent of every other, so the
same jobs can run in-process on rayon (as ``truss workspace`` runs them) or be mapped over a
Dask cluster, with identical results. Dask is optional: ``pip install ./python[dask]``.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from . import _isotruss
from ._isotruss import Truss

__all__ = ["workspace", "jobs"]


def jobs(failure_sets: Sequence[Sequence[int]], directions: int) -> List[tuple]:
    """The job list, set by set, direction by direction: ``[(failed, k), …]``."""
    return [(list(s), k) for s in failure_sets for k in range(directions)]


def _run_job(truss: Truss, failed: List[int], k: int, settings: Dict[str, Any]) -> Dict[str, Any]:
    return _isotruss.sweep_job(truss, failed, k, **settings)


def workspace(
    truss: Truss,
    failure_sets: Sequence[Sequence[int]] = ((),),
    directions: int = 72,
    client: Optional[Any] = None,
    **sweep: Any,
) -> Dict[str, Dict[str, Any]]:
    """Radial-sweep workspace regions of ``truss`` for each failure set (1-based roller
    labels; ``()`` is the nominal robot) over ``directions`` uniformly spread directions.

    With ``client=None`` the jobs run in this process on rayon threads; with a Dask
    ``distributed.Client`` they are mapped over its cluster (one task per job) and gathered.
    The results are identical either way. ``sweep`` holds further sweep settings
    (``SweepConfig`` fields: ``barrier="dtcbf"|"threshold"``, ``prediction``,
    ``sigma_min``, ``alpha``, ``solver``, ``fallbacks``, ``length_bounds``, …).

    Returns ``{label: {"rollers", "label", "area_m2", "boundary" (directions, 2),
    "directions": [per-direction dicts]}}`` keyed by the failure-set label (``"nominal"``,
    ``"R1"``, ``"R1+R4"``).
    """
    settings = dict(sweep, directions=directions)
    job_list = jobs(failure_sets, directions)
    if client is None:
        results = _isotruss.sweep_jobs(truss, job_list, **settings)
    else:
        futures = client.map(
            _run_job,
            [truss] * len(job_list),
            [f for f, _ in job_list],
            [k for _, k in job_list],
            [settings] * len(job_list),
            pure=False,
        )
        results = client.gather(futures)
    regions: Dict[str, Dict[str, Any]] = {}
    for i, s in enumerate(failure_sets):
        dirs = results[i * directions:(i + 1) * directions]
        boundary = np.array([d["end"] for d in dirs], dtype=np.float64).reshape(-1, 2)
        label = Truss.failure_set_label(list(s))
        regions[label] = {
            "rollers": list(s),
            "label": label,
            "area_m2": _isotruss.polygon_area(boundary),
            "boundary": boundary,
            "directions": dirs,
        }
    return regions
