"""Adjoint-based strategy (reference [1]): candidates at the peaks of the co-state norm."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchtraj.strategies.base import PoolStrategy, StrategyContext, unit
from torchtraj.strategies.peaks import qualifying_peaks


@dataclass
class AdjointStrategy(PoolStrategy):
    """For each qualifying peak ``t_m`` of ``||lambda(t)||`` on the trajectory's grid, add
    ``x_ref(t_m) +/- mu * lambda(t_m) / ||lambda(t_m)||``."""

    mu: float = 0.1
    peak_prominence: float = 0.1
    name: str = "adjoint"

    def raw_candidates(self, trajectory, ctx: StrategyContext):
        lam = np.asarray(trajectory.costate, dtype=np.float64)
        out = []
        for m in qualifying_peaks(np.linalg.norm(lam, axis=1), self.peak_prominence):
            direction = unit(lam[m])
            if direction is None:
                continue
            x_ref = np.asarray(trajectory.x[m], dtype=np.float64)
            out += [(x_ref + self.mu * direction, x_ref), (x_ref - self.mu * direction, x_ref)]
        return out
