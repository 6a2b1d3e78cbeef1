"""Batched closed-loop simulation in torch with per-trajectory step sizes and events.

:func:`simulate` integrates ``xdot = f(x, policy(t, x))`` for a batch ``x0 (B, n_x)``
together with the policy's auxiliary states (and, optionally, the running cost),
each trajectory with its own adaptive Dormand-Prince step (error control per
row, as scipy's RK45) or a fixed RK4 step.  Per trajectory it stops at the first
of these events, located in time on the dense output by bisection:

- ``"left_box"``: the state left the (widened) state box, a failure;
- ``"reached_goal"``: ``||x - goal|| <= reach_tol`` (only when ``goal`` is given and ``stop_at_goal``);
- the policy's failure event (``"left_pi_region"`` for :class:`SwitchedPolicy`);
- ``"horizon"``: ``t_final`` reached;
- ``"step_size_underflow"``, ``"non_finite"``, ``"max_steps"``: numerical failures.

Discrete policy transitions (the hand-over to the PI controller) are located
the same way and applied between accepted steps.  States are reported on a
requested grid by the integrator's dense output; grid points after a row's
event hold NaN.

An event is noticed when its guard is non-negative at the end of an accepted
step; a guard that becomes positive and negative again within one step (passing
through a ball in one step) goes unnoticed.  Steps at the default tolerances are
short on the Manutec r3; pass ``max_step`` where the solution is so smooth that
steps grow large (e.g. polynomial solutions of the double integrator).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch
from tqdm.auto import tqdm

from torchtraj.box import Box
from torchtraj.errors import ConfigError, ShapeError
from torchtraj.simulation.policies import Policy
from torchtraj.simulation.steppers import DP_ERROR_ORDER, dopri5_step, rk4_step
from torchtraj.systems.base import ControlSystem
from torchtraj.validation import as_tensor, check_finite

__all__ = ["EVENTS", "SimulationResult", "simulate"]

RUNNING, HORIZON, LEFT_BOX, REACHED, POLICY_FAIL, UNDERFLOW, NON_FINITE, MAX_STEPS = range(8)
#: event codes -> names (``POLICY_FAIL`` is renamed to the policy's ``failure_event``)
EVENTS = ("running", "horizon", "left_box", "reached_goal", "policy_failure",
          "step_size_underflow", "non_finite", "max_steps")
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_BISECTIONS = 52


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Closed-loop rollouts of a batch (tensors in the dtype/device of ``x0``).

    On the grid: ``t (B, K)``, ``x (B, K, n_x)``, ``u (B, K, n_u)``, ``aux (B, K, n_aux)``,
    ``mode (B, K)`` (int64, -1 after the event), ``cost (B, K)`` (cumulative running
    cost, NaN if none was given); NaN after each row's event time.
    Per row: ``event`` (list of names), ``event_time (B,)``, ``x_final (B, n_x)``,
    ``u_final (B, n_u)``, ``aux_final``, ``mode_final``, ``cost_final (B,)``,
    ``switch_time (B,)`` (first policy transition, NaN if none), ``closest_distance
    (B,)`` / ``closest_time (B,)`` (minimum of ``||x - goal||`` over accepted step
    ends, NaN without a goal), ``n_steps``, ``n_rejected``, ``n_fev`` (B,) int64.
    ``n_calls``: number of batched right-hand-side evaluations.
    """

    t: torch.Tensor
    x: torch.Tensor
    u: torch.Tensor
    aux: torch.Tensor
    mode: torch.Tensor
    cost: torch.Tensor
    event: list[str]
    event_time: torch.Tensor
    x_final: torch.Tensor
    u_final: torch.Tensor
    aux_final: torch.Tensor
    mode_final: torch.Tensor
    cost_final: torch.Tensor
    switch_time: torch.Tensor
    closest_distance: torch.Tensor
    closest_time: torch.Tensor
    n_steps: torch.Tensor
    n_rejected: torch.Tensor
    n_fev: torch.Tensor
    n_calls: int
    method: str

    @property
    def batch_size(self) -> int:
        return self.x.shape[0]

    def events_equal(self, name: str) -> torch.Tensor:
        """Boolean ``(B,)``: which rows ended with event ``name``."""
        return torch.tensor([e == name for e in self.event], device=self.x.device)


def _grid(t_eval, t_final: torch.Tensor, kw: dict) -> torch.Tensor:
    B = t_final.shape[0]
    if t_eval is None:
        return torch.stack([torch.zeros_like(t_final), t_final], -1)
    grid = as_tensor(t_eval, "t_eval", **kw)
    if grid.ndim == 1:
        grid = grid.expand(B, -1)
    if grid.ndim != 2 or grid.shape[0] != B:
        raise ShapeError(f"t_eval: expected shape (K,) or ({B}, K), got {tuple(grid.shape)}")
    check_finite(grid, "t_eval")
    if grid.shape[1] and (bool((grid[:, 1:] < grid[:, :-1]).any()) or bool((grid[:, 0] < 0).any())):
        raise ConfigError("t_eval must be non-negative and sorted (non-decreasing) along each row")
    return grid.clone()


