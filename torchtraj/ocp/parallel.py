"""Many OCP solves at once through the generic executors of :mod:`torchtraj.parallel`.

CasADi objects do not pickle, so every worker rebuilds the solver once from a
:class:`~torchtraj.ocp.collocation.SolverSpec` (plain data).  Results come back in
input order; an exception in a worker, or a worker that dies, makes that item a
failed :class:`Trajectory` (``status`` says what happened), never the whole batch.
"""

from __future__ import annotations

import dataclasses
import traceback
from collections.abc import Callable

import numpy as np

from torchtraj.errors import ShapeError
from torchtraj.ocp.collocation import DirectCollocation, SolverSpec
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.parallel import Executor, ProcessExecutor, RayExecutor, SerialExecutor, make_executor, run_tasks
from torchtraj.systems import make_system

ResultCallback = Callable[[int, Trajectory], None]

__all__ = ["Executor", "ProcessExecutor", "RayExecutor", "SerialExecutor", "make_executor", "solve_many"]


def _build_solver(spec_dict: dict) -> DirectCollocation:
    """Per-worker initializer: the solver, built once."""
    return SolverSpec(**spec_dict).build()


def _local_solver(solver: DirectCollocation) -> DirectCollocation:
    """Initializer for the serial executor: reuse the caller's solver."""
    return solver


def _solve_safely(solver: DirectCollocation, x_start: np.ndarray) -> Trajectory:
    """The task: one solve; an exception becomes a failed trajectory with the solver's settings."""
    try:
        traj = solver.solve(x_start)
    except Exception as exc:  # noqa: BLE001 - a worker's failure is that item's failure
        return Trajectory.failed(x_start, solver.system.n_u, f"worker error: {exc!r}\n{traceback.format_exc()}",
                                 solver.method, solver.settings, solver.degree)
    return dataclasses.replace(traj, solver_state=None)  # keep results small


def solve_many(spec: SolverSpec | DirectCollocation, starts, executor: str | Executor = "process",
               workers: int | None = None, progress: bool = False, on_result: ResultCallback | None = None,
               local_solver: DirectCollocation | None = None, desc: str = "trajectories") -> list[Trajectory]:
    """Solve from every row of ``starts (B, n_x)``; returns ``B`` trajectories in input order.

    ``on_result(i, traj)`` is called in this process as each one finishes (e.g. to
    store it); ``progress`` shows a tqdm bar.  Warm-start state is dropped from the
    results (``solver_state=None``) to keep transfers small.
    """
    if isinstance(spec, DirectCollocation):
        spec, local_solver = spec.spec(), local_solver or spec
    starts = np.asarray(starts, dtype=np.float64)
    model = make_system(spec.system, **spec.system_config)
    if starts.ndim != 2 or starts.shape[1] != model.n_x:
        raise ShapeError(f"starts: expected shape (B, {model.n_x}), got {starts.shape}")
    runner = make_executor(executor, workers) if isinstance(executor, str) else executor
    if isinstance(runner, SerialExecutor) and local_solver is not None:
        init, init_args = _local_solver, (local_solver,)
    else:
        init, init_args = _build_solver, (spec.to_dict(),)
    def failed(i: int, x_start: np.ndarray, reason: str) -> Trajectory:
        return Trajectory.failed(x_start, model.n_u, reason, spec.method, {"spec": spec.to_dict()}, spec.degree)

    return run_tasks(_solve_safely, list(starts), runner, init=init, init_args=init_args, on_failure=failed,
                     on_result=on_result, progress=progress, desc=desc, is_failure=lambda t: not t.success)
