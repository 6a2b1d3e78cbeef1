"""One explicit Runge-Kutta step for a batch, each row with its own step size.

``rhs(t (B,), y (B, n_y), rows (B,)) -> ydot (B, n_y)`` where ``rows`` index the
current working set (the caller uses them to pick per-row modes).  A step takes
``t (B,)``, ``y (B, n_y)``, the derivative ``f0 (B, n_y)`` at ``(t, y)`` and
``h (B,)`` and returns a :class:`Step`: the new state, the derivative there
(first-same-as-last), an error estimate (``None`` for fixed-step methods) and a
dense-output interpolant over the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

# Dormand-Prince 5(4) (Dormand & Prince 1980), with Shampine's free 4th-order dense output.
DP_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0)
DP_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
)
DP_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
#: b - b_hat (5th minus embedded 4th order weights), 7 stages incl. the FSAL stage
DP_E = (-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40)
#: dense output: y(t + s h) = y + h * sum_i k_i * (P[i] . (s, s^2, s^3, s^4))
DP_P = (
    (1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
    (0.0, 0.0, 0.0, 0.0),
    (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
    (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
    (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632),
    (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
    (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423),
)
#: error-estimator order of DOPRI5, for the step-size exponent -1/(order+1)
DP_ERROR_ORDER = 4
# the non-zero coefficients as (stage, coefficient) pairs, in stage order (the sums below skip the zeros)
_DP_A_TERMS = tuple(tuple((j, a) for j, a in enumerate(row) if a != 0.0) for row in DP_A)
_DP_B_TERMS = tuple((j, b) for j, b in enumerate(DP_B) if b != 0.0)
_DP_E_TERMS = tuple((j, e) for j, e in enumerate(DP_E) if e != 0.0)
_DP_P_TENSORS: dict = {}  # DP_P as a (7, 4) tensor per (dtype, device), built once


@dataclass
class Step:
    """Result of one attempted step; ``error (B, n_y)`` is ``None`` for fixed-step methods."""

    y1: torch.Tensor
    f1: torch.Tensor
    error: torch.Tensor | None
    interpolate: object  # callable (s (m,), sel (m,)) -> y (m, n_y), s in [0, 1] along the step
    n_fev: int


def dopri5_step(rhs, t, y, f0, h, rows) -> Step:
    """One Dormand-Prince 5(4) step (6 new evaluations; ``f1`` is the 7th stage)."""
    hc = h.unsqueeze(-1)
    k = [f0]
    for i in range(1, 6):
        dy = sum(a * k[j] for j, a in _DP_A_TERMS[i])
        k.append(rhs(t + DP_C[i] * h, y + hc * dy, rows))
    y1 = y + hc * sum(b * k[j] for j, b in _DP_B_TERMS)
    t1 = t + h
    f1 = rhs(t1, y1, rows)
    k.append(f1)
    error = hc * sum(e * k[j] for j, e in _DP_E_TERMS)
    stages = torch.stack(k, 0)  # (7, B, n_y)
    key = (y.dtype, y.device)
    P = _DP_P_TENSORS.get(key)
    if P is None:
        P = _DP_P_TENSORS[key] = torch.tensor(DP_P, dtype=y.dtype, device=y.device)  # (7, 4)

    def interpolate(s: torch.Tensor, sel: torch.Tensor) -> torch.Tensor:
        powers = torch.stack([s, s * s, s ** 3, s ** 4], -1)  # (m, 4)
        weights = powers @ P.T  # (m, 7)
        incr = torch.einsum("mi,imn->mn", weights, stages[:, sel])
        return y[sel] + h[sel].unsqueeze(-1) * incr

    return Step(y1, f1, error, interpolate, 6)


def rk4_step(rhs, t, y, f0, h, rows) -> Step:
    """One classical RK4 step; dense output by cubic Hermite interpolation (4 new evaluations)."""
    hc = h.unsqueeze(-1)
    k2 = rhs(t + h / 2, y + hc / 2 * f0, rows)
    k3 = rhs(t + h / 2, y + hc / 2 * k2, rows)
    k4 = rhs(t + h, y + hc * k3, rows)
    y1 = y + hc / 6 * (f0 + 2 * k2 + 2 * k3 + k4)
    f1 = rhs(t + h, y1, rows)

    def interpolate(s: torch.Tensor, sel: torch.Tensor) -> torch.Tensor:
        s = s.unsqueeze(-1)
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        hs = h[sel].unsqueeze(-1)
        return h00 * y[sel] + h10 * hs * f0[sel] + h01 * y1[sel] + h11 * hs * f1[sel]

    return Step(y1, f1, None, interpolate, 4)