def _along_step(step, t0: torch.Tensor, h: torch.Tensor, s_cap: torch.Tensor, sel: torch.Tensor | None):
    """``state_at(tk, pos)`` on the dense output of ``step`` for rows ``sel`` (``None``: all of the step's;
    starts ``t0``, sizes ``h``)."""
    def state_at(tk, pos):
        s = torch.minimum(((tk - t0[pos]) / h[pos]).clamp(0.0, 1.0), s_cap[pos])
        return step.interpolate(s, pos if sel is None else sel[pos])
    return state_at


# ---------------------------------------------------------------------------------------------------------------
# the parts of a simulation: the closed loop (right-hand side, guards), the recorder (full-batch outputs), the
# working set (rows still running), step-size control, event location, mode transitions
# ---------------------------------------------------------------------------------------------------------------
def _all_finite(tensor: torch.Tensor) -> bool:
    """Whether every entry is finite, at the cost of one sum: a NaN or infinity makes the sum non-finite,
    so a finite sum proves it; a non-finite one (or an overflowing sum of finite values) is decided exactly."""
    return math.isfinite(float(tensor.sum())) or bool(torch.isfinite(tensor).all())


def _unchecked_dynamics(system) -> Callable | None:
    """The formulation :meth:`~torchtraj.systems.ControlSystem.dynamics` evaluates after its input checks
    (``_torch_dynamics``), for a system that keeps that :meth:`dynamics`; ``None`` for any other (a system
    overriding :meth:`dynamics` is always called through it)."""
    if isinstance(system, ControlSystem) and type(system).dynamics is ControlSystem.dynamics:
        return system._torch_dynamics
    return None


