"""Many solves at once through a pluggable executor: ``serial``, ``process`` (default) or ``ray``.

CasADi objects do not pickle, so every worker rebuilds the solver once from a
:class:`~torchtraj.ocp.collocation.SolverSpec` (plain data).  Results come back in
input order; an exception in a worker, or a worker that dies, makes that item a
failed :class:`Trajectory` (``status`` says what happened), never the whole batch.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Protocol

import numpy as np
from tqdm.auto import tqdm

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.ocp.collocation import DirectCollocation, SolverSpec
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.systems import make_system

ResultCallback = Callable[[int, Trajectory], None]


class Executor(Protocol):
    """Runs ``solve(starts[i])`` for all ``i`` and calls ``on_result(i, traj)`` as each finishes."""

    def run(self, spec: SolverSpec, starts: np.ndarray, on_result: ResultCallback,
            local_solver: DirectCollocation | None = None) -> None: ...


def _solve_safely(solver: DirectCollocation, x_start: np.ndarray) -> Trajectory:
    try:
        traj = solver.solve(x_start)
    except Exception as exc:  # noqa: BLE001 - a worker's failure is that item's failure
        return Trajectory.failed(x_start, solver.system.n_u, f"worker error: {exc!r}\n{traceback.format_exc()}",
                                 solver.method, solver.settings, solver.degree)
    return dataclasses.replace(traj, solver_state=None)  # keep results small


def _failed_item(spec: SolverSpec, x_start: np.ndarray, reason: str) -> Trajectory:
    n_u = make_system(spec.system, **spec.system_config).n_u
    return Trajectory.failed(x_start, n_u, reason, spec.method, {"spec": spec.to_dict()}, spec.degree)


class SerialExecutor:
    """One solve after another in this process (reuses ``local_solver`` when given)."""

    def run(self, spec, starts, on_result, local_solver=None):
        solver = local_solver or spec.build()
        for i, x in enumerate(starts):
            on_result(i, _solve_safely(solver, x))


_WORKER_SOLVER: DirectCollocation | None = None


def _init_worker(spec_dict: dict) -> None:
    global _WORKER_SOLVER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER_SOLVER = SolverSpec(**spec_dict).build()


def _worker_solve(index: int, x_start: np.ndarray) -> tuple[int, Trajectory]:
    return index, _solve_safely(_WORKER_SOLVER, x_start)


class ProcessExecutor:
    """A local process pool (``workers`` processes, default: CPU count), solver built once per worker.

    At most ``workers`` items are in flight.  If a worker process dies, the items that
    were in flight are retried one at a time in a fresh single-process pool, so only
    the item that kills its worker fails ("worker process died"); the rest go on.
    """

    def __init__(self, workers: int | None = None, start_method: str = "spawn"):
        self.workers = int(workers or os.cpu_count() or 1)
        self.start_method = start_method

    def _pool(self, spec: SolverSpec, workers: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(self.start_method),
                                   initializer=_init_worker, initargs=(spec.to_dict(),))

    def run(self, spec, starts, on_result, local_solver=None):
        queue = list(range(len(starts)))
        while queue:
            suspects = self._run_pool(spec, starts, queue, on_result)
            for i in suspects:  # isolate the items that were in flight when a worker died
                with self._pool(spec, 1) as pool:
                    try:
                        _, traj = pool.submit(_worker_solve, i, starts[i]).result()
                    except Exception as exc:  # noqa: BLE001 - this item kills its worker
                        traj = _failed_item(spec, starts[i], f"worker process died: {exc!r}")
                on_result(i, traj)

    def _run_pool(self, spec, starts, queue: list[int], on_result) -> list[int]:
        """Run ``queue`` (consumed in place) until done or a worker dies; returns the in-flight items then."""
        with self._pool(spec, self.workers) as pool:
            running = {}
            while queue or running:
                while queue and len(running) < self.workers:
                    i = queue.pop(0)
                    running[pool.submit(_worker_solve, i, starts[i])] = i
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    if isinstance(future.exception(), BrokenProcessPool):
                        return sorted(running.values())
                    i = running.pop(future)
                    try:
                        _, traj = future.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
                        traj = _failed_item(spec, starts[i], f"worker failed: {exc!r}")
                    on_result(i, traj)
        return []


class RayExecutor:
    """Ray actors (``workers`` of them), each holding one solver; needs ``pip install torchtraj[ray]``.

    Connects to ``address`` (default: a running instance, else a new local one with
    ``workers`` CPUs, shut down again afterwards).
    """

    def __init__(self, workers: int | None = None, address: str | None = None):
        self.workers = int(workers or os.cpu_count() or 1)
        self.address = address

    def run(self, spec, starts, on_result, local_solver=None):
        try:
            import ray
        except ImportError as exc:
            raise ConfigError("executor 'ray' needs Ray: pip install 'torchtraj[ray]'") from exc
        started = not ray.is_initialized()
        if started:
            kwargs = {"address": self.address} if self.address else {"num_cpus": self.workers}
            ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
        try:
            actor_cls = ray.remote(num_cpus=1)(_RayWorker)
            spec_dict = spec.to_dict()
            actors = [actor_cls.remote(spec_dict) for _ in range(min(self.workers, len(starts)))]
            queue = list(range(len(starts)))
            running = {}
            for actor in actors:
                if queue:
                    i = queue.pop(0)
                    running[actor.solve.remote(i, starts[i])] = (i, actor)
            while running:
                ready, _ = ray.wait(list(running), num_returns=1)
                i, actor = running.pop(ready[0])
                try:
                    _, traj = ray.get(ready[0])
                except Exception as exc:  # noqa: BLE001 - task or actor failure
                    traj = _failed_item(spec, starts[i], f"ray worker failed: {exc!r}")
                    if isinstance(exc, ray.exceptions.RayActorError):
                        actor = actor_cls.remote(spec_dict)
                on_result(i, traj)
                if queue:
                    j = queue.pop(0)
                    running[actor.solve.remote(j, starts[j])] = (j, actor)
        finally:
            if started:
                ray.shutdown()


class _RayWorker:
    def __init__(self, spec_dict: dict):
        self.solver = SolverSpec(**spec_dict).build()

    def solve(self, index: int, x_start: np.ndarray) -> tuple[int, Trajectory]:
        return index, _solve_safely(self.solver, x_start)


def make_executor(name: str, workers: int | None = None) -> Executor:
    """``"serial"``, ``"process"`` or ``"ray"`` (config value ``executor:``)."""
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "ray":
        return RayExecutor(workers)
    raise ConfigError(f"unknown executor {name!r}; choose 'serial', 'process' or 'ray'")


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
    n_x = make_system(spec.system, **spec.system_config).n_x
    if starts.ndim != 2 or starts.shape[1] != n_x:
        raise ShapeError(f"starts: expected shape (B, {n_x}), got {starts.shape}")
    runner = make_executor(executor, workers) if isinstance(executor, str) else executor
    results: list[Trajectory | None] = [None] * len(starts)
    with tqdm(total=len(starts), disable=not progress, desc=desc) as bar:
        def collect(i: int, traj: Trajectory) -> None:
            results[i] = traj
            if on_result is not None:
                on_result(i, traj)
            bar.update(1)
            bar.set_postfix(failed=sum(r is not None and not r.success for r in results))

        if len(starts):
            runner.run(spec, starts, collect, local_solver=local_solver)
    return results
