"""Run a policy on a stored test set: per-trajectory table, summary and the paper's figures.

:func:`evaluate` is the function behind ``torchtraj evaluate``; :func:`evaluate_cases`
is its core on in-memory :class:`ReferenceCase` lists.  For each reference trajectory the
closed loop starts at the reference's start state and runs

- without hand-over (paper Sec. III-A/B): the learned policy until ``horizon_factor *
  t_f,ref``, the goal ball ``reach_tol`` or a failure event;
- with hand-over (Sec. III-C): the :class:`SwitchedPolicy` until ``handover_horizon``
  seconds, the goal ball, leaving the PI region or the state box.

Metrics per trajectory (:mod:`torchtraj.evaluation.metrics`): end time ``t'_sim`` and
distance ``d`` of the closest approach (eqs. 12-13, over the output grid, the event
point and every accepted integrator step), end-time ratio (14), NMSE on
``nmse_points`` points over ``[0, t_f,ref]`` (15; after an early event the state
is held at its final value), Lagrange-cost ratio up to ``t'_sim`` (Fig. 3), success
(``d < c_succ`` and no failure event), reached (``d < reach_tol``) and time to goal.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from torchtraj.errors import ConfigError, StoreError
from torchtraj.evaluation import metrics as M
from torchtraj.evaluation.resolve import resolve, resolve_policy
from torchtraj.io import atomic_write_text
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.simulation import Handover, Policy, simulate
from torchtraj.systems import ControlSystem, system_spec

__all__ = ["FAILURE_EVENTS", "ReferenceCase", "evaluate", "evaluate_cases", "load_testset", "resolve_policy"]

#: events that make a run a failure whatever its closest distance
FAILURE_EVENTS = ("left_box", "left_pi_region", "step_size_underflow", "non_finite", "max_steps")


@dataclass(frozen=True, eq=False)
class ReferenceCase:
    """One reference: an optimal trajectory, its store key, distance group and start distance."""

    key: str
    trajectory: Trajectory
    group: str = "all"
    distance: float = math.nan


def load_testset(testset) -> list[ReferenceCase]:
    """Test cases from a trajectory-store directory, a ``TrajectoryStore``, or a list of
    ``Trajectory`` / ``ReferenceCase`` objects.  Failed reference solves are dropped.

    The group and distance come from the store's per-key metadata, else from
    ``traj.settings["group"]`` / ``["distance"]``.
    """
    if isinstance(testset, (str, os.PathLike)):
        from torchtraj.ocp.store import MANIFEST, TrajectoryStore

        root = Path(testset)
        if not (root / MANIFEST).is_file():
            raise StoreError(f"{root}: not a trajectory store (no {MANIFEST}); generate it with "
                             "`torchtraj testset` first")
        testset = TrajectoryStore(root)
    if hasattr(testset, "load_all") and hasattr(testset, "keys"):
        store = testset
        items = []
        for key in store.keys():
            meta = store.meta(key) if hasattr(store, "meta") else {}
            items.append((key, store.read(key), meta))
    else:
        items = []
        for i, item in enumerate(testset):
            if isinstance(item, ReferenceCase):
                items.append((item.key, item.trajectory, {"group": item.group, "distance": item.distance}))
            elif isinstance(item, Trajectory):
                items.append((f"traj-{i:04d}", item, {}))
            else:
                raise ConfigError(f"test set item {i} is a {type(item).__name__}, not a Trajectory")
    cases = []
    for key, traj, meta in items:
        if not traj.success or traj.t.shape[0] < 2:
            continue
        group = meta.get("group", traj.settings.get("group", "all"))
        distance = meta.get("distance", traj.settings.get("distance", math.nan))
        cases.append(ReferenceCase(key, traj, str(group), float(distance)))
    if not cases:
        raise StoreError("the test set holds no successful reference trajectory")
    return cases


def _reference_lagrange(traj: Trajectory, problem) -> float:
    value = getattr(traj, "lagrange_cost", math.nan)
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
                                                         box_widening, system.state_names)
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
            on_batch(pd.DataFrame(rows))
    bar.close()
    return pd.DataFrame(rows), rollouts


def evaluate(
    policy: str | Policy,
    testset: Path | str,
    out_dir: Path | str = Path("evaluation"),
    system: ControlSystem | str | None = None,
    system_config: dict | None = None,
    problem: dict | None = None,
    handover: bool = False,
    handover_settings: Handover | str | None = None,
    c_in: float | None = None,
    c_out: float | None = None,
    exit_distance: str | None = None,
    on_exit: str | None = None,
    c_succ: float = M.C_SUCC,
    reach_tol: float = M.REACH_TOL,
    horizon_factor: float = 3.0,
    handover_horizon: float = 10.0,
    method: str = "dopri5",
    rtol: float = 1e-8,
    atol: float = 1e-9,
    step_size: float = 1e-3,
    n_grid: int = 1001,
    nmse_points: int = 100,
    batch_size: int = 100,
    limit: int | None = None,
    n_plot: int = 5,
    label: str | None = None,
    progress: bool = True,
    attempt: int | None = None,
    budget: int | None = None,
) -> dict:
    """Evaluate ``policy`` on the test set at ``testset`` and write the results to ``out_dir``.

    Args:
        policy: a run directory, an entry point ``"package.module:attribute"`` (a Policy, an
            approximator with ``predict_mean``, a trained policy, or a factory of one), or a Policy.
        testset: a trajectory-store directory (e.g. from ``torchtraj testset``).
        out_dir: where ``per_trajectory.csv``, ``summary.json`` and the figures go.
        system, system_config: the system (an alias, a class path or class_path/init_args) and its
            constructor arguments.  A run directory brings its own: then they override it, and
            another system class than the run's is a ConfigError.
        problem: overrides of the run's problem (or of the system's default problem).
        handover: switch to the LQR-designed PI controller near the goal (paper Sec. III-C).
        handover_settings: hand-over settings (a dict or a YAML file; default: the run's, else scaled
            to the system); ``c_in``, ``c_out``, ``exit_distance`` (``"state"``, the paper:
            ``||x - x_goal|| > c_out`` ends the run, or ``"joints"``) and ``on_exit`` (``"fail"`` or
            ``"switch_back"``) override single settings.
        c_succ: success threshold; reach_tol: goal ball.
        horizon_factor: horizon in units of the reference's ``t_f`` (no hand-over).
        handover_horizon: horizon in seconds with hand-over.
        method, rtol, atol, step_size: integrator (``"dopri5"`` or fixed-step ``"rk4"``).
        n_grid, nmse_points: output-grid points over the horizon; common-grid points for eq. 15.
        batch_size: trajectories simulated together; the table is rewritten after each batch.
        limit: evaluate only the first ``limit`` test trajectories.
        n_plot: trajectories drawn in joint space and Cartesian space.
        label: name of this policy in the figures (default: ``out_dir``'s name).
        attempt: evaluate the run directory's approximator after this (0-based) attempt.
        budget: evaluate the run directory's approximator after its ``budget``-th successful
            trajectory (a point of a learning curve; no retraining).

    Returns the summary (also written to ``summary.json``).
    """
    from torchtraj.evaluation import plots

    if system_config and system is None:
        raise ConfigError("system_config given without system")
    if system_config:
        system = {"class_path": system, "init_args": dict(system_config)} if isinstance(system, str) else system
        if not isinstance(system, dict):
            raise ConfigError("system_config goes with a system name or class path, not an instance")
    resolved = resolve(policy, system, problem, handover, handover_settings, attempt=attempt, budget=budget,
                       c_in=c_in, c_out=c_out, exit_distance=exit_distance, on_exit=on_exit)
    model, problem, closed_loop = resolved.system, resolved.problem, resolved.closed_loop
    cases = load_testset(testset)
    if limit is not None:
        cases = cases[: int(limit)]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table_path = out / "per_trajectory.csv"
    label = label or out.name

    def save(table: pd.DataFrame) -> None:
        atomic_write_text(table_path, table.to_csv(index=False))

    failures: list[dict] = []
    table, rollouts = evaluate_cases(
        closed_loop, cases, model, problem, handover=handover, horizon_factor=horizon_factor,
        handover_horizon=handover_horizon, method=method, rtol=rtol, atol=atol, step_size=step_size,
        c_succ=c_succ, reach_tol=reach_tol, n_grid=n_grid, nmse_points=nmse_points,
        batch_size=batch_size, keep_rollouts=n_plot, keep_failures=n_plot, progress=progress, on_batch=save,
        failures=failures)
    save(table)
    summary = M.summarize(table)
    summary["settings"] = {
        "policy": policy if isinstance(policy, str) else type(policy).__name__,
        "testset": str(testset), "system": system_spec(model), "problem": problem.to_dict(),
        "handover": handover,
        "handover_settings": None if resolved.handover is None else resolved.handover.to_dict(),
        "c_succ": c_succ, "reach_tol": reach_tol,
        "horizon_factor": horizon_factor, "handover_horizon": handover_horizon, "method": method,
        "rtol": rtol, "atol": atol, "step_size": step_size, "n_grid": n_grid,
        "nmse_points": nmse_points, "label": label, "n_cases": len(cases), "attempt": attempt, "budget": budget,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False, default=float))
    plots.plot_fig2({label: table}, out / "fig2_evaluation.png")
    plots.plot_fig3({label: table}, out / "fig3_evaluation.png")
    if failures:
        plots.plot_failures(failures, model, out / "failures_vs_reference.png")
    if rollouts:
        plots.plot_joint_space(rollouts, model, out / "trajectories_joint_space.png")
        if hasattr(model, "end_effector"):
            plots.plot_tip_path(rollouts, model, out / "tip_path_cartesian.png")
    return summary
