"""Adjoint-based strategy (reference [1]): candidates at the peaks of the co-states."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.strategies.base import PoolStrategy, StrategyContext, unit
from torchtraj.strategies.peaks import qualifying_peaks

SIGNALS = ("norm", "components")


@dataclass
class AdjointStrategy(PoolStrategy):
    """For each qualifying peak ``t_m`` of the co-states on the trajectory's grid, add
    ``x_ref(t_m) +/- mu * lambda(t_m) / ||lambda(t_m)||``.

    ``signal="norm"`` (``docs/method.md``) takes the peaks of ``||lambda(t)||``;
    ``signal="components"`` those of every ``|lambda_j(t)|`` (the paper's "local maxima of
    the co-states"), useful where the norm has no interior maximum, as on the Manutec r3.
    """

    mu: float = 0.1
    peak_prominence: float = 0.1
    signal: str = "norm"
    name: str = "adjoint"

    def __post_init__(self):
        super().__post_init__()
        if self.signal not in SIGNALS:
            raise ConfigError(f"AdjointStrategy.signal must be one of {SIGNALS}, got {self.signal!r}")

    def peak_indices(self, lam: np.ndarray) -> list[int]:
        """Grid indices of the qualifying co-state peaks, ``lam (T, n_x)``, in time order."""
        if self.signal == "norm":
            return qualifying_peaks(np.linalg.norm(lam, axis=1), self.peak_prominence)
        return sorted({m for j in range(lam.shape[1]) for m in qualifying_peaks(np.abs(lam[:, j]),
                                                                               self.peak_prominence)})

    def raw_candidates(self, trajectory, ctx: StrategyContext):
        lam = np.asarray(trajectory.costate, dtype=np.float64)
        out = []
        for m in self.peak_indices(lam):
            direction = unit(lam[m])
            if direction is None:
                continue
            x_ref = np.asarray(trajectory.x[m], dtype=np.float64)
            out += [(x_ref + self.mu * direction, x_ref), (x_ref - self.mu * direction, x_ref)]
        return out
