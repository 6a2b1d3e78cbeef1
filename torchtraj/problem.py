"""The point-to-point optimal control problem as plain data.

    minimise  time_weight * t_f + (x(t_f) - x_goal)' Q_f (x(t_f) - x_goal)
              + integral_0^t_f (x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref) dt
    s.t.      xdot = f(x, u),  state_box, control_box,  x(0) = x_start,
              x(t_f) = x_goal on the components where ``goal_fixed`` is true,
              t_f = final_time (fixed) or t_f in final_time_bounds (free).

The Manutec r3's problem is ``time_weight = 1``, ``R = 1e-3 I`` and everything
else zero.  A problem serialises to and from a dict (and YAML) with
:meth:`to_dict` / :meth:`from_dict` / :meth:`from_yaml`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError, ShapeError

_ARRAY_FIELDS = ("x_start", "x_goal", "u_goal", "Q", "R", "Q_f", "x_ref", "u_ref")
#: eigenvalues of a weight above ``-PSD_RTOL * max(1, max |entry|)`` count as non-negative (round-off)
PSD_RTOL = 1e-12


def _vector(value, n: int, name: str) -> np.ndarray:
    array = np.asarray([np.nan if v is None else v for v in np.ravel(value)], dtype=np.float64)
    if array.shape != (n,):
        raise ShapeError(f"{name}: expected {n} entries, got {array.shape[0]}")
    return array


def weight_matrix(value, n: int, name: str) -> np.ndarray:
    """A weight given as a scalar, a diagonal ``(n,)`` or a full ``(n, n)`` matrix, as ``(n, n)``."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        array = array * np.eye(n)
    elif array.ndim == 1:
        array = np.diag(array)
    if array.shape != (n, n):
        raise ShapeError(f"{name}: expected a scalar, ({n},) or ({n}, {n}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{name}: weights must be finite")
    lowest = float(np.linalg.eigvalsh(0.5 * (array + array.T)).min()) if n else 0.0
    if lowest < -PSD_RTOL * max(1.0, float(np.abs(array).max())):
        raise ConfigError(f"{name}: weights must be positive semi-definite (non-negative on the diagonal; a "
                          f"matrix's symmetric part without negative eigenvalues), got smallest eigenvalue {lowest:g}")
    return array


def _positive_finite(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}") from None
    if isinstance(value, bool) or not (np.isfinite(number) and number > 0):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
    return number


