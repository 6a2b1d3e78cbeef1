"""Run any picklable task over many items: ``serial``, ``process`` (default) or ``ray`` executors.

    def task(state, item): ...                  # module-level; ``state = init(*init_args)`` per worker
    results = run_tasks(task, items, executor="process", init=build_state, init_args=(config,))

``task(item) -> result`` (or ``task(state, item)`` when ``init`` is given: the expensive
state, e.g. an IPOPT solver, is built once per worker) must be a module-level function,
and items, results, ``init`` and ``init_args`` must pickle.  Results come back through
``on_result(i, result)`` in this process as each item finishes; :func:`run_tasks`
returns them in input order.  An exception in a task, a result that cannot be sent
back, or a worker process that dies makes *that item* a failure: the executor calls
``on_failure(i, item, reason) -> result`` (default: a :class:`TaskFailure`) and goes on
with the others.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol, Union

from tqdm.auto import tqdm

from torchtraj.errors import ConfigError
from torchtraj.runtime import configure_threads, end_with_parent

Task = Callable[..., Any]
ResultCallback = Callable[[int, Any], None]
FailureHook = Callable[[int, Any, str], Any]

__all__ = ["Executor", "ExecutorSpec", "ProcessExecutor", "RayExecutor", "SerialExecutor", "TaskFailure",
           "make_executor", "run_tasks"]


@dataclass(frozen=True)
class TaskFailure:
    """The default result of an item whose task raised or whose worker died; ``reason`` says which."""

    index: int
    reason: str


def default_failure(index: int, item: Any, reason: str) -> TaskFailure:
    return TaskFailure(index, reason)


class Executor(Protocol):
    """Runs ``task`` on every item and calls ``on_result(i, result)`` as each one finishes."""

    def map(self, task: Task, items: Sequence, on_result: ResultCallback, *, init: Callable | None = None,
            init_args: tuple = (), on_failure: FailureHook = default_failure) -> None: ...


class _Error:
    """A task's exception, carried back from the worker as plain text."""

    def __init__(self, reason: str):
        self.reason = reason


def _call(task: Task, state: Any, has_state: bool, item: Any) -> Any:
    try:
        return task(state, item) if has_state else task(item)
    except Exception as exc:  # noqa: BLE001 - a task's exception is that item's failure
        return _Error(f"worker error: {exc!r}\n{traceback.format_exc()}")


def _deliver(i: int, item: Any, value: Any, on_result: ResultCallback, on_failure: FailureHook) -> None:
    on_result(i, on_failure(i, item, value.reason) if isinstance(value, _Error) else value)


class SerialExecutor:
    """One item after another in this process (``init`` and ``task`` need not pickle here)."""

    def map(self, task, items, on_result, *, init=None, init_args=(), on_failure=default_failure):
        state = init(*init_args) if init is not None else None
        for i, item in enumerate(items):
            _deliver(i, item, _call(task, state, init is not None, item), on_result, on_failure)


_WORKER_STATE: Any = None


def _init_process(payload: bytes, parent: int | None = None) -> None:
    """Worker initialiser: the worker ends with ``parent`` (the pool's creator, or the process that
    started it), then thread settings, then ``init(*init_args)``.

    ``init`` and ``init_args`` arrive pickled, so that unpickling them (which may import torch)
    happens after :func:`~torchtraj.runtime.configure_threads` has set the OpenMP variables."""
    global _WORKER_STATE
    end_with_parent(parent)  # a killed main process (SIGKILL: no clean-up runs) leaves no worker behind
    configure_threads(num_threads=1)
    init, init_args = pickle.loads(payload)
    _WORKER_STATE = init(*init_args) if init is not None else None


def _process_call(task: Task, has_state: bool, item: Any) -> Any:
    return _call(task, _WORKER_STATE, has_state, item)


