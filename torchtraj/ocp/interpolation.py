"""Interpolation helpers of a collocation solution; each transcription
(:mod:`torchtraj.ocp.transcription`) combines them consistently with its own scheme:

- trapezoidal: controls piecewise linear, states piecewise quadratic with end slopes ``f_k``, ``f_k+1``;
- Hermite-Simpson: controls piecewise quadratic through node, midpoint, node; states cubic Hermite
  from the node values and slopes;
- Radau of degree ``d``: states the degree-``d`` polynomial through the interval's ``d + 1``
  points, controls the degree-``d - 1`` polynomial through its ``d`` collocation points.

Co-states are interpolated piecewise linearly on the grid (they have kinks at bound arcs).
"""

from __future__ import annotations

import numpy as np


def lagrange_eval(nodes: np.ndarray, values: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Evaluate the polynomial through ``values (m, n)`` at ``nodes (m,)`` at ``s (k,)``: ``(k, n)``.

    ``nodes`` may also be ``(k, m)`` and ``values`` ``(k, m, n)`` (one polynomial per query).
    """
    nodes, values, s = np.asarray(nodes, float), np.asarray(values, float), np.asarray(s, float)
    if nodes.ndim == 1:
        nodes = np.broadcast_to(nodes, (s.shape[0], nodes.shape[0]))
        values = np.broadcast_to(values, (s.shape[0], *values.shape))
    m = nodes.shape[1]
    basis = np.ones((s.shape[0], m))
    for i in range(m):
        for j in range(m):
            if i != j:
                basis[:, i] *= (s - nodes[:, j]) / (nodes[:, i] - nodes[:, j])
    return np.einsum("km,kmn->kn", basis, values)


def _locate(t: np.ndarray, t_grid: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Interval index ``k (q,)`` of each query and the grid index of its first point ``(q,)``."""
    nodes = t_grid[::stride]
    k = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, nodes.shape[0] - 2)
    return k, k * stride


def locate(t: np.ndarray, t_grid: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Interval index ``k (q,)`` of each query and the grid index of its first point ``(q,)``."""
    return _locate(t, t_grid, stride)


def polynomial_at(t_grid, values, t, i0: np.ndarray, first: int, count: int) -> np.ndarray:
    """The interval polynomials through ``count`` grid points from ``i0 + first`` at ``t (q,)``."""
    idx = i0[:, None] + first + np.arange(count)[None]
    return lagrange_eval(t_grid[idx], values[idx], t)


def end_point_data(stride: int, t_grid, x, xdot, t):
    """Per query: interval length ``h (q, 1)``, normalised time ``s (q, 1)`` and the end-point values
    and slopes ``x0, x1, f0, f1 (q, n)`` of its interval."""
    _, i0 = _locate(t, t_grid, stride)
    i1 = i0 + stride
    h = (t_grid[i1] - t_grid[i0])[:, None]
    s = ((t - t_grid[i0]) / (t_grid[i1] - t_grid[i0]))[:, None]
    return h, s, x[i0], x[i1], xdot[i0], xdot[i1]


def cubic_hermite(h, s, x0, x1, f0, f1) -> np.ndarray:
    """The cubic through ``x0``, ``x1`` with slopes ``f0``, ``f1`` at normalised time ``s``."""
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * x0 + h10 * h * f0 + h01 * x1 + h11 * h * f1


def costate_at(t_grid, costate, t) -> np.ndarray:
    """Co-states ``(q, n_x)`` at ``t (q,)``, piecewise linear on the grid."""
    return np.stack([np.interp(t, t_grid, costate[:, j]) for j in range(costate.shape[1])], -1)
