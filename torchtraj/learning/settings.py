"""The transcription settings of the learning loop, selectable with ``class_path``/``init_args``
(the strategies' integrator settings, :class:`StrategySimulation`, live with the integrators they set
in :mod:`torchtraj.learning.context`)."""

from __future__ import annotations

import numbers

from torchtraj.errors import ConfigError
from torchtraj.learning.context import StrategySimulation
from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.collocation import MAX_INTERVALS
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import ControlSystem

__all__ = ["HermiteSimpson", "Radau", "StrategySimulation", "Transcription", "Trapezoidal"]


class Transcription:
    """An OCP transcription for the loop, chosen in configs with ``class_path``/``init_args``:
    :class:`Trapezoidal`, :class:`HermiteSimpson` or :class:`Radau`, on ``intervals`` equal
    intervals, with IPOPT options overriding the solver's defaults."""

    method: str = ""

    def __init__(self, intervals: int = 50, ipopt_options: dict | None = None):
        if isinstance(intervals, bool) or not isinstance(intervals, numbers.Integral) \
                or not 1 <= intervals <= MAX_INTERVALS:
            raise ConfigError(f"intervals must be an integer in [1, {MAX_INTERVALS}], got {intervals!r}")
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
