"""Feasibility correction of candidate start states (paper eq. 9)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchtraj.box import Box


@dataclass(frozen=True)
class Correction:
    """Result of :func:`make_feasible`: the state and how it was obtained
    (``"none"``: already inside, ``"pulled"``: moved towards ``x_ref`` by ``nu``, ``"clipped"``)."""

    x: np.ndarray
    how: str
    nu: float = 0.0


def make_feasible(x_start, x_ref, box: Box, nu_max: float = 0.7) -> Correction:
    """Smallest ``nu in [0, nu_max]`` with ``x_start + nu (x_ref - x_start)`` inside ``box``.

    ``x_start``, ``x_ref`` of shape ``(n,)``.  If no such ``nu`` exists (or ``x_ref``
    itself is outside), fall back to clipping ``x_start`` to the box.
    """
    x_start = np.asarray(x_start, dtype=np.float64)
    x_ref = np.asarray(x_ref, dtype=np.float64)
    if box.contains(x_start):
        return Correction(x_start.copy(), "none", 0.0)
    if box.contains(x_ref):
        step = x_ref - x_start
        # per component, the smallest nu that satisfies that component's bound
        with np.errstate(divide="ignore", invalid="ignore"):
            need_hi = np.where(x_start > box.upper, (x_start - box.upper) / -step, 0.0)
            need_lo = np.where(x_start < box.lower, (box.lower - x_start) / step, 0.0)
        nu = float(np.max(np.concatenate([need_hi, need_lo])))
        if np.isfinite(nu) and 0.0 <= nu <= nu_max:
            x = box.clip(x_start + nu * step)  # clip only removes round-off at the touched bound
            return Correction(x, "pulled", nu)
    return Correction(box.clip(x_start), "clipped", 0.0)
