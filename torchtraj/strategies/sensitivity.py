"""Sensitivity-based strategy (paper eqs. 4-6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchtraj.errors import ConfigError
from torchtraj.strategies.base import PoolStrategy, StrategyContext, unit
from torchtraj.strategies.peaks import distinguished_peak, rising_start


def sensitivity_vectors(flow, x: torch.Tensor, u: torch.Tensor, dt: float, eps: float) -> torch.Tensor:
    """Eq. 5 at each grid point: ``p_j = ||(M(x + eps e_j) - M(x)) / eps||``.

    ``x (k, n_x)``, ``u (k, n_u)``; the flow ``M`` holds ``u`` fixed for ``dt``.  All
    ``k (n_x + 1)`` integrations run as one batch.  Returns ``p (k, n_x)``.
    """
    k, n = x.shape
    eye = torch.eye(n, dtype=x.dtype, device=x.device)
    starts = torch.cat([x.unsqueeze(1), x.unsqueeze(1) + eps * eye], 1)  # (k, n + 1, n)
    controls = u.unsqueeze(1).expand(k, n + 1, u.shape[-1])
    ends = flow(starts.reshape(-1, n), controls.reshape(k * (n + 1), -1), dt).reshape(k, n + 1, n)
    partial = (ends[:, 1:, :] - ends[:, :1, :]) / eps  # (k, j, n)
    return torch.linalg.vector_norm(partial, dim=-1)


@dataclass
class SensitivityStrategy(PoolStrategy):
    """On a coarse grid, find the distinguished peak ``t_p`` of ``||p(t_i)||`` and add
    ``x_ref(t_v) +/- mu * p(t_p) / ||p(t_p)||`` (``t_v``: where the rise to the peak starts)."""

    mu: float = 0.1
    grid_points: int = 15
    delta_t: float = 0.05
    eps: float = 1e-6
    peak_prominence: float = 0.1
    name: str = "sensitivity"

    def raw_candidates(self, trajectory, ctx: StrategyContext):
        if ctx.flow is None:
            raise ConfigError("the sensitivity strategy needs a flow (fixed-control integrator) in its context")
        _, x, u = trajectory.sample(self.grid_points)
        x_t = torch.as_tensor(x, dtype=torch.float64)
        p = sensitivity_vectors(ctx.flow, x_t, torch.as_tensor(u, dtype=torch.float64), self.delta_t, self.eps)
        p = p.cpu().numpy()
        peak = distinguished_peak(np.linalg.norm(p, axis=1), self.peak_prominence)
        if peak is None:
            return []
        direction = unit(p[peak])
        if direction is None:
            return []
        x_ref = np.asarray(x[rising_start(np.linalg.norm(p, axis=1), peak)], dtype=np.float64)
        return [(x_ref + self.mu * direction, x_ref), (x_ref - self.mu * direction, x_ref)]
