"""The ceiling of learning from optimal trajectories: model-predictive control that re-solves
the OCP at a fixed rate from the simulated state.

Every ``period`` seconds the point-to-point OCP is solved from the current state (warm-started
from the previous solution) and its optimal control is applied open loop until the next sample;
the plant is the same batched Dormand-Prince simulation (state box widened by 5 percent) that
evaluates learned policies.  The measured state is clipped into the closed state box before each
solve: integration round-off a hair past an active velocity bound otherwise makes the OCP
infeasible.  What MPC reaches from a start is what a perfect approximator of the optimal
feedback could reach; the gap to a learned policy is approximation, not physics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchtraj.errors import ConfigError
from torchtraj.evaluation import metrics as M
from torchtraj.simulation import CallablePolicy, simulate


@dataclass(frozen=True)
class MPCResult:
    """One MPC rollout: ``t (K,)``, ``x (K, n_x)`` at the sample times, how it ended and the metrics
    of the paper's evaluation (closest distance, success ``d < c_succ`` without a failure event)."""

    t: np.ndarray
    x: np.ndarray
    event: str
    final_distance: float
    end_time: float
    success: bool
    reached: bool
    solves: int
    failed_solves: int


def mpc_rollout(system, problem, solver, x_start, *, period: float = 0.02, horizon: float = 1.5,
                reach_tol: float = M.REACH_TOL, c_succ: float = M.C_SUCC, rtol: float = 1e-8,
                atol: float = 1e-9, box_widening: float = 0.05, warm_start=None) -> MPCResult:
    """Simulate MPC from ``x_start (n_x,)`` for at most ``horizon`` seconds (see the module doc).

    ``solver``: a :class:`~torchtraj.ocp.DirectCollocation` for ``problem``.  A failed solve keeps
    applying the previous solution's control (shifted in time); the run ends at the goal ball
    ``reach_tol``, on leaving the widened state box, on a numerical failure of the simulation
    (``step_size_underflow``, ``non_finite``, ``max_steps``: no success), or at the horizon.
    """
    if not (period > 0 and horizon > 0):
        raise ConfigError(f"need period > 0 and horizon > 0, got {period}, {horizon}")
    x = np.asarray(x_start, dtype=np.float64)
    goal = np.asarray(problem.x_goal, dtype=np.float64)
    box = problem.state_box
    plan, plan_start = warm_start, 0.0
    t, ts, xs = 0.0, [0.0], [x.copy()]
    event, solves, failed = "horizon", 0, 0
    while t < horizon - 1e-12:
        traj = solver.solve(box.clip(x), warm_start=plan)
        solves += 1
        if traj.success:
            plan, plan_start = traj, t
        else:
            failed += 1
            if plan is None:
                event = "solve_failed"
                break
        dt = min(period, horizon - t)
        offset = t - plan_start
        t_f = float(plan.final_time)

        def control(tt, xx, plan=plan, offset=offset, t_f=t_f):
            local = np.clip(tt.cpu().numpy() + offset, 0.0, t_f)
            return torch.as_tensor(plan.control_at(local), dtype=xx.dtype).reshape(xx.shape[0], -1)

        res = simulate(system, CallablePolicy(control, system.n_u, problem.control_box),
                       torch.as_tensor(x[None]), dt, rtol=rtol, atol=atol, state_box=box,
                       box_widening=box_widening, goal=goal, reach_tol=reach_tol)
        x = res.x_final[0].numpy()
        t += float(res.event_time[0])
        ts.append(t)
        xs.append(x.copy())
        if res.event[0] != "horizon":  # the goal, the box or a numerical failure ends the run
            event = res.event[0]
            break
    xs_arr = np.stack(xs)
    d = np.linalg.norm(xs_arr - goal, axis=1)
    k = int(np.argmin(d))
    failed_run = event not in ("horizon", "reached_goal")
    return MPCResult(np.asarray(ts), xs_arr, event, float(d[k]), float(ts[k]),
                     bool(d[k] < c_succ) and not failed_run, bool(d[k] < reach_tol * (1 + 1e-9)) and not failed_run,
                     solves, failed)


def mpc_ceiling(system, problem, solver, starts, references=None, **kw) -> list[MPCResult]:
    """:func:`mpc_rollout` from each of ``starts (S, n_x)``; the first solve of each is
    warm-started from ``references[i]`` (e.g. the test set's optimal trajectory) if given."""
    starts = np.asarray(starts, dtype=np.float64)
    refs = list(references) if references is not None else [None] * len(starts)
    if len(refs) != len(starts):
        raise ConfigError(f"{len(starts)} starts but {len(refs)} references")
    return [mpc_rollout(system, problem, solver, x, warm_start=ref, **kw) for x, ref in zip(starts, refs)]


def summarize_ceiling(results: list[MPCResult]) -> dict:
    """Counts and medians of a list of :class:`MPCResult` (successes, reached, left the box, ...)."""
    n = len(results)
    if n == 0:
        raise ConfigError("no MPC results to summarise")
    return {"n": n, "successes": sum(r.success for r in results), "reached": sum(r.reached for r in results),
            "left_box": sum(r.event == "left_box" for r in results),
            "median_final_distance": float(np.median([r.final_distance for r in results])),
            "median_end_time": float(np.median([r.end_time for r in results])),
            "failed_solves": sum(r.failed_solves for r in results), "solves": sum(r.solves for r in results),
            "events": {e: sum(r.event == e for r in results) for e in sorted({r.event for r in results})},
            "max_final_distance": float(max(r.final_distance for r in results))}