@dataclass(frozen=True, eq=False)
class PointToPointProblem:
    """Data of one optimal control problem; see the module docstring for the cost.

    ``x_goal`` holds NaN on free final components.  ``u_goal`` is the control
    that holds the system at ``x_goal`` (used for initial guesses and LQR).
    """

    x_start: np.ndarray
    x_goal: np.ndarray
    state_box: Box
    control_box: Box
    u_goal: np.ndarray | None = None
    final_time: float | None = None
    final_time_bounds: tuple[float, float] = (0.05, 10.0)
    time_weight: float = 0.0
    Q: np.ndarray | float = 0.0
    R: np.ndarray | float = 0.0
    Q_f: np.ndarray | float = 0.0
    x_ref: np.ndarray | None = None
    u_ref: np.ndarray | None = None
    name: str = field(default="point_to_point")

    def __post_init__(self):
        n_x, n_u = self.state_box.dim, self.control_box.dim
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("x_start", _vector(self.x_start, n_x, "x_start"))
        set_("x_goal", _vector(self.x_goal, n_x, "x_goal"))
        set_("u_goal", np.zeros(n_u) if self.u_goal is None else _vector(self.u_goal, n_u, "u_goal"))
        set_("Q", weight_matrix(self.Q, n_x, "Q"))
        set_("R", weight_matrix(self.R, n_u, "R"))
        set_("Q_f", weight_matrix(self.Q_f, n_x, "Q_f"))
        x_ref = np.nan_to_num(self.x_goal) if self.x_ref is None else self.x_ref
        set_("x_ref", _vector(x_ref, n_x, "x_ref"))
        set_("u_ref", np.zeros(n_u) if self.u_ref is None else _vector(self.u_ref, n_u, "u_ref"))
        bounds = np.ravel(np.asarray(self.final_time_bounds, dtype=object))
        if bounds.shape != (2,):
            raise ConfigError(f"final_time_bounds must be two numbers [lower, upper], got {self.final_time_bounds!r}")
        lo = _positive_finite(bounds[0], "final_time_bounds[0] (lower)")
        hi = _positive_finite(bounds[1], "final_time_bounds[1] (upper)")
        if not lo <= hi:
            raise ConfigError(f"final_time_bounds must be ordered (0 < lower <= upper), got {[lo, hi]}")
        set_("final_time_bounds", (lo, hi))
        if self.final_time is not None:
            set_("final_time", _positive_finite(self.final_time, "final_time"))
        time_weight = self.time_weight
        if isinstance(time_weight, bool) or not isinstance(time_weight, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(time_weight) and time_weight >= 0):
            raise ConfigError(f"time_weight must be a finite number >= 0 (a negative weight rewards long "
                              f"motions), got {time_weight!r}")

    # --- sizes and derived data -------------------------------------------------
    @property
    def n_x(self) -> int:
        return self.state_box.dim

    @property
    def n_u(self) -> int:
        return self.control_box.dim

    @property
    def goal_fixed(self) -> np.ndarray:
        """Boolean ``(n_x,)``: which final components are constrained."""
        return ~np.isnan(self.x_goal)

    @property
    def free_final_time(self) -> bool:
        return self.final_time is None

    def replace(self, **changes) -> PointToPointProblem:
        """A copy with some fields changed (e.g. ``x_start``)."""
        return dataclasses.replace(self, **changes)

    # --- cost terms, batched torch -------------------------------------------------
    def running_cost(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Lagrange integrand for ``x (..., n_x)``, ``u (..., n_u)``; returns ``(...)``."""
        kw = {"dtype": x.dtype, "device": x.device}
        dx = x - torch.as_tensor(self.x_ref, **kw)
        du = u - torch.as_tensor(self.u_ref, **kw)
        Q, R = torch.as_tensor(self.Q, **kw), torch.as_tensor(self.R, **kw)
        return torch.einsum("...i,ij,...j->...", dx, Q, dx) + torch.einsum("...i,ij,...j->...", du, R, du)

    def terminal_cost(self, t_f, x_f: torch.Tensor) -> torch.Tensor:
        """Mayer term for final time ``t_f`` and final state ``x_f (..., n_x)``; returns ``(...)``."""
        kw = {"dtype": x_f.dtype, "device": x_f.device}
        dx = x_f - torch.as_tensor(np.nan_to_num(self.x_goal), **kw)
        Q_f = torch.as_tensor(self.Q_f, **kw)
        return self.time_weight * torch.as_tensor(t_f, **kw) + torch.einsum("...i,ij,...j->...", dx, Q_f, dx)

    # --- serialisation --------------------------------------------------------------
    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Box):
                value = value.to_dict()
            elif isinstance(value, np.ndarray) and value.ndim == 1:
                value = [None if np.isnan(v) else float(v) for v in value]
            elif isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict, base: PointToPointProblem | None = None) -> PointToPointProblem:
        """Build from a dict; with ``base``, the dict only overrides the fields it names."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown problem key(s) {unknown}; allowed: {sorted(names)}")
        merged = base.to_dict() if base is not None else {}
        merged.update(data)
        for key in ("state_box", "control_box"):
            box = merged.get(key)
            if isinstance(box, dict):
                if set(box) - {"lower", "upper"}:
                    raise ConfigError(f"{key}: unknown key(s) {sorted(set(box) - {'lower', 'upper'})}")
                merged[key] = Box(box["lower"], box["upper"])
        for key in ("state_box", "control_box"):  # report a box of the wrong size as the box's error
            if base is not None and isinstance(merged.get(key), Box) and merged[key].dim != getattr(base, key).dim:
                raise ShapeError(f"problem.{key} has {merged[key].dim} dimension(s) but the system's has "
                                 f"{getattr(base, key).dim}")
        missing = [k for k in ("x_start", "x_goal", "state_box", "control_box") if k not in merged]
        if missing:
            raise ConfigError(f"problem is missing required key(s) {missing}")
        if "final_time_bounds" in merged:
            merged["final_time_bounds"] = tuple(merged["final_time_bounds"])
        return cls(**merged)

    @classmethod
    def from_yaml(cls, path: str | Path, base: PointToPointProblem | None = None) -> PointToPointProblem:
        from torchtraj.strict_yaml import read_yaml

        data = read_yaml(path, "problem file") or {}
        return cls.from_dict(data, base=base)
