"""The integrators strategies use, built on the batched closed-loop simulator, and their settings."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.simulation import ConstantControl, LearnedPolicy, simulate
from torchtraj.strategies.base import Flow, Rollout
from torchtraj.systems import ControlSystem

#: relative integrator tolerances must lie below this (above it the step control does nothing)
MAX_RTOL = 0.1


@dataclass
class StrategySimulation:
    """Integrator settings of the strategies: the learned-policy rollout of the simulation
    strategy and the fixed-control flow of the sensitivity strategy (whose error must stay far
    below its ``eps``)."""

    rollout_rtol: float = 1e-6
    rollout_atol: float = 1e-8
    flow_rtol: float = 1e-12
    flow_atol: float = 1e-13

    def __post_init__(self):
        self.check()

    def check(self) -> None:
        """Refuse tolerances that are not numbers, not finite, not positive, or (``rtol``) not below
        :data:`MAX_RTOL`, with a :class:`ConfigError` naming ``simulation.<setting>``."""
        for name in ("rollout_rtol", "rollout_atol", "flow_rtol", "flow_atol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
                    or value <= 0:
                raise ConfigError(f"simulation.{name} must be a positive finite number, got {value!r}")
            if name.endswith("rtol") and not value < MAX_RTOL:
                raise ConfigError(f"simulation.{name} must lie in (0, {MAX_RTOL:g}) (a relative tolerance), "
                                  f"got {value!r}")


def make_flow(system: ControlSystem, settings: StrategySimulation) -> Flow:
    """``flow(x (B, n_x), u (B, n_u), dt) -> (B, n_x)``: controls held for ``dt`` (Dormand-Prince)."""

    def flow(x: torch.Tensor, u: torch.Tensor, dt: float) -> torch.Tensor:
        result = simulate(system, ConstantControl(u), x, float(dt), rtol=settings.flow_rtol,
                          atol=settings.flow_atol, check_box=False)
        return result.x_final

    return flow


def make_rollout(system: ControlSystem, approximator, control_box: Box, settings: StrategySimulation) -> Rollout:
    """``rollout(x_start (n_x,), t (K,)) -> x (K', n_x)`` under the approximator's mean (clipped);
    rows after the simulation left the widened box are dropped (``K' <= K``).

    A batch ``x_start (B, n_x)`` is simulated together and gives ``x (B, K, n_x)``, NaN on the
    grid points after a row left the box."""

    def rollout(x_start: np.ndarray, t: np.ndarray) -> np.ndarray:
        policy = LearnedPolicy(approximator, control_box)
        starts = np.asarray(x_start, dtype=np.float64)
        x0 = torch.as_tensor(np.atleast_2d(starts), dtype=torch.float64)
        grid = torch.as_tensor(np.asarray(t), dtype=torch.float64)
        result = simulate(system, policy, x0, float(t[-1]), grid, rtol=settings.rollout_rtol,
                          atol=settings.rollout_atol)
        x = result.x.cpu().numpy()
        if starts.ndim == 2:
            return x
        return x[0][np.all(np.isfinite(x[0]), axis=1)]

    return rollout
