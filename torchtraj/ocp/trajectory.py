"""The :class:`Trajectory` value object: one optimal (or failed) solve and how it was made.

Owned by the OCP module; the simulation, evaluation and learning loop read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.ocp import interpolation
from torchtraj.ocp.transcription import scheme_for


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One solve of a point-to-point problem.

    Arrays (float64 numpy), ``T`` grid points from 0 to ``final_time``:
    ``t (T,)``, ``x (T, n_x)``, ``u (T, n_u)``, ``costate (T, n_x)`` (approximates
    ``dV/dx`` along the trajectory).  ``x_start (n_x,)`` is the requested start.
    A failed solve has ``success=False`` and ``status`` says why; its arrays may be
    empty or hold the solver's last iterate.

    Added by the collocation solver: ``xdot (T, n_x)`` (dynamics on the grid, used by
    the interpolants), ``degree`` (Radau degree), ``lagrange_cost`` (the integral
    term of ``cost``) and ``solver_state`` (NLP primal ``w`` and multipliers
    ``lam_x``, ``lam_g`` for warm starts).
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
    xdot: np.ndarray | None = None
    degree: int = 3
    lagrange_cost: float = float("nan")
    solver_state: dict | None = None

    @classmethod
    def failed(cls, x_start, n_u: int, status: str, method: str = "hermite_simpson",
               settings: dict | None = None, degree: int = 3) -> Trajectory:
        """A failure without an iterate: empty arrays, NaN cost and final time, ``status`` the reason."""
        x_start = np.asarray(x_start, dtype=np.float64)
        n_x = x_start.shape[-1]
        return cls(t=np.zeros(0), x=np.zeros((0, n_x)), u=np.zeros((0, n_u)), costate=np.zeros((0, n_x)),
                   x_start=x_start, final_time=float("nan"), cost=float("nan"), success=False,
                   status=status, method=method, settings=dict(settings or {}), degree=degree)

    @property
    def n_x(self) -> int:
        return int(self.x_start.shape[-1])

    @property
    def n_u(self) -> int:
        return int(self.u.shape[-1])

    @property
    def scheme(self):
        """The transcription :class:`~torchtraj.ocp.transcription.Scheme` of ``method`` (its interpolation)."""
        return scheme_for(self.method, self.degree)

    @property
    def points_per_interval(self) -> int:
        """Grid points per collocation interval: 1, 2 or ``degree`` (trapezoidal, HS, Radau)."""
        return self.scheme.points_per_interval

    def _times(self, t) -> tuple[np.ndarray, bool]:
        if self.t.shape[0] < 2:
            raise ShapeError(f"trajectory holds no grid to interpolate (status: {self.status})")
        t = np.asarray(t, dtype=np.float64)
        if t.ndim > 1:
            raise ShapeError(f"t: expected a scalar or shape (k,), got {t.shape}")
        return np.clip(np.atleast_1d(t), self.t[0], self.t[-1]), t.ndim == 0

    def state_at(self, t) -> np.ndarray:
        """State at ``t`` (scalar -> ``(n_x,)``, ``(k,)`` -> ``(k, n_x)``), clipped to ``[0, t_f]``."""
        tq, scalar = self._times(t)
        scheme = self.scheme
        if self.xdot is None and scheme.needs_slopes:
            out = np.stack([np.interp(tq, self.t, self.x[:, j]) for j in range(self.x.shape[1])], -1)
        else:
            out = scheme.state_at(self.t, self.x, self.xdot, tq)
        return out[0] if scalar else out

    def control_at(self, t) -> np.ndarray:
        """Control at ``t`` (scalar -> ``(n_u,)``, ``(k,)`` -> ``(k, n_u)``)."""
        tq, scalar = self._times(t)
        out = self.scheme.control_at(self.t, self.u, tq)
        return out[0] if scalar else out

    def costate_at(self, t) -> np.ndarray:
        """Co-state at ``t`` (scalar -> ``(n_x,)``, ``(k,)`` -> ``(k, n_x)``), piecewise linear."""
        tq, scalar = self._times(t)
        out = interpolation.costate_at(self.t, self.costate, tq)
        return out[0] if scalar else out

    def sample(self, n: int = 40, spacing: str = "uniform") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``n`` points, end points included: ``t (n,), x (n, n_x), u (n, n_u)``.

        ``spacing="uniform"``: evenly spaced in time (``docs/method.md``).  ``"control"``: half the
        density uniform in time, half proportional to how fast the control changes (``|du/dt|``
        summed over outputs, each scaled by its range along the trajectory), so that bang-bang
        switches and the ends of constrained arcs get more points.
        """
        if int(n) < 2:
            raise ShapeError(f"sample needs n >= 2 points, got {n}")
        if spacing == "uniform":
            t = np.linspace(0.0, self.final_time, int(n))
        elif spacing == "control":
            t = self._control_spaced_times(int(n))
        else:
            raise ConfigError(f"spacing must be 'uniform' or 'control', got {spacing!r}")
        return t, self.state_at(t), self.control_at(t)

    def _control_spaced_times(self, n: int, fine: int = 2000) -> np.ndarray:
        grid = np.linspace(0.0, self.final_time, fine)
        u = self.control_at(grid)
        span = np.ptp(u, axis=0)
        # an output constant up to the interpolant's round-off has no rate (its noise is not a switch)
        varies = span > 1e-9 * np.maximum(1.0, np.abs(u).max(axis=0))
        rate = np.abs(np.diff(u, axis=0)) * np.where(varies, 1.0 / np.where(varies, span, 1.0), 0.0)
        weight = rate.sum(axis=1)
        uniform = np.full(fine - 1, 1.0 / (fine - 1))
        density = uniform if weight.sum() <= 0 else 0.5 * uniform + 0.5 * weight / weight.sum()
        cdf = np.concatenate([[0.0], np.cumsum(density)])
        cdf /= cdf[-1]
        return np.interp(np.linspace(0.0, 1.0, n), cdf, grid)