class ProcessExecutor:
    """A local process pool (``workers`` processes, default: CPU count), ``init`` run once per worker.

    At most ``workers`` items are in flight.  If a worker process dies, the items that
    were in flight are retried one at a time in a fresh single-process pool, so only
    the item that kills its worker fails ("worker process died"); the rest go on.
    """

    def __init__(self, workers: int | None = None, start_method: str = "spawn"):
        self.workers = int(workers or os.cpu_count() or 1)
        self.start_method = start_method

    def _pool(self, workers: int, init, init_args) -> ProcessPoolExecutor:
        payload = pickle.dumps((init, tuple(init_args)))
        context = mp.get_context(self.start_method)
        # spawn and fork start each worker from this process; a forkserver's workers are its children
        parent = os.getpid() if context.get_start_method() in ("spawn", "fork") else None
        return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_process,
                                   initargs=(payload, parent))

    def map(self, task, items, on_result, *, init=None, init_args=(), on_failure=default_failure):
        items = list(items)
        queue = list(range(len(items)))
        call = (task, init is not None)
        while queue:
            suspects = self._run_pool(call, items, queue, on_result, on_failure, init, init_args)
            for i in suspects:  # isolate the items that were in flight when a worker died
                with self._pool(1, init, init_args) as pool:
                    try:
                        value = pool.submit(_process_call, *call, items[i]).result()
                    except Exception as exc:  # noqa: BLE001 - this item kills its worker
                        value = _Error(f"worker process died: {exc!r}")
                _deliver(i, items[i], value, on_result, on_failure)

    def _run_pool(self, call, items, queue: list[int], on_result, on_failure, init, init_args) -> list[int]:
        """Run ``queue`` (consumed in place) until done or a worker dies; returns the in-flight items then."""
        with self._pool(self.workers, init, init_args) as pool:
            running = {}
            while queue or running:
                while queue and len(running) < self.workers:
                    i = queue.pop(0)
                    running[pool.submit(_process_call, *call, items[i])] = i
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    if isinstance(future.exception(), BrokenProcessPool):
                        return sorted(running.values())
                    i = running.pop(future)
                    try:
                        value = future.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
                        value = _Error(f"worker failed: {exc!r}")
                    _deliver(i, items[i], value, on_result, on_failure)
        return []


class _RayWorker:
    def __init__(self, init: Callable | None, init_args: tuple):
        configure_threads(num_threads=1)
        self.state = init(*init_args) if init is not None else None
        self.has_state = init is not None

    def run(self, task: Task, item: Any) -> Any:
        return _call(task, self.state, self.has_state, item)


