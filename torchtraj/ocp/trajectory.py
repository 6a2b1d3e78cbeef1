"""The :class:`Trajectory` value object: one optimal (or failed) solve and how it was made.

Owned by the OCP module; the simulation, evaluation and learning loop read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One solve of a point-to-point problem.

    Arrays (float64 numpy), ``T`` grid points from 0 to ``final_time``:
    ``t (T,)``, ``x (T, n_x)``, ``u (T, n_u)``, ``costate (T, n_x)`` (approximates
    ``dV/dx`` along the trajectory).  ``x_start (n_x,)`` is the requested start.
    A failed solve has ``success=False`` and ``status`` says why; its arrays may be
    empty or hold the solver's last iterate.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    costate: np.ndarray
    x_start: np.ndarray
    final_time: float
    cost: float
    success: bool
    status: str
    iterations: int = 0
    wall_time: float = 0.0
    method: str = "hermite_simpson"
    settings: dict = field(default_factory=dict)

    @property
    def n_x(self) -> int:
        return int(self.x_start.shape[-1])
