"""Small settings objects of the learning loop, selectable with ``class_path``/``init_args``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.ocp import DirectCollocation
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import ControlSystem


class Transcription:
    """An OCP transcription for the loop, chosen in configs with ``class_path``/``init_args``:
    :class:`Trapezoidal`, :class:`HermiteSimpson` or :class:`Radau`, on ``intervals`` equal
    intervals, with IPOPT options overriding the solver's defaults."""

    method: str = ""

    def __init__(self, intervals: int = 50, ipopt_options: dict | None = None):
        if intervals < 1:
            raise ConfigError(f"intervals must be at least 1, got {intervals}")
        self.intervals = int(intervals)
        self.ipopt_options = dict(ipopt_options or {})
        self.degree = 3

    def build(self, system: ControlSystem, problem: PointToPointProblem) -> DirectCollocation:
        return DirectCollocation(system, problem, method=self.method, intervals=self.intervals,
                                 degree=self.degree, ipopt_options=self.ipopt_options)

    def to_dict(self) -> dict:
        return {"method": self.method, "intervals": self.intervals, "degree": self.degree,
                "ipopt_options": self.ipopt_options}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.to_dict()})"


class Trapezoidal(Transcription):
    """Trapezoidal collocation (piecewise-linear controls)."""

    method = "trapezoidal"


class HermiteSimpson(Transcription):
    """Hermite-Simpson collocation (cubic states, midpoint controls)."""

    method = "hermite_simpson"


class Radau(Transcription):
    """Radau IIA orthogonal collocation of ``degree`` points per interval."""

    method = "radau"

    def __init__(self, intervals: int = 20, degree: int = 3, ipopt_options: dict | None = None):
        super().__init__(intervals, ipopt_options)
        if degree < 1:
            raise ConfigError(f"degree must be at least 1, got {degree}")
        self.degree = int(degree)


@dataclass
class StrategySimulation:
    """Integrator settings of the strategies: the learned-policy rollout of the simulation
    strategy and the fixed-control flow of the sensitivity strategy (whose error must stay far
    below its ``eps``)."""

    rollout_rtol: float = 1e-6
    rollout_atol: float = 1e-8
    flow_rtol: float = 1e-12
    flow_atol: float = 1e-13


def nearest(trajectories: dict, x_start: np.ndarray):
    """The stored successful trajectory whose start is nearest to ``x_start (n_x,)`` (or None)."""
    best, best_d = None, np.inf
    for traj in trajectories.values():
        if traj.success:
            d = float(np.linalg.norm(traj.x_start - x_start))
            if d < best_d:
                best, best_d = traj, d
    return best
