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

import numpy as np
import torch
from tqdm.auto import tqdm

from torchtraj.box import Box
from torchtraj.errors import ConfigError, ShapeError
from torchtraj.simulation.policies import Policy
from torchtraj.simulation.steppers import DP_ERROR_ORDER, dopri5_step, rk4_step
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


def _along_step(step, t0: torch.Tensor, h: torch.Tensor, s_cap: torch.Tensor, sel: torch.Tensor):
    """``state_at(tk, pos)`` on the dense output of ``step`` for rows ``sel`` (starts ``t0``, sizes ``h``)."""
    def state_at(tk, pos):
        s = torch.minimum(((tk - t0[pos]) / h[pos]).clamp(0.0, 1.0), s_cap[pos])
        return step.interpolate(s, sel[pos])
    return state_at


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
    t_end = as_tensor(t_final, "t_final", **kw).reshape(-1).expand(B).clone()
    check_finite(t_end, "t_final")
    if bool((t_end < 0).any()):
        raise ConfigError("t_final must be non-negative")
    grid = _grid(t_eval, t_end, kw)
    K = grid.shape[1]
    box = (state_box if state_box is not None else system.state_box).widened(box_widening) if check_box else None
    if goal is not None:
        goal = as_tensor(goal, "goal", **kw).reshape(-1)
        if goal.shape != (n_x,):
            raise ShapeError(f"goal: expected shape ({n_x},), got {tuple(goal.shape)}")
        check_finite(goal, "goal")
    with_cost = running_cost is not None
    n_y = n_x + n_aux + int(with_cost)
    err_mask = torch.ones(n_y, dtype=torch.bool, device=x0.device)
    if not policy.aux_error_control:
        err_mask[n_x:n_x + n_aux] = False
    n_err = int(err_mask.sum())
    lo = torch.as_tensor(box.lower, **kw) if box is not None else None
    hi = torch.as_tensor(box.upper, **kw) if box is not None else None

    # ---- outputs (full batch) ------------------------------------------------------
    nan = float("nan")
    out_x = torch.full((B, K, n_x), nan, **kw)
    out_u = torch.full((B, K, n_u), nan, **kw)
    out_aux = torch.full((B, K, n_aux), nan, **kw)
    out_mode = torch.full((B, K), -1, dtype=torch.long, device=x0.device)
    out_cost = torch.full((B, K), nan, **kw)
    code = torch.zeros(B, dtype=torch.long, device=x0.device)
    event_time = torch.full((B,), nan, **kw)
    y_final = torch.full((B, n_y), nan, **kw)
    u_final = torch.full((B, n_u), nan, **kw)
    mode_final = torch.full((B,), -1, dtype=torch.long, device=x0.device)
    switch_time = torch.full((B,), nan, **kw)
    closest_d = torch.full((B,), nan, **kw)
    closest_t = torch.full((B,), nan, **kw)
    n_steps = torch.zeros(B, dtype=torch.long, device=x0.device)
    n_rej = torch.zeros(B, dtype=torch.long, device=x0.device)
    n_fev = torch.zeros(B, dtype=torch.long, device=x0.device)
    calls = [0]

    # ---- working set (active rows only) -------------------------------------------
    rows = torch.arange(B, device=x0.device)
    mode = policy.initial_mode(x0)
    y = torch.cat([x0, policy.initial_aux(x0)] + ([x0.new_zeros(B, 1)] if with_cost else []), -1)
    t = torch.zeros(B, **kw)
    next_k = torch.zeros(B, dtype=torch.long, device=x0.device)

    def split(yy):
        return yy[:, :n_x], yy[:, n_x:n_x + n_aux]

    def control(tt, yy, mm):
        x, aux = split(yy)
        return policy.control(tt, x, aux, mm)

    def make_rhs(mm):
        def rhs(tt, yy, _rows):
            x, aux = split(yy)
            u = policy.control(tt, x, aux, mm)
            parts = [system.dynamics(x, u), policy.aux_derivative(tt, x, aux, mm)]
            if with_cost:
                parts.append(running_cost(x, u).reshape(-1, 1))
            calls[0] += 1
            return torch.cat(parts, -1)
        return rhs

    def guards(tt, yy, mm) -> torch.Tensor:
        """``(m, 3)``: box excess, goal guard, policy guard; an event fires where one is >= 0."""
        x, aux = split(yy)
        m = x.shape[0]
        g = torch.full((m, 3), -math.inf, **kw)
        if box is not None:
            g[:, 0] = torch.maximum(lo - x, x - hi).amax(-1)
        g[:, 0] = torch.where(torch.isfinite(x).all(-1), g[:, 0], torch.full_like(g[:, 0], math.inf))
        if goal is not None and stop_at_goal:
            g[:, 1] = reach_tol - (x - goal).norm(dim=-1)
        pg = policy.guard(tt, x, aux, mm)
        if pg is not None:
            g[:, 2] = pg
        return g

    def track_closest(sel_rows, tt, yy):
        if goal is None:
            return
        d = (yy[:, :n_x] - goal).norm(dim=-1)
        better = ~(d >= closest_d[sel_rows])  # NaN (first visit) counts as better
        closest_d[sel_rows[better]] = d[better]
        closest_t[sel_rows[better]] = tt[better]

    def fill_grid(r: torch.Tensor, t_hi: torch.Tensor, state_at, mm: torch.Tensor):
        """Write all pending grid points ``<= t_hi (m,)`` of full-batch rows ``r (m,)``.

        ``state_at(tk (n,), pos (n,)) -> y (n, n_y)`` gives the state at time ``tk`` for
        position ``pos`` in ``r``; ``mm (m,)`` are the modes in force.
        """
        if not K or not r.numel():
            return
        k0 = next_k[r]
        k1 = torch.searchsorted(grid.index_select(0, r), t_hi.unsqueeze(-1), right=True).squeeze(-1)
        counts = (k1 - k0).clamp_min(0)
        total = int(counts.sum())
        if not total:
            return
        ends = torch.cumsum(counts, 0)
        # row position of every pending point (repeat_interleave, without its slow thread-pool path)
        pos = torch.searchsorted(ends, torch.arange(total, device=r.device), right=True)
        starts = ends - counts
        kk = k0[pos] + torch.arange(total, device=r.device) - starts[pos]
        rr = r[pos]
        tk = grid[rr, kk]
        y_k = state_at(tk, pos)
        x_k, aux_k = split(y_k)
        out_x[rr, kk] = x_k
        out_aux[rr, kk] = aux_k
        out_u[rr, kk] = control(tk, y_k, mm[pos])
        out_mode[rr, kk] = mm[pos]
        if with_cost:
            out_cost[rr, kk] = y_k[:, -1]
        next_k[r] = torch.maximum(k0, k1)

    def finish(sel: torch.Tensor, codes: torch.Tensor):
        """Finish working-set positions ``sel`` with event ``codes``."""
        r = rows[sel]
        code[r] = codes
        event_time[r] = t[sel]
        y_final[r] = y[sel]
        mode_final[r] = mode[sel]
        u_final[r] = control(t[sel], y[sel], mode[sel]) if torch.isfinite(y[sel]).all() else nan
        # grid points at exactly the event time get the final state
        fill_grid(r, t[sel], lambda tk, pos: y[sel][pos], mode[sel])

    def keep(mask: torch.Tensor):
        nonlocal rows, mode, y, t, f, h, rejected_last
        rows, mode, y, t = rows[mask], mode[mask], y[mask], t[mask]
        f, h, rejected_last = f[mask], h[mask], rejected_last[mask]

    # ---- start: initial transitions and events at t = 0 --------------------------
    switch_time[mode != 0] = 0.0
    g0 = guards(t, y, mode)
    fired = g0[:, 2] >= 0
    if bool(fired.any()):
        x, aux = split(y)
        aux, mode, failed = policy.transition(t, x, aux, mode, fired)
        y = torch.cat([x, aux, y[:, n_x + n_aux:]], -1)
        switch_time[fired & ~failed] = 0.0
    else:
        failed = torch.zeros(B, dtype=torch.bool, device=x0.device)
    g0 = guards(t, y, mode)
    track_closest(rows, t, y)
    start_code = torch.zeros(B, dtype=torch.long, device=x0.device)
    start_code[t_end <= 0] = HORIZON
    start_code[g0[:, 1] >= 0] = REACHED
    start_code[failed] = POLICY_FAIL
    start_code[g0[:, 0] >= 0] = LEFT_BOX
    f = make_rhs(mode)(t, y, rows)
    n_fev += 1
    h = torch.zeros(B, **kw)
    rejected_last = torch.zeros(B, dtype=torch.bool, device=x0.device)
    ended = start_code > 0
    if bool(ended.any()):
        finish(ended.nonzero().squeeze(1), start_code[ended])
        keep(~ended)
    # grid points at t = 0
    fill_grid(rows, t, lambda tk, pos: y[pos], mode)

    # ---- initial step size (Hairer, Norsett & Wanner; as scipy) -------------------
    if rows.numel():
        span = t_end[rows] - t
        if method == "rk4":
            h = torch.full_like(t, step_size)
        elif first_step is not None:
            h = torch.full_like(t, float(first_step))
        else:
            ym = y[:, err_mask]
            scale = atol + ym.abs() * rtol
            d0 = (ym / scale).pow(2).mean(-1).sqrt()
            d1 = (f[:, err_mask] / scale).pow(2).mean(-1).sqrt()
            h0 = torch.where((d0 < 1e-5) | (d1 < 1e-5), torch.full_like(d0, 1e-6), 0.01 * d0 / d1)
            h0 = torch.minimum(h0, span.clamp_min(1e-12))
            y1 = y + h0.unsqueeze(-1) * f
            f1 = make_rhs(mode)(t + h0, y1, rows)
            n_fev[rows] += 1
            d2 = ((f1 - f)[:, err_mask] / scale).pow(2).mean(-1).sqrt() / h0
            dmax = torch.maximum(d1, d2)
            h1 = torch.where(dmax <= 1e-15, torch.maximum(torch.full_like(h0, 1e-6), h0 * 1e-3),
                             (0.01 / dmax) ** (1.0 / (DP_ERROR_ORDER + 1)))
            h = torch.minimum(100 * h0, h1)
        h = torch.minimum(h, torch.full_like(h, max_step))

    stepper = dopri5_step if method == "dopri5" else rk4_step
    bar = tqdm(total=B, desc="simulate", leave=False, disable=not progress)
    bar.update(B - rows.numel())
    exponent = -1.0 / (DP_ERROR_ORDER + 1)

    # ---- main loop -----------------------------------------------------------------
    while rows.numel():
        te = t_end[rows]
        over = n_steps[rows] >= max_steps
        if bool(over.any()):
            finish(over.nonzero().squeeze(1), torch.full_like(rows[over], MAX_STEPS))
            bar.update(int(over.sum()))
            keep(~over)
            continue
        last = h * (1 + 1e-9) >= te - t  # tolerate round-off in t, so no sliver of a last step
        h_try = torch.where(last, te - t, h)
        step = stepper(make_rhs(mode), t, y, f, h_try, rows)
        n_fev[rows] += step.n_fev
        finite = torch.isfinite(step.y1).all(-1) & torch.isfinite(step.f1).all(-1)
        if step.error is None:
            accept = torch.ones_like(finite)
            err = torch.zeros_like(t)
        else:
            scale = atol + torch.maximum(y.abs(), step.y1.abs())[:, err_mask] * rtol
            err = (step.error[:, err_mask] / scale).pow(2).sum(-1).div(n_err).sqrt()
            err = torch.where(finite, err, torch.full_like(err, math.inf))
            accept = err <= 1.0
        # step-size update (scipy's RK45 rule)
        if step.error is not None:
            factor = torch.where(err == 0, torch.full_like(err, _MAX_FACTOR),
                                 (_SAFETY * err.pow(exponent)).clamp(_MIN_FACTOR, _MAX_FACTOR))
            factor = torch.where(accept & rejected_last, factor.clamp_max(1.0), factor)
            factor = torch.where(~accept, factor.clamp(_MIN_FACTOR, 1.0), factor)
            factor = torch.where(torch.isfinite(err), factor, torch.full_like(err, _MIN_FACTOR))
            h_next = torch.minimum(h_try * factor, torch.full_like(h_try, max_step))
        else:
            h_next = h
        n_rej[rows[~accept]] += 1
        rejected_last = ~accept

        end_code = torch.zeros_like(rows)
        bad = ~finite & (step.error is None)
        tiny = ~accept & (h_next < 10 * torch.finfo(y.dtype).eps * t.abs().clamp_min(1e-300))
        end_code[tiny] = UNDERFLOW
        end_code[bad] = NON_FINITE

        acc = accept.nonzero().squeeze(1)
        if acc.numel():
            t1 = torch.where(last[acc], te[acc], t[acc] + h_try[acc])
            y1, f1 = step.y1[acc], step.f1[acc]
            s_end = torch.ones_like(t1)
            g1 = guards(t1, y1, mode[acc])
            fire = (g1 >= 0).any(-1)
            which = torch.full_like(acc, -1)
            if bool(fire.any()):
                fi = fire.nonzero().squeeze(1)
                lo_s, hi_s = torch.zeros_like(t1[fi]), torch.ones_like(t1[fi])
                sel_f = acc[fi]
                for _ in range(_BISECTIONS):
                    mid = (lo_s + hi_s) / 2
                    ym = step.interpolate(mid, sel_f)
                    gm = guards(t[sel_f] + mid * h_try[sel_f], ym, mode[sel_f]).amax(-1)
                    up = gm >= 0
                    hi_s = torch.where(up, mid, hi_s)
                    lo_s = torch.where(up, lo_s, mid)
                    if float((hi_s - lo_s).max()) * float(h_try[sel_f].max()) < 1e-15:
                        break
                ye = step.interpolate(hi_s, sel_f)
                te_f = t[sel_f] + hi_s * h_try[sel_f]
                ge = guards(te_f, ye, mode[sel_f])
                # which guard fired: box first, then the policy, then the goal
                w = torch.where(ge[:, 0] >= 0, 0, torch.where(ge[:, 2] >= 0, 2, torch.where(ge[:, 1] >= 0, 1, -1)))
                # bisection may end on a point where the max guard is >= 0 only by rounding: fall back
                w = torch.where(w < 0, ge.argmax(-1), w)
                which[fi] = w
                t1[fi], y1[fi], s_end[fi] = te_f, ye, hi_s
            # dense output on the grid for accepted rows, before any transition
            r_acc = rows[acc]
            fill_grid(r_acc, t1, _along_step(step, t[acc], h_try[acc], s_end, acc), mode[acc])
            # commit the accepted step
            t[acc], y[acc], f[acc] = t1, y1, f1
            n_steps[r_acc] += 1
            track_closest(r_acc, t1, y1)
            ac = end_code[acc]
            ac = torch.where(last[acc] & (which < 0), torch.full_like(ac, HORIZON), ac)
            ac = torch.where(which == 1, torch.full_like(ac, REACHED), ac)
            ac = torch.where(which == 0, torch.full_like(ac, LEFT_BOX), ac)
            trans = which == 2
            if bool(trans.any()):
                ti = acc[trans]
                x, aux = split(y[ti])
                aux, new_mode, failed = policy.transition(t[ti], x, aux, mode[ti], torch.ones_like(trans[trans]))
                again = (policy.guard(t[ti], x, aux, new_mode) >= 0) & ~failed
                if bool(again.any()):  # the new mode's guard holds at once (e.g. outside the PI region)
                    aux, new_mode, failed2 = policy.transition(t[ti], x, aux, new_mode, again)
                    failed = failed | (failed2 & again)
                y[ti] = torch.cat([x, aux, y[ti, n_x + n_aux:]], -1)
                mode[ti] = new_mode
                first = torch.isnan(switch_time[rows[ti]]) & ~failed
                switch_time[rows[ti][first]] = t[ti][first]
                sub = ac[trans]
                sub[failed] = POLICY_FAIL
                ac[trans] = sub
                ok = ti[~failed]
                if ok.numel():
                    f[ok] = make_rhs(mode[ok])(t[ok], y[ok], rows[ok])
                    n_fev[rows[ok]] += 1
            end_code[acc] = ac
        h = h_next
        ended = end_code > 0
        if bool(ended.any()):
            finish(ended.nonzero().squeeze(1), end_code[ended])
            bar.update(int(ended.sum()))
            keep(~ended)
    bar.close()

    names = list(EVENTS)
    names[POLICY_FAIL] = policy.failure_event
    cost_final = y_final[:, -1] if with_cost else torch.full((B,), nan, **kw)
    if not with_cost:
        out_cost.fill_(nan)
    return SimulationResult(
        t=grid, x=out_x, u=out_u, aux=out_aux, mode=out_mode, cost=out_cost,
        event=[names[int(c)] for c in code.cpu()], event_time=event_time,
        x_final=y_final[:, :n_x], u_final=u_final, aux_final=y_final[:, n_x:n_x + n_aux],
        mode_final=mode_final, cost_final=cost_final, switch_time=switch_time,
        closest_distance=closest_d, closest_time=closest_t, n_steps=n_steps, n_rejected=n_rej,
        n_fev=n_fev, n_calls=calls[0], method=method,
    )


def numpy_result(result: SimulationResult) -> dict[str, np.ndarray]:
    """The per-row fields of a result as float64/int numpy arrays (for tables)."""
    out = {}
    for name in ("event_time", "switch_time", "closest_distance", "closest_time", "cost_final",
                 "n_steps", "n_rejected", "n_fev"):
        out[name] = getattr(result, name).detach().cpu().numpy()
    out["event"] = np.asarray(result.event)
    return out
