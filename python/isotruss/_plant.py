"""The plant protocol: what ``isotruss.run_loop`` needs from a robot."""

from __future__ import annotations

import sys

import numpy as np

if sys.version_info >= (3, 8):
    from typing import Protocol, runtime_checkable
else:  # pragma: no cover
    from typing_extensions import Protocol, runtime_checkable


@runtime_checkable
class PlantProtocol(Protocol):
    """A robot (simulated or real) the controller loop can drive.

    Any object with these methods can be passed as ``plant`` to ``isotruss.run_loop``, e.g. a
    MuJoCo model or a hardware driver. ``isotruss.SimulatedPlant`` satisfies it too.

    - ``apply(roller_velocities, dt)``: command the ``(m,)`` roller velocities (m/s, R1
      first) for ``dt`` seconds and return when the period is over. Raise any exception to
      stop the loop; ``run_loop`` re-raises it unchanged.
    - ``encoders()``: the ``(m,)`` roller displacement readings (m), read once before the
      loop and after every ``apply``.
    - ``positions()`` (optional): the true ``(D*N,)`` pose, for evaluation only (the traced
      path and the true σ_crit); the controller never sees it.

    The loop calls these with the GIL held and releases it for everything else.
    """

    def apply(self, roller_velocities: np.ndarray, dt: float) -> None: ...

    def encoders(self) -> np.ndarray: ...
