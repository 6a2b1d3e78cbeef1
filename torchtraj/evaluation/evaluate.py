"""Simulation with metrics, the evaluation's core: :func:`evaluate_cases` on in-memory
:class:`ReferenceCase` lists (:func:`torchtraj.evaluation.evaluate`, in
:mod:`~torchtraj.evaluation.run`, is the function behind ``torchtraj evaluate``).  For each reference trajectory the
closed loop starts at the reference's start state and runs

- without hand-over (paper Sec. III-A/B): the learned policy until ``horizon_factor *
  t_f,ref``, the goal ball ``reach_tol`` or a failure event;
- with hand-over (Sec. III-C): the :class:`SwitchedPolicy` until ``handover_horizon``
  seconds, the goal ball, leaving the PI region or the state box.

Metrics per trajectory (:mod:`torchtraj.evaluation.metrics`; the columns in
:data:`torchtraj.evaluation.metric_table.COLUMNS`): end time ``t'_sim`` and
distance ``d`` of the closest approach (eqs. 12-13, over the output grid, the event
point and every accepted integrator step), end-time ratio (14), NMSE on
``nmse_points`` points over ``[0, t_f,ref]`` (15; after an early event the state
is held at its final value), Lagrange-cost ratio up to ``t'_sim`` (Fig. 3), success
(``d < c_succ`` and no failure event), reached (``d < reach_tol``) and time to goal.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from torchtraj.errors import ConfigError
from torchtraj.evaluation import metrics as M
from torchtraj.evaluation.metric_table import case_table
from torchtraj.evaluation.resolve import resolve_policy
from torchtraj.evaluation.testset import ReferenceCase, load_testset
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.simulation import Policy, simulate
from torchtraj.systems import ControlSystem

__all__ = ["FAILURE_EVENTS", "ReferenceCase", "evaluate_cases", "load_testset", "resolve_policy"]

#: events that make a run a failure whatever its closest distance
FAILURE_EVENTS = ("left_box", "left_pi_region", "step_size_underflow", "non_finite", "max_steps")
#: the largest fixed (RK4) step, in seconds; a step must also stay below each simulation's horizon
MAX_STEP_SIZE = 1.0
#: relative integrator tolerances must lie below this
MAX_RTOL = 0.1


def _positive(name: str, value, upper: float | None = None, closed: bool = True) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0 \
            or (upper is not None and (value > upper if closed else value >= upper)):
        where = "a positive finite number" if upper is None else \
            f"a number in (0, {upper:g}{']' if closed else ')'}"
        raise ConfigError(f"{name} must be {where}, got {value!r}")


def check_settings(*, limit=None, c_succ=M.C_SUCC, reach_tol=M.REACH_TOL, horizon_factor=3.0,
                   handover_horizon=10.0, method="dopri5", rtol=1e-8, atol=1e-9, step_size=1e-3) -> None:
    """Refuse evaluation settings that give meaningless tables, each a :class:`ConfigError` naming it:
    ``limit`` an integer >= 1 (or None), the thresholds ``c_succ`` and ``reach_tol``, the horizons, ``atol``
    and ``step_size`` positive and finite (an RK4 step at most :data:`MAX_STEP_SIZE`), ``rtol`` in (0, 0.1)."""
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, numbers.Integral) or limit < 1):
        raise ConfigError(f"limit must be an integer of at least 1 (the number of test starts evaluated) or "
                          f"None (all), got {limit!r}")
    for name, value in (("c_succ", c_succ), ("reach_tol", reach_tol), ("horizon_factor", horizon_factor),
                        ("handover_horizon", handover_horizon), ("atol", atol)):
        _positive(name, value)
    _positive("rtol", rtol, MAX_RTOL, closed=False)
    _positive("step_size", step_size, MAX_STEP_SIZE if method == "rk4" else None)


def _reference_lagrange(traj: Trajectory, problem) -> float:
    value = traj.lagrange_cost
    if value is not None and math.isfinite(value):
        return float(value)
    t_f = torch.tensor(traj.final_time, dtype=torch.float64)
    mayer = float(problem.terminal_cost(t_f, torch.as_tensor(traj.x[-1], dtype=torch.float64)))
    return float(traj.cost) - mayer


def _hold_last(x: np.ndarray) -> np.ndarray:
    """Replace the NaN rows after the last finite row of ``x (K, n)`` by that row."""
    finite = np.all(np.isfinite(x), axis=-1)
    if finite.all() or not finite.any():
        return x
    last = np.nonzero(finite)[0][-1]
    out = x.copy()
    out[last + 1:] = x[last]
    return out


def evaluate_cases(
    policy: Policy,
    cases: list[ReferenceCase],
    system: ControlSystem,
    problem=None,
    *,
    handover: bool = False,
    horizon_factor: float = 3.0,
    handover_horizon: float = 10.0,
    method: str = "dopri5",
    rtol: float = 1e-8,
    atol: float = 1e-9,
    step_size: float = 1e-3,
    c_succ: float = M.C_SUCC,
    reach_tol: float = M.REACH_TOL,
    n_grid: int = 1001,
    nmse_points: int = 100,
    batch_size: int = 100,
    keep_rollouts: int = 0,
    keep_failures: int = 0,
    box_widening: float = 0.05,
    progress: bool = True,
    on_batch=None,
    failures: list | None = None,
) -> tuple[pd.DataFrame, list[dict]]:
    """Simulate ``policy`` from every case's start and compute the per-trajectory metrics.

    Returns the table (one row per case) and, for the first ``keep_rollouts`` cases,
    dicts with the rollout on the output grid (``t``, ``x``, ``u``) and the reference
    (``t_ref``, ``x_ref``) for plots.  ``on_batch(table_so_far)`` is called after every batch.
    The first ``keep_failures`` failed rollouts are appended to the list ``failures`` (for the
    failure figure).  The state box is widened by ``box_widening`` (the simulator's default).
    """
    check_settings(c_succ=c_succ, reach_tol=reach_tol, horizon_factor=horizon_factor,
                   handover_horizon=handover_horizon, method=method, rtol=rtol, atol=atol, step_size=step_size)
    failures = [] if failures is None else failures
    problem = problem if problem is not None else system.point_to_point()
    x_goal = np.asarray(problem.x_goal, dtype=np.float64)
    if not np.all(np.isfinite(x_goal)):
        raise ConfigError("evaluation needs a fully specified goal state (no free components)")
    if n_grid < 2 or nmse_points < 3 or batch_size < 1:
        raise ConfigError("need n_grid >= 2, nmse_points >= 3 and batch_size >= 1")
    rows, rollouts = [], []
    bar = tqdm(total=len(cases), desc="evaluate", disable=not progress)
    for start in range(0, len(cases), batch_size):
        chunk = cases[start:start + batch_size]
        t_ref_f = np.array([c.trajectory.final_time for c in chunk])
        horizon = np.full(len(chunk), float(handover_horizon)) if handover else horizon_factor * t_ref_f
        if method == "rk4" and step_size > float(horizon.min()):
            raise ConfigError(f"step_size {step_size:g} s must not exceed the simulation horizon "
                              f"({float(horizon.min()):g} s for {chunk[int(horizon.argmin())].key})")
        fine = np.linspace(0.0, 1.0, n_grid)[None] * horizon[:, None]
        common = np.linspace(0.0, 1.0, nmse_points)[None] * t_ref_f[:, None]
        both = np.concatenate([fine, common], 1)
        order = np.argsort(both, axis=1, kind="stable")
        inverse = np.argsort(order, axis=1, kind="stable")
        grid = np.take_along_axis(both, order, 1)
        x0 = torch.tensor(np.stack([c.trajectory.x[0] for c in chunk]))
        res = simulate(system, policy, x0, torch.tensor(horizon), torch.tensor(grid), method=method,
                       rtol=rtol, atol=atol, step_size=step_size, goal=x_goal, reach_tol=reach_tol,
                       box_widening=box_widening,
                       stop_at_goal=True, running_cost=problem.running_cost)
        xs = np.take_along_axis(res.x.numpy(), inverse[..., None], 1)
        us = np.take_along_axis(res.u.numpy(), inverse[..., None], 1)
        cs = np.take_along_axis(res.cost.numpy(), inverse, 1)
        for b, case in enumerate(chunk):
            traj = case.trajectory
            event, t_event = res.event[b], float(res.event_time[b])
            x_fin, c_fin = res.x_final[b].numpy(), float(res.cost_final[b])
            t_s = np.concatenate([fine[b], [t_event]])
            x_s = np.concatenate([xs[b, :n_grid], x_fin[None]])
            c_s = np.concatenate([cs[b, :n_grid], [c_fin]])
            t_end, d, _ = M.closest_approach(t_s, x_s, x_goal)
            d_step = float(res.closest_distance[b])
            if math.isfinite(d_step) and not d_step >= d:
                t_end, d = float(res.closest_time[b]), d_step
            ok = np.isfinite(c_s) & (t_s <= t_event)
            order_c = np.argsort(t_s[ok], kind="stable")
            cost_sim = float(np.interp(t_end, t_s[ok][order_c], c_s[ok][order_c]))
            cost_ref = _reference_lagrange(traj, problem)
            x_common = _hold_last(xs[b, n_grid:])
            x_ref = traj.state_at(common[b])
            failed = event in FAILURE_EVENTS
            left_component, left_excess = "", math.nan
            if event == "left_box":
                left_component, left_excess = M.box_exit(x_fin, system.state_box.lower, system.state_box.upper,
                                                         system.state_names)
            rows.append({
                "key": case.key, "group": case.group, "distance": case.distance,
                "t_f_ref": float(traj.final_time), "event": event, "event_time": t_event,
                "end_time": t_end, "final_distance": d,
                "end_time_ratio": M.end_time_ratio(t_end, traj.final_time),
                "nmse": M.nmse(x_common, x_ref), "cost_sim": cost_sim, "cost_ref": cost_ref,
                "cost_ratio": M.cost_ratio(cost_sim, cost_ref),
                "success": bool(M.success(d, c_succ)) and not failed,
                "reached": bool(event == "reached_goal" or M.reached(d, reach_tol)) and not failed,
                "time_to_goal": t_event if event == "reached_goal" else math.nan,
                "handover_time": float(res.switch_time[b]),
                "n_steps": int(res.n_steps[b]), "n_rejected": int(res.n_rejected[b]),
                # failure analysis: which state component left the box, when, how far from the goal
                "left_component": left_component, "left_excess": left_excess,
                "failure_time_fraction": t_event / float(traj.final_time) if failed else math.nan,
                "failure_distance": float(np.linalg.norm(x_fin - x_goal)) if failed else math.nan,
            })
            if failed and len(failures) < keep_failures:
                valid = np.isfinite(xs[b, :n_grid]).all(-1)
                failures.append({"key": case.key, "t": np.concatenate([fine[b][valid], [t_event]]),
                                 "x": np.concatenate([xs[b, :n_grid][valid], x_fin[None]]),
                                 "t_ref": traj.t, "x_ref": traj.x, "event": event,
                                 "left_component": left_component})
            if len(rollouts) < keep_rollouts:
                valid = np.isfinite(xs[b, :n_grid]).all(-1)
                rollouts.append({"key": case.key, "t": np.concatenate([fine[b][valid], [t_event]]),
                                 "x": np.concatenate([xs[b, :n_grid][valid], x_fin[None]]),
                                 "u": us[b, :n_grid][valid], "t_ref": traj.t, "x_ref": traj.x,
                                 "event": event})
        bar.update(len(chunk))
        if on_batch is not None:
            on_batch(case_table(rows))
    bar.close()
    return case_table(rows), rollouts
