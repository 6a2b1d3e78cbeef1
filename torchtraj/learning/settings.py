"""The transcription settings of the learning loop, selectable with ``class_path``/``init_args``
(the strategies' integrator settings, :class:`StrategySimulation`, live with the integrators they set
in :mod:`torchtraj.learning.context`)."""

from __future__ import annotations

import numbers

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.learning.context import StrategySimulation
from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.collocation import MAX_INTERVALS
from torchtraj.ocp.ipopt import check_ipopt_options
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import ControlSystem

__all__ = ["HermiteSimpson", "Radau", "StrategySimulation", "Transcription", "Trapezoidal"]


class Transcription:
    """An OCP transcription for the loop, chosen in configs with ``class_path``/``init_args``:
    :class:`Trapezoidal`, :class:`HermiteSimpson` or :class:`Radau`, on ``intervals`` equal
    intervals, with IPOPT options overriding the solver's defaults."""

    method: str = ""

    def __init__(self, intervals: int = 50, ipopt_options: dict | None = None, velocity_margin: float = 0.0):
        """Args:
            intervals: equal collocation intervals.
            ipopt_options: IPOPT options overriding the solver's defaults (each checked by IPOPT here:
                a misspelt name or a value out of range is a ConfigError naming it).
            velocity_margin: the training solves' velocity bounds tightened by this fraction (0 to
                0.5; the system's declared velocities, every bound moved towards 0 by ``margin *
                |bound|``), so that a learned policy that overshoots the optimal trajectories a
                little still stays inside the evaluation's box; 0 (default): the problem's bounds.
        """
        if isinstance(intervals, bool) or not isinstance(intervals, numbers.Integral) \
                or not 1 <= intervals <= MAX_INTERVALS:
            raise ConfigError(f"intervals must be an integer in [1, {MAX_INTERVALS}], got {intervals!r}")
        if isinstance(velocity_margin, bool) or not isinstance(velocity_margin, numbers.Real) \
                or not 0.0 <= float(velocity_margin) <= 0.5:
            raise ConfigError(f"velocity_margin must be a number in [0, 0.5], got {velocity_margin!r}")
        self.intervals = int(intervals)
        self.ipopt_options = check_ipopt_options(ipopt_options)  # by IPOPT itself, before any run is written
        self.degree = 3
        self.velocity_margin = float(velocity_margin)

    def training_problem(self, system: ControlSystem, problem: PointToPointProblem) -> PointToPointProblem:
        """``problem`` with the velocity bounds tightened by :attr:`velocity_margin` (itself when 0)."""
        if self.velocity_margin == 0.0:
            return problem
        if system.velocity_indices is None:
            raise ConfigError(f"velocity_margin: {type(system).__name__} declares no velocity_indices")
        lower, upper = problem.state_box.lower.copy(), problem.state_box.upper.copy()
        idx = list(system.velocity_indices)
        lower[idx] -= self.velocity_margin * lower[idx]
        upper[idx] -= self.velocity_margin * upper[idx]
        return problem.replace(state_box=Box(lower, upper))

    def build(self, system: ControlSystem, problem: PointToPointProblem) -> DirectCollocation:
        return DirectCollocation(system, self.training_problem(system, problem), method=self.method,
                                 intervals=self.intervals, degree=self.degree, ipopt_options=self.ipopt_options)

    def to_dict(self) -> dict:
        out = {"method": self.method, "intervals": self.intervals, "degree": self.degree,
               "ipopt_options": self.ipopt_options}
        if self.velocity_margin:  # recorded only when used: earlier runs' records stay the same
            out["velocity_margin"] = self.velocity_margin
        return out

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

    def __init__(self, intervals: int = 20, degree: int = 3, ipopt_options: dict | None = None,
                 velocity_margin: float = 0.0):
        super().__init__(intervals, ipopt_options, velocity_margin)
        if degree < 1:
            raise ConfigError(f"degree must be at least 1, got {degree}")
        self.degree = int(degree)
