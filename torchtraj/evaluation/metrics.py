"""The paper's evaluation criteria (eqs. 12-15, Fig. 3) as pure functions on numpy arrays.

Per simulated trajectory sampled at times ``t (T,)`` with states ``x (T, n_x)``:

- eq. 12, :func:`end_time`: ``t'_sim = argmin_t ||x_sim(t) - x_goal||`` (first minimiser);
- eq. 13, :func:`final_distance`: ``d = ||x_sim(t'_sim) - x_goal||``;
- eq. 14, :func:`end_time_ratio`: ``t'_sim / t_f,ref``;
- eq. 15, :func:`nmse`: ``n^-1 sigma({||x_sim,i||})^-1 sum_i ||x_sim,i - x_ref,i||^2`` on a common grid;
- Fig. 3, :func:`cost_ratio`: simulated over optimal Lagrange cost;
- :func:`success` (``d < c_succ``), :func:`reached` (``d < reach_tol``), :func:`time_to_reach`.

:func:`summarize` aggregates a per-trajectory table per distance group.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.integrate import trapezoid

from torchtraj.errors import NonFiniteError, ShapeError
from torchtraj.evaluation.metric_table import view

__all__ = [
    "C_SUCC", "REACH_TOL", "closest_approach", "cost_ratio", "end_time", "end_time_ratio",
    "final_distance", "goal_distance", "nmse", "reached", "success", "summarize", "time_to_reach",
    "trapezoid_cost",
]

#: success threshold of the paper (the hand-over distance c_in)
C_SUCC = 0.15
#: "reached the goal" threshold of the paper
REACH_TOL = 1e-3


def _samples(t, x, name: str = "x") -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != t.shape[0]:
        raise ShapeError(f"{name}: expected shape ({t.shape[0]}, n_x) to match t, got {x.shape}")
    if t.shape[0] == 0:
        raise ShapeError(f"{name}: needs at least one sample")
    return t, x


def goal_distance(x, x_goal) -> np.ndarray:
    """``||x - x_goal||`` for ``x (..., n_x)``; returns ``(...)``."""
    x = np.asarray(x, dtype=np.float64)
    g = np.asarray(x_goal, dtype=np.float64).reshape(-1)
    if x.shape[-1] != g.shape[0]:
        raise ShapeError(f"x has {x.shape[-1]} components but x_goal {g.shape[0]}")
    return np.linalg.norm(x - g, axis=-1)


def closest_approach(t, x, x_goal) -> tuple[float, float, int]:
    """``(t'_sim, d, index)`` of the closest sampled state to the goal (eqs. 12-13).

    NaN samples (after a simulation's event) are ignored; all NaN gives ``(nan, nan, -1)``.
    """
    t, x = _samples(t, x)
    d = goal_distance(x, x_goal)
    valid = np.isfinite(d) & np.isfinite(t)
    if not valid.any():
        return math.nan, math.nan, -1
    i = int(np.argmin(np.where(valid, d, np.inf)))
    return float(t[i]), float(d[i]), i


def end_time(t, x, x_goal) -> float:
    """Eq. 12: ``t'_sim``, the (first) time of the closest approach to the goal."""
    return closest_approach(t, x, x_goal)[0]


def final_distance(t, x, x_goal) -> float:
    """Eq. 13: the distance ``d`` to the goal at ``t'_sim``."""
    return closest_approach(t, x, x_goal)[1]


def end_time_ratio(t_end: float, t_f_ref: float) -> float:
    """Eq. 14: ``t'_sim / t_f,ref``."""
    if not t_f_ref > 0:
        raise ValueError(f"t_f_ref must be positive, got {t_f_ref}")
    return float(t_end) / float(t_f_ref)


def nmse(x_sim, x_ref, ddof: int = 1) -> float:
    """Eq. 15 on a common grid: ``x_sim``, ``x_ref`` of shape ``(n, n_x)``.

    ``sigma`` is the standard deviation of the norms ``||x_sim,i||`` with ``ddof``
    (1, as Matlab's ``std``, by default).  NaN if ``sigma`` is 0.
    """
    x_sim = np.asarray(x_sim, dtype=np.float64)
    x_ref = np.asarray(x_ref, dtype=np.float64)
    if x_sim.ndim != 2 or x_sim.shape != x_ref.shape:
        raise ShapeError(f"x_sim {x_sim.shape} and x_ref {x_ref.shape} must both be (n, n_x)")
    if not (np.all(np.isfinite(x_sim)) and np.all(np.isfinite(x_ref))):
        raise NonFiniteError("nmse: x_sim and x_ref must be finite on the common grid")
    n = x_sim.shape[0]
    if n <= ddof:
        raise ShapeError(f"nmse needs more than {ddof} grid points, got {n}")
    sigma = float(np.std(np.linalg.norm(x_sim, axis=-1), ddof=ddof))
    if sigma == 0.0:
        return math.nan
    return float(np.sum((x_sim - x_ref) ** 2) / (n * sigma))


def trapezoid_cost(t, integrand) -> float:
    """``int integrand dt`` by the trapezoidal rule on samples ``t (T,)``, ``integrand (T,)``."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    f = np.asarray(integrand, dtype=np.float64).reshape(-1)
    if t.shape != f.shape:
        raise ShapeError(f"t {t.shape} and integrand {f.shape} differ in shape")
    return float(trapezoid(f, t))


def cost_ratio(cost_sim: float, cost_ref: float) -> float:
    """Fig. 3: simulated over optimal Lagrange cost (NaN if the optimal cost is not positive)."""
    return float(cost_sim) / float(cost_ref) if cost_ref > 0 else math.nan


def success(d, c_succ: float = C_SUCC):
    """``d < c_succ`` (array or scalar); NaN distances are failures."""
    return np.asarray(d, dtype=np.float64) < c_succ


def reached(d, tol: float = REACH_TOL):
    """``d < tol``: the run reached the goal."""
    return np.asarray(d, dtype=np.float64) < tol


def time_to_reach(t, x, x_goal, tol: float = REACH_TOL) -> float:
    """First time the distance to the goal drops to ``tol``, linearly interpolated; NaN if never."""
    t, x = _samples(t, x)
    d = goal_distance(x, x_goal)
    hit = np.nonzero(d <= tol)[0]
    if hit.size == 0:
        return math.nan
    i = int(hit[0])
    if i == 0 or not np.isfinite(d[i - 1]):
        return float(t[i])
    s = (d[i - 1] - tol) / (d[i - 1] - d[i])
    return float(t[i - 1] + s * (t[i] - t[i - 1]))


def summarize(table, group_column: str = "group", columns: Sequence[str] | None = None) -> dict:
    """Per-group and overall summary of a per-trajectory table (a pandas DataFrame): the metrics of
    :data:`~torchtraj.evaluation.metric_table.VIEWS` ``["summary"]``.

    The table needs boolean ``success`` and ``reached`` columns; every distribution (``stats``) of the
    view whose column is present (and in ``columns``, if given) is summarised by its finite values (mean,
    median, quartiles, extremes), the events if there is an ``event`` column; a rate without starts is
    ``None``.  Returns a JSON-ready dict ``{"overall": ..., "groups": {g: ...}}``.
    """
    shown = [m for m in view("summary") if m.summary != "stats" or columns is None or m.column in columns]

    def block(frame) -> dict:
        out = {}
        for m in shown:
            if m.summary in ("stats", "counts") and m.column not in frame:
                continue
            value = m.value(frame)
            out[m.name] = None if isinstance(value, float) and math.isnan(value) else value
        return out

    groups = {}
    if group_column in table:
        for key, frame in table.groupby(group_column, sort=True):
            groups[str(key)] = block(frame)
    return {"overall": block(table), "groups": groups}


def box_exit(x, lower, upper, names: Sequence[str] | None = None) -> tuple[str, float]:
    """Which component of ``x (n,)`` lies furthest outside the box ``[lower, upper]``, and by how much.

    Returns ``(name, excess)``: the component (``names[j]`` or ``"x<j>"``) with the largest
    ``|x_j - centre_j| / half-width_j`` and that ratio (1 on the bound, ``1 + w`` on the bound
    widened by ``w`` times the half-width, as the simulator's ``box_widening``; a component with
    a zero half-width counts 0 on its value and infinity off it, a non-finite one infinity).  A state
    inside the box gives the component nearest its bound.
    """
    x, lo, hi = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, lower, upper))
    if not x.shape == lo.shape == hi.shape:
        raise ShapeError(f"box_exit: x {x.shape}, lower {lo.shape}, upper {hi.shape} must agree")
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    off = np.abs(x - centre)
    # a component without width (lower = upper) is outside as soon as it is off its value
    ratio = np.where(half > 0, off / np.where(half > 0, half, 1.0), np.where(off > 0, np.inf, 0.0))
    if not np.isfinite(ratio).all():
        ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    j = int(np.argmax(ratio))
    name = str(names[j]) if names is not None and len(names) == x.size else f"x{j}"
    return name, float(ratio[j])