@dataclass(eq=False)
class _ClosedLoop:
    """The augmented state ``y = (x, aux[, cost])``, its right-hand side under a mode, and the event guards."""

    system: object
    policy: Policy
    n_x: int
    n_aux: int
    running_cost: Callable | None
    lo: torch.Tensor | None  # widened state box, or None (no box check)
    hi: torch.Tensor | None
    goal: torch.Tensor | None
    reach_tol: float
    stop_at_goal: bool
    kw: dict
    calls: int = 0  # batched right-hand-side evaluations

    def __post_init__(self):
        self.n_u = self.system.n_u
        self.n_y = self.n_x + self.n_aux + int(self.running_cost is not None)
        self.unchecked = _unchecked_dynamics(self.system)

    def split(self, yy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = yy if self.n_y == self.n_x else yy[:, :self.n_x]
        return x, yy[:, self.n_x:self.n_x + self.n_aux]

    def control(self, tt, yy, mm) -> torch.Tensor:
        x, aux = self.split(yy)
        return self.policy.control(tt, x, aux, mm)

    def dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``system.dynamics(x, u)`` for finite states ``x (m, n_x)``: where the controls are a finite ``(m, n_u)``
        tensor in ``x``'s dtype and device, its checks pass by construction and the unchecked formulation is
        evaluated directly (the same operations); non-finite controls raise the same :class:`NonFiniteError`."""
        f = self.unchecked
        if f is None or type(u) is not torch.Tensor or u.shape != (x.shape[0], self.n_u) or u.dtype != x.dtype \
                or u.device != x.device:
            return self.system.dynamics(x, u)
        if not _all_finite(u):
            check_finite(u, "u")
        return f(x, u)

    def finite_rhs(self, tt, yy, m_rows) -> torch.Tensor:
        x, aux = self.split(yy)
        u = self.policy.control(tt, x, aux, m_rows)
        parts = [self.dynamics(x, u)]  # torch.cat copies it: the derivative is the simulator's own tensor
        if self.n_aux:
            parts.append(self.policy.aux_derivative(tt, x, aux, m_rows))
        if self.running_cost is not None:
            parts.append(self.running_cost(x, u).reshape(-1, 1))
        return torch.cat(parts, -1)

    def rhs(self, mm: torch.Tensor) -> Callable:
        """``rhs(t (m,), y (m, n_y), rows) -> ydot (m, n_y)`` with the modes ``mm (m,)`` in force."""
        def rhs(tt, yy, _rows):
            self.calls += 1
            if _all_finite(yy):
                return self.finite_rhs(tt, yy, mm)
            # an overflowed stage state: NaN derivatives for those rows (the dynamics would refuse
            # them), so that the step is rejected and the row ends as step_size_underflow / non_finite
            ok = torch.isfinite(yy).all(-1)
            out = torch.full_like(yy, math.nan)
            if bool(ok.any()):
                out[ok] = self.finite_rhs(tt[ok], yy[ok], mm[ok])
            return out
        return rhs

    def guards(self, tt, yy, mm) -> torch.Tensor:
        """``(m, 3)``: box excess, goal guard, policy guard; an event fires where one is >= 0."""
        x, aux = self.split(yy)
        pg = self.policy.guard(tt, x, aux, mm)
        with_goal = self.goal is not None and self.stop_at_goal
        off = None if self.lo is not None and with_goal and pg is not None else \
            torch.full((x.shape[0],), -math.inf, **self.kw)  # a guard that never fires
        box = off if self.lo is None else torch.maximum(self.lo - x, x - self.hi).amax(-1)
        box = torch.where(torch.isfinite(x).all(-1), box, math.inf)
        goal = self.reach_tol - (x - self.goal).norm(dim=-1) if with_goal else off
        pg = off if pg is None else torch.as_tensor(pg, **self.kw).expand(x.shape[0])
        return torch.stack([box, goal, pg], -1)


@dataclass(eq=False)
class _WorkingSet:
    """The rows still running (positions index these): full-batch row numbers and integrator state.

    ``rows (m,)``, ``mode (m,)``, ``y (m, n_y)``, ``t (m,)``, the derivative ``f (m, n_y)`` at
    ``(t, y)``, the next step size ``h (m,)``, whether the last attempt was rejected, the end times
    ``t_end (m,)`` and the counters of accepted steps, rejected steps and evaluations (``(m,)`` int64,
    written to the recorder when a row finishes).
    """

    rows: torch.Tensor
    mode: torch.Tensor
    y: torch.Tensor
    t: torch.Tensor
    f: torch.Tensor
    h: torch.Tensor
    rejected_last: torch.Tensor
    t_end: torch.Tensor
    n_steps: torch.Tensor
    n_rej: torch.Tensor
    n_fev: torch.Tensor

    def keep(self, mask: torch.Tensor) -> None:
        self.rows, self.mode, self.y, self.t = self.rows[mask], self.mode[mask], self.y[mask], self.t[mask]
        self.f, self.h, self.rejected_last = self.f[mask], self.h[mask], self.rejected_last[mask]
        self.t_end, self.n_steps, self.n_rej, self.n_fev = \
            self.t_end[mask], self.n_steps[mask], self.n_rej[mask], self.n_fev[mask]


class _Recorder:
    """Full-batch outputs: states on the grid by dense output, per-row finals, counters."""

    def __init__(self, loop: _ClosedLoop, grid: torch.Tensor, n_u: int, n_y: int, with_cost: bool) -> None:
        kw, device = loop.kw, grid.device
        B, K = grid.shape
        nan = float("nan")
        self.loop, self.grid, self.K, self.with_cost = loop, grid, K, with_cost
        self.x = torch.full((B, K, loop.n_x), nan, **kw)
        self.u = torch.full((B, K, n_u), nan, **kw)
        self.aux = torch.full((B, K, loop.n_aux), nan, **kw)
        self.mode = torch.full((B, K), -1, dtype=torch.long, device=device)
        self.cost = torch.full((B, K), nan, **kw)
        self.code = torch.zeros(B, dtype=torch.long, device=device)
        self.event_time = torch.full((B,), nan, **kw)
        self.y_final = torch.full((B, n_y), nan, **kw)
        self.u_final = torch.full((B, n_u), nan, **kw)
        self.mode_final = torch.full((B,), -1, dtype=torch.long, device=device)
        self.switch_time = torch.full((B,), nan, **kw)
        self.closest_d = torch.full((B,), nan, **kw)
        self.closest_t = torch.full((B,), nan, **kw)
        self.n_steps = torch.zeros(B, dtype=torch.long, device=device)
        self.n_rej = torch.zeros(B, dtype=torch.long, device=device)
        self.n_fev = torch.zeros(B, dtype=torch.long, device=device)
        self.next_k = torch.zeros(B, dtype=torch.long, device=device)

    def track_closest(self, sel_rows, tt, yy) -> None:
        goal = self.loop.goal
        if goal is None:
            return
        d = (yy[:, :self.loop.n_x] - goal).norm(dim=-1)
        better = ~(d >= self.closest_d[sel_rows])  # NaN (first visit) counts as better
        self.closest_d[sel_rows[better]] = d[better]
        self.closest_t[sel_rows[better]] = tt[better]

    def fill_grid(self, r: torch.Tensor, t_hi: torch.Tensor, state_at, mm: torch.Tensor) -> None:
        """Write all pending grid points ``<= t_hi (m,)`` of full-batch rows ``r (m,)``.

        ``state_at(tk (n,), pos (n,)) -> y (n, n_y)`` gives the state at time ``tk`` for
        position ``pos`` in ``r``; ``mm (m,)`` are the modes in force.
        """
        if not self.K or not r.numel():
            return
        k0 = self.next_k[r]
        k1 = torch.searchsorted(self.grid.index_select(0, r), t_hi.unsqueeze(-1), right=True).squeeze(-1)
        counts = (k1 - k0).clamp_min(0)
        total = int(counts.sum())
        if not total:
            return
        if r.shape[0] == 1:  # one row: the points k0, k0 + 1, ... (what the general case below gives it)
            pos = torch.zeros(total, dtype=torch.long, device=r.device)
            first = int(k0[0])
            kk = torch.arange(first, first + total, device=r.device)
            rr = r.expand(total)
        else:
            ends = torch.cumsum(counts, 0)
            # row position of every pending point (repeat_interleave, without its slow thread-pool path)
            pos = torch.searchsorted(ends, torch.arange(total, device=r.device), right=True)
            starts = ends - counts
            kk = k0[pos] + torch.arange(total, device=r.device) - starts[pos]
            rr = r[pos]
        tk = self.grid[rr, kk]
        mm_k = mm[pos]
        y_k = state_at(tk, pos)
        x_k, aux_k = self.loop.split(y_k)
        self.x[rr, kk] = x_k
        if self.loop.n_aux:
            self.aux[rr, kk] = aux_k
        self.u[rr, kk] = self.loop.policy.control(tk, x_k, aux_k, mm_k)
        self.mode[rr, kk] = mm_k
        if self.with_cost:
            self.cost[rr, kk] = y_k[:, -1]
        self.next_k[r] = torch.maximum(k0, k1)

    def finish(self, ws: _WorkingSet, sel: torch.Tensor, codes: torch.Tensor) -> None:
        """Finish working-set positions ``sel`` with event ``codes`` (the caller then drops them)."""
        r = ws.rows[sel]
        t, y, mode = ws.t[sel], ws.y[sel], ws.mode[sel]
        self.code[r] = codes
        self.event_time[r] = t
        self.y_final[r] = y
        self.mode_final[r] = mode
        self.u_final[r] = self.loop.control(t, y, mode)  # committed states are finite
        self.n_steps[r], self.n_rej[r], self.n_fev[r] = ws.n_steps[sel], ws.n_rej[sel], ws.n_fev[sel]
        # grid points at exactly the event time get the final state
        self.fill_grid(r, t, lambda tk, pos: y[pos], mode)

    def result(self, method: str) -> SimulationResult:
        loop, B = self.loop, self.grid.shape[0]
        n_x, n_aux = loop.n_x, loop.n_aux
        names = list(EVENTS)
        names[POLICY_FAIL] = loop.policy.failure_event
        cost_final = self.y_final[:, -1] if self.with_cost else torch.full((B,), float("nan"), **loop.kw)
        return SimulationResult(
            t=self.grid, x=self.x, u=self.u, aux=self.aux, mode=self.mode, cost=self.cost,
            event=[names[int(c)] for c in self.code.cpu()], event_time=self.event_time,
            x_final=self.y_final[:, :n_x], u_final=self.u_final, aux_final=self.y_final[:, n_x:n_x + n_aux],
            mode_final=self.mode_final, cost_final=cost_final, switch_time=self.switch_time,
            closest_distance=self.closest_d, closest_time=self.closest_t, n_steps=self.n_steps,
            n_rejected=self.n_rej, n_fev=self.n_fev, n_calls=loop.calls, method=method,
        )


@dataclass(frozen=True)
class _StepControl:
    """Per-row error control (scipy's RMS norm and RK45 step-size rule) and the first step."""

    method: str
    rtol: float
    atol: float
    step_size: float
    first_step: float | None
    max_step: float
    err_mask: torch.Tensor  # (n_y,) bool: components under error control

    @cached_property
    def n_err(self) -> int:
        return int(self.err_mask.sum())

    def _errors(self, v: torch.Tensor) -> torch.Tensor:
        """The components of ``v (m, n_y)`` under error control (``v`` itself where they are all)."""
        return v if self.n_err == self.err_mask.shape[0] else v[:, self.err_mask]

    def initial(self, loop: _ClosedLoop, ws: _WorkingSet) -> torch.Tensor:
        """First step sizes ``(m,)`` (Hairer, Norsett & Wanner; as scipy), capped at ``max_step``."""
        t, y, f = ws.t, ws.y, ws.f
        span = ws.t_end - t
        if self.method == "rk4":
            h = torch.full_like(t, self.step_size)
        elif self.first_step is not None:
            h = torch.full_like(t, float(self.first_step))
        else:
            atol, rtol = self.atol, self.rtol
            ym = self._errors(y)
            scale = atol + ym.abs() * rtol
            d0 = (ym / scale).pow(2).mean(-1).sqrt()
            d1 = (self._errors(f) / scale).pow(2).mean(-1).sqrt()
            h0 = torch.where((d0 < 1e-5) | (d1 < 1e-5), torch.full_like(d0, 1e-6), 0.01 * d0 / d1)
            h0 = torch.minimum(h0, span.clamp_min(1e-12))
            y1 = y + h0.unsqueeze(-1) * f
            f1 = loop.rhs(ws.mode)(t + h0, y1, ws.rows)
            ws.n_fev += 1
            d2 = (self._errors(f1 - f) / scale).pow(2).mean(-1).sqrt() / h0
            dmax = torch.maximum(d1, d2)
            h1 = torch.where(dmax <= 1e-15, torch.maximum(torch.full_like(h0, 1e-6), h0 * 1e-3),
                             (0.01 / dmax) ** (1.0 / (DP_ERROR_ORDER + 1)))
            h = torch.minimum(100 * h0, h1)
            # a derivative that overflows the scale (d1 = inf) gives h0 = 0 and then 0 / 0: start from
            # scipy's floor instead of a NaN step, which no rejection would ever shrink
            h = torch.where(torch.isfinite(h) & (h > 0), h, torch.full_like(h, 1e-6))
        return torch.minimum(h, torch.full_like(h, self.max_step))

    def assess(self, step, ws: _WorkingSet, h_try: torch.Tensor):
        """``(finite, accept, h_next)`` for an attempted ``step`` of sizes ``h_try`` (all ``(m,)``);
        ``finite`` is ``None`` where the whole step is finite."""
        y1, f1 = step.y1, step.f1
        finite = None if _all_finite(y1) and _all_finite(f1) else \
            torch.isfinite(y1).all(-1) & torch.isfinite(f1).all(-1)
        if step.error is None:  # fixed step: a non-finite step is not taken (the row ends non_finite)
            if finite is None:
                return None, torch.ones_like(h_try, dtype=torch.bool), ws.h
            return finite, finite.clone(), ws.h
        scale = self.atol + self._errors(torch.maximum(ws.y.abs(), y1.abs())) * self.rtol
        err = (self._errors(step.error) / scale).pow(2).sum(-1).div(self.n_err).sqrt()
        if finite is not None:
            err = torch.where(finite, err, math.inf)
        accept = err <= 1.0
        # step-size update (scipy's RK45 rule); err = 0 gives an infinite power, clamped to _MAX_FACTOR
        exponent = -1.0 / (DP_ERROR_ORDER + 1)
        factor = (_SAFETY * err.pow(exponent)).clamp(_MIN_FACTOR, _MAX_FACTOR)
        # no growth right after a rejection, and none when rejected (the factor is >= _MIN_FACTOR already)
        factor = torch.where(~accept | ws.rejected_last, factor.clamp_max(1.0), factor)
        factor = torch.where(torch.isfinite(err), factor, _MIN_FACTOR)
        h_next = h_try * factor
        if self.max_step < math.inf:
            h_next = torch.minimum(h_next, torch.full_like(h_try, self.max_step))
        return finite, accept, h_next


def _locate_events(loop: _ClosedLoop, step, t0: torch.Tensor, h: torch.Tensor, mode: torch.Tensor,
                   acc: torch.Tensor | None, t1: torch.Tensor, y1: torch.Tensor, s_end: torch.Tensor):
    """Locate the events of accepted steps on the dense output of ``step`` by bisection.

    ``t0, h, mode (n,)``: the starts, sizes and modes of the accepted steps, at positions ``acc (n,)`` of
    the step (``None``: all of them); ``t1, y1, s_end (n, ...)`` (step ends) are moved to the event where
    one fires. Returns ``which (n,)``: the guard that fired (0 box, 1 goal, 2 policy) or -1; ``None``
    where none fired.
    """
    g1 = loop.guards(t1, y1, mode)
    fire = (g1 >= 0).any(-1)
    if not bool(fire.any()):
        return None
    which = torch.full_like(fire, -1, dtype=torch.long)
    fi = fire.nonzero().squeeze(1)
    lo_s, hi_s = torch.zeros_like(t1[fi]), torch.ones_like(t1[fi])
    sel_f = fi if acc is None else acc[fi]
    t_f, h_f, mode_f = t0[fi], h[fi], mode[fi]
    h_max = float(h_f.max())
    for _ in range(_BISECTIONS):
        mid = (lo_s + hi_s) / 2
        ym = step.interpolate(mid, sel_f)
        gm = loop.guards(t_f + mid * h_f, ym, mode_f).amax(-1)
        up = gm >= 0
        hi_s = torch.where(up, mid, hi_s)
        lo_s = torch.where(up, lo_s, mid)
        if float((hi_s - lo_s).max()) * h_max < 1e-15:
            break
    ye = step.interpolate(hi_s, sel_f)
    te_f = t_f + hi_s * h_f
    ge = loop.guards(te_f, ye, mode_f)
    # which guard fired: box first, then the policy, then the goal
    w = torch.where(ge[:, 0] >= 0, 0, torch.where(ge[:, 2] >= 0, 2, torch.where(ge[:, 1] >= 0, 1, -1)))
    # bisection may end on a point where the max guard is >= 0 only by rounding: fall back
    w = torch.where(w < 0, ge.argmax(-1), w)
    which[fi] = w
    t1[fi], y1[fi], s_end[fi] = te_f, ye, hi_s
    return which


def _transition(loop: _ClosedLoop, rec: _Recorder, ws: _WorkingSet, ti: torch.Tensor) -> torch.Tensor:
    """Apply the policy's transition at positions ``ti`` (after their accepted steps); returns ``failed``.

    A new mode whose guard holds at once (e.g. outside the PI region) transitions again; the
    first successful transition sets the switch time (also when the next one, at the same
    instant, fails); surviving rows get a fresh derivative.
    """
    policy, n_x, n_aux = loop.policy, loop.n_x, loop.n_aux
    t, y, mode, rows = ws.t, ws.y, ws.mode, ws.rows
    x, aux = loop.split(y[ti])
    aux, new_mode, failed = policy.transition(t[ti], x, aux, mode[ti], torch.ones_like(ti, dtype=torch.bool))
    switched = ~failed
    again = (policy.guard(t[ti], x, aux, new_mode) >= 0) & ~failed
    if bool(again.any()):
        aux, new_mode, failed2 = policy.transition(t[ti], x, aux, new_mode, again)
        failed = failed | (failed2 & again)
    y[ti] = torch.cat([x, aux, y[ti, n_x + n_aux:]], -1)
    mode[ti] = new_mode
    first = torch.isnan(rec.switch_time[rows[ti]]) & switched
    rec.switch_time[rows[ti][first]] = t[ti][first]
    ok = ti[~failed]
    if ok.numel():
        ws.f[ok] = loop.rhs(mode[ok])(t[ok], y[ok], rows[ok])
        ws.n_fev[ok] += 1
    return failed


def _start(loop: _ClosedLoop, rec: _Recorder, x0: torch.Tensor, t_end: torch.Tensor) -> _WorkingSet:
    """The working set at ``t = 0``: initial transitions, events at the start, grid points at 0."""
    policy, n_x, n_aux = loop.policy, loop.n_x, loop.n_aux
    B, device = x0.shape[0], x0.device
    rows = torch.arange(B, device=device)
    mode = policy.initial_mode(x0)
    y = torch.cat([x0, policy.initial_aux(x0)] + ([x0.new_zeros(B, 1)] if rec.with_cost else []), -1)
    t = torch.zeros(B, **loop.kw)
    rec.switch_time[mode != 0] = 0.0
    g0 = loop.guards(t, y, mode)
    fired = g0[:, 2] >= 0
    if bool(fired.any()):
        x, aux = loop.split(y)
        aux, mode, failed = policy.transition(t, x, aux, mode, fired)
        y = torch.cat([x, aux, y[:, n_x + n_aux:]], -1)
        rec.switch_time[fired & ~failed] = 0.0
    else:
        failed = torch.zeros(B, dtype=torch.bool, device=device)
    g0 = loop.guards(t, y, mode)
    rec.track_closest(rows, t, y)
    start_code = torch.zeros(B, dtype=torch.long, device=device)
    start_code[t_end <= 0] = HORIZON
    start_code[g0[:, 1] >= 0] = REACHED
    start_code[failed] = POLICY_FAIL
    start_code[g0[:, 0] >= 0] = LEFT_BOX
    f = loop.rhs(mode)(t, y, rows)
    counter = torch.zeros(B, dtype=torch.long, device=device)
    ws = _WorkingSet(rows, mode, y, t, f, torch.zeros(B, **loop.kw), torch.zeros(B, dtype=torch.bool, device=device),
                     t_end, counter, counter.clone(), counter + 1)
    ended = start_code > 0
    if bool(ended.any()):
        rec.finish(ws, ended.nonzero().squeeze(1), start_code[ended])
        ws.keep(~ended)
    # grid points at t = 0
    y_start = ws.y
    rec.fill_grid(ws.rows, ws.t, lambda tk, pos: y_start[pos], ws.mode)
    return ws


def _advance(loop: _ClosedLoop, rec: _Recorder, ws: _WorkingSet, control: _StepControl, stepper):
    """One attempted step for every running row; commits accepted steps, returns end codes ``(m,)`` (0: running),
    or ``None`` where no row ended.

    Where every step is accepted (the common case), the accepted rows are the working set itself: no
    row selection is copied, and the step's end states become the working set's."""
    rows, t, y = ws.rows, ws.t, ws.y
    te = ws.t_end
    gap = te - t
    last = ws.h * (1 + 1e-9) >= gap  # tolerate round-off in t, so no sliver of a last step
    h_try = torch.where(last, gap, ws.h)
    step = stepper(loop.rhs(ws.mode), t, y, ws.f, h_try, rows)
    ws.n_fev += step.n_fev
    finite, accept, h_next = control.assess(step, ws, h_try)
    ws.rejected_last = rejected = ~accept
    ws.n_rej += rejected
    ws.n_steps += accept

    m, n_acc = rows.shape[0], int(accept.sum())
    end_code = None
    if n_acc < m:
        end_code = torch.zeros_like(rows)
        tiny = rejected & (h_next < 10 * torch.finfo(y.dtype).eps * t.abs().clamp_min(1e-300))
        end_code[tiny] = UNDERFLOW
        if finite is not None and step.error is None:
            end_code[~finite] = NON_FINITE
    if n_acc:
        acc = None if n_acc == m else accept.nonzero().squeeze(1)  # None: every position

        def accepted(v: torch.Tensor) -> torch.Tensor:
            return v if acc is None else v[acc]

        t0, h_acc, last_acc, mode_acc, r_acc = accepted(t), accepted(h_try), accepted(last), accepted(ws.mode), \
            accepted(rows)
        t1 = torch.where(last_acc, accepted(te), t0 + h_acc)
        y1, f1 = accepted(step.y1), accepted(step.f1)
        s_end = torch.ones_like(t1)
        which = _locate_events(loop, step, t0, h_acc, mode_acc, acc, t1, y1, s_end)
        # dense output on the grid for accepted rows, before any transition
        rec.fill_grid(r_acc, t1, _along_step(step, t0, h_acc, s_end, acc), mode_acc)
        # commit the accepted step
        if acc is None:
            ws.t, ws.y, ws.f = t1, y1, f1
        else:
            t[acc], y[acc], ws.f[acc] = t1, y1, f1
        rec.track_closest(r_acc, t1, y1)
        if which is not None or bool(last_acc.any()):
            if which is None:
                which = torch.full_like(r_acc, -1)
            ac = torch.zeros_like(r_acc)
            ac = torch.where(last_acc & (which < 0), torch.full_like(ac, HORIZON), ac)
            ac = torch.where(which == 1, torch.full_like(ac, REACHED), ac)
            ac = torch.where(which == 0, torch.full_like(ac, LEFT_BOX), ac)
            trans = which == 2
            if bool(trans.any()):
                failed = _transition(loop, rec, ws, trans.nonzero().squeeze(1) if acc is None else acc[trans])
                sub = ac[trans]
                sub[failed] = POLICY_FAIL
                ac[trans] = sub
            if acc is None:
                end_code = ac
            else:
                end_code[acc] = ac
    ws.h = h_next
    return end_code


def final_times(t_final, B: int, kw: dict) -> torch.Tensor:
    """``t_final`` (a float or ``(B,)`` values) as a ``(B,)`` tensor of finite, non-negative end times."""
    t_end = as_tensor(t_final, "t_final", **kw).reshape(-1)
    if t_end.numel() not in (1, B):
        raise ShapeError(f"t_final: expected a float or shape ({B},), got {t_end.numel()} values")
    t_end = t_end.expand(B).clone()
    check_finite(t_end, "t_final")
    if bool((t_end < 0).any()):
        raise ConfigError("t_final must be non-negative")
    return t_end


def goal_vector(goal, n_x: int, kw: dict) -> torch.Tensor | None:
    """The goal as a finite ``(n_x,)`` tensor (``None`` stays ``None``)."""
    if goal is None:
        return None
    goal = as_tensor(goal, "goal", **kw).reshape(-1)
    if goal.shape != (n_x,):
        raise ShapeError(f"goal: expected shape ({n_x},), got {tuple(goal.shape)}")
    check_finite(goal, "goal")
    return goal


def simulate(
    system,
    policy: Policy,
    x0,
    t_final,
    t_eval=None,
    *,
    method: str = "dopri5",
    rtol: float = 1e-8,
    atol: float = 1e-9,
    step_size: float = 1e-3,
    first_step: float | None = None,
    max_step: float = math.inf,
    state_box: Box | None = None,
    box_widening: float = 0.05,
    check_box: bool = True,
    goal=None,
    reach_tol: float = 1e-3,
    stop_at_goal: bool = True,
    running_cost: Callable | None = None,
    max_steps: int = 1_000_000,
    progress: bool = False,
) -> SimulationResult:
    """Simulate ``policy`` on ``system`` from ``x0 (B, n_x)`` (or ``(n_x,)``) up to ``t_final``.

    ``t_final``: float or ``(B,)``; ``t_eval``: grid ``(K,)`` or ``(B, K)`` (default: ``[0, t_final]``).
    ``method``: ``"dopri5"`` (adaptive, per-row error control with ``rtol``/``atol``,
    scipy's RMS norm) or ``"rk4"`` (fixed ``step_size``, last step shortened to land on
    ``t_final``).  ``state_box`` (default: the system's) is widened by ``box_widening``;
    leaving it ends the row (``check_box=False`` disables this).  With ``goal (n_x,)``
    the distance to it is tracked and, if ``stop_at_goal``, reaching ``reach_tol`` ends
    the row.  ``running_cost(x (B, n_x), u (B, n_u)) -> (B,)`` is integrated alongside
    (under error control).  Returns a :class:`SimulationResult`.
    """
    if method not in ("dopri5", "rk4"):
        raise ConfigError(f"method must be 'dopri5' or 'rk4', got {method!r}")
    if not isinstance(policy, Policy):
        raise ConfigError(f"policy must be a torchtraj.simulation.Policy, got {type(policy).__name__}")
    if method == "dopri5" and not (rtol > 0 and atol > 0):
        raise ConfigError(f"rtol and atol must be positive, got rtol={rtol}, atol={atol}")
    if method == "rk4" and not step_size > 0:
        raise ConfigError(f"step_size must be positive, got {step_size}")
    if first_step is not None and not (0 < first_step < math.inf):
        raise ConfigError(f"first_step must be positive and finite (or None), got {first_step}")
    if not max_step > 0:
        raise ConfigError(f"max_step must be positive, got {max_step}")
    x0 = as_tensor(x0, "x0")
    if x0.ndim == 1:
        x0 = x0.unsqueeze(0)
    if x0.ndim != 2 or x0.shape[1] != system.n_x:
        raise ShapeError(f"x0: expected shape (B, {system.n_x}), got {tuple(x0.shape)}")
    check_finite(x0, "x0")
    if policy.n_u != system.n_u:
        raise ShapeError(f"policy gives {policy.n_u} controls but {system.name} takes {system.n_u}")
    kw = {"dtype": x0.dtype, "device": x0.device}
    B, n_x, n_u, n_aux = x0.shape[0], system.n_x, system.n_u, policy.n_aux
    t_end = final_times(t_final, B, kw)
    grid = _grid(t_eval, t_end, kw)
    box = (state_box if state_box is not None else system.state_box).widened(box_widening) if check_box else None
    goal = goal_vector(goal, n_x, kw)
    with_cost = running_cost is not None
    n_y = n_x + n_aux + int(with_cost)
    err_mask = torch.ones(n_y, dtype=torch.bool, device=x0.device)
    if not policy.aux_error_control:
        err_mask[n_x:n_x + n_aux] = False
    loop = _ClosedLoop(
        system, policy, n_x, n_aux, running_cost,
        torch.as_tensor(box.lower, **kw) if box is not None else None,
        torch.as_tensor(box.upper, **kw) if box is not None else None,
        goal, reach_tol, stop_at_goal, kw,
    )
    control = _StepControl(method, rtol, atol, step_size, first_step, max_step, err_mask)
    rec = _Recorder(loop, grid, n_u, n_y, with_cost)
    ws = _start(loop, rec, x0, t_end)
    if ws.rows.numel():
        ws.h = control.initial(loop, ws)

    stepper = dopri5_step if method == "dopri5" else rk4_step
    bar = tqdm(total=B, desc="simulate", leave=False, disable=not progress)
    bar.update(B - ws.rows.numel())
    attempts = 0  # no row has taken more steps than this
    while ws.rows.numel():
        if attempts >= max_steps:
            over = ws.n_steps >= max_steps
            if bool(over.any()):
                rec.finish(ws, over.nonzero().squeeze(1), torch.full_like(ws.rows[over], MAX_STEPS))
                bar.update(int(over.sum()))
                ws.keep(~over)
                continue
        end_code = _advance(loop, rec, ws, control, stepper)
        attempts += 1
        if end_code is None:
            continue
        ended = end_code > 0
        if bool(ended.any()):
            rec.finish(ws, ended.nonzero().squeeze(1), end_code[ended])
            bar.update(int(ended.sum()))
            ws.keep(~ended)
    bar.close()
    return rec.result(method)


def numpy_result(result: SimulationResult) -> dict[str, np.ndarray]:
    """The per-row fields of a result as float64/int numpy arrays (for tables)."""
    out = {}
    for name in ("event_time", "switch_time", "closest_distance", "closest_time", "cost_final",
                 "n_steps", "n_rejected", "n_fev"):
        out[name] = getattr(result, name).detach().cpu().numpy()
    out["event"] = np.asarray(result.event)
    return out