class RayExecutor:
    """Ray actors (``workers`` of them), each running ``init`` once; needs ``pip install torchtraj[ray]``.

    Uses the Ray instance this process has initialised, else connects to ``address`` (``"auto"``,
    ``"HEAD:6379"`` or ``"ray://HEAD:10001"``; default: ``$RAY_ADDRESS``) and disconnects afterwards;
    with neither, it starts a private local instance of ``workers`` CPUs and shuts it down again.
    ``runtime_env`` is Ray's runtime environment of the actors (e.g. ``{"env_vars": {"PYTHONPATH":
    "/shared/mycode"}}`` for a system of one's own module): the job's when this executor connects
    (a local ``working_dir`` or ``py_modules`` folder is uploaded), else each actor's (then Ray takes
    only URIs for those two); docs/ray_cluster.md.  An actor that dies fails its item and is replaced.
    """

    def __init__(self, workers: int | None = None, address: str | None = None, runtime_env: dict | None = None):
        self.workers = int(workers or os.cpu_count() or 1)
        self.address = address
        self.runtime_env = dict(runtime_env) if runtime_env else None

    def map(self, task, items, on_result, *, init=None, init_args=(), on_failure=default_failure):
        try:
            import ray
        except ImportError as exc:
            raise ConfigError("executor 'ray' needs Ray: pip install 'torchtraj[ray]'") from exc
        items = list(items)
        started = not ray.is_initialized()
        if started:
            address = self.address or os.environ.get("RAY_ADDRESS") or None
            # no address: a private local instance, even beside a cluster that `ray start` runs here
            kwargs = {"address": address} if address else {"address": "local", "num_cpus": self.workers}
            if self.runtime_env:  # the job's environment: local folders (working_dir, py_modules) are uploaded
                kwargs["runtime_env"] = self.runtime_env
            ray.init(include_dashboard=False, log_to_driver=False, **kwargs)
        try:
            actor_cls = ray.remote(num_cpus=1, max_restarts=0)(_RayWorker)
            if self.runtime_env and not started:  # an instance of someone else's: the actors' environment
                actor_cls = actor_cls.options(runtime_env=self.runtime_env)
            init_args = tuple(init_args)
            task_ref = ray.put(task)
            actors = [actor_cls.remote(init, init_args) for _ in range(min(self.workers, len(items)))]
            queue = list(range(len(items)))
            running = {}
            for actor in actors:
                if queue:
                    i = queue.pop(0)
                    running[actor.run.remote(task_ref, items[i])] = (i, actor)
            while running:
                ready, _ = ray.wait(list(running), num_returns=1)
                i, actor = running.pop(ready[0])
                try:
                    value = ray.get(ready[0])
                except ray.exceptions.RayActorError as exc:
                    value = _Error(f"worker process died: {exc!r}")
                    actor = actor_cls.remote(init, init_args)
                except Exception as exc:  # noqa: BLE001 - e.g. a result that does not deserialise
                    value = _Error(f"ray worker failed: {exc!r}")
                _deliver(i, items[i], value, on_result, on_failure)
                if queue:
                    j = queue.pop(0)
                    running[actor.run.remote(task_ref, items[j])] = (j, actor)
        finally:
            if started:
                ray.shutdown()


#: what a config may give as ``executor``: a name, or an executor with ``class_path``/``init_args``
#: (e.g. ``{class_path: torchtraj.parallel.RayExecutor, init_args: {address: "ray://head:10001"}}``)
ExecutorSpec = Union[str, SerialExecutor, ProcessExecutor, RayExecutor]  # noqa: UP007 - jsonargparse reads it


def make_executor(name: ExecutorSpec, workers: int | None = None) -> Executor:
    """``"serial"``, ``"process"`` or ``"ray"`` (config value ``executor:``), or an executor instance as is."""
    if not isinstance(name, str):
        return name
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(workers)
    if name == "ray":
        return RayExecutor(workers)
    raise ConfigError(f"unknown executor {name!r}; choose 'serial', 'process' or 'ray'")


def run_tasks(task: Task, items: Sequence, executor: str | Executor = "process", workers: int | None = None, *,
              init: Callable | None = None, init_args: tuple = (), on_failure: FailureHook = default_failure,
              on_result: ResultCallback | None = None, progress: bool = False, desc: str = "tasks",
              is_failure: Callable[[Any], bool] | None = None) -> list:
    """``[task(item) for item in items]`` (or ``task(state, item)``) through ``executor``, in input order.

    ``on_result(i, result)`` is called in this process as each item finishes (e.g. to
    store it), failures included; ``progress`` shows a tqdm bar whose postfix counts
    the results for which ``is_failure(result)`` holds (default: :class:`TaskFailure`).
    """
    items = list(items)
    runner = make_executor(executor, workers) if isinstance(executor, str) else executor
    is_failure = is_failure or (lambda r: isinstance(r, TaskFailure))
    results: list = [None] * len(items)
    done = [False] * len(items)
    failed = 0
    with tqdm(total=len(items), disable=not progress, desc=desc) as bar:
        def collect(i: int, result: Any) -> None:
            nonlocal failed
            results[i], done[i] = result, True
            failed += bool(is_failure(result))
            if on_result is not None:
                on_result(i, result)
            bar.update(1)
            bar.set_postfix(failed=failed)

        if items:
            runner.map(task, items, collect, init=init, init_args=init_args, on_failure=on_failure)
    if not all(done):
        missing = [i for i, d in enumerate(done) if not d]
        raise RuntimeError(f"executor {type(runner).__name__} returned no result for items {missing[:10]}")
    return results
