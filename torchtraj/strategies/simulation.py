"""Simulation-based strategy (paper eq. 7): where the learned policy starts to drift."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.strategies.base import PoolStrategy, StrategyContext, unit
from torchtraj.strategies.peaks import distinguished_peak, rising_start


@dataclass
class SimulationStrategy(PoolStrategy):
    """Simulate the current policy from ``x_ref(0)`` on a fine grid, take the deviation
    ``d(t_i) = x_sim(t_i) - x_ref(t_i)``, find its distinguished peak ``t_p`` and add
    ``x_ref(t_v) + mu * d(t_p) / ||d(t_p)||``."""

    mu: float = 0.1
    grid_points: int = 200
    peak_prominence: float = 0.1
    name: str = "simulation"

    def raw_candidates(self, trajectory, ctx: StrategyContext):
        if ctx.rollout is None:
            raise ConfigError("the simulation strategy needs a rollout (learned-policy simulator) in its context")
        if ctx.approximator is None or not getattr(ctx.approximator, "is_fitted", True):
            return []
        t, x_ref, _ = trajectory.sample(self.grid_points)
        x_sim = np.asarray(ctx.rollout(np.asarray(x_ref[0]), t), dtype=np.float64)
        k = min(len(x_sim), len(x_ref))  # a simulation that left the box stops early
        deviation = x_sim[:k] - x_ref[:k]
        norms = np.linalg.norm(deviation, axis=1)
        peak = distinguished_peak(norms, self.peak_prominence)
        if peak is None:
            return []
        direction = unit(deviation[peak])
        if direction is None:
            return []
        start = np.asarray(x_ref[rising_start(norms, peak)], dtype=np.float64)
        return [(start + self.mu * direction, start)]
