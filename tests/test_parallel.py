"""Generic executors: any picklable task, results in input order, per-item failures (raise, worker death)."""

import os

import pytest

from torchtraj.errors import ConfigError
from torchtraj.parallel import ProcessExecutor, RayExecutor, SerialExecutor, TaskFailure, make_executor, run_tasks

ITEMS = [3, 1, 4, 1, 5, 9, 2, 6]
RAISES, DIES = 4, 9  # items that raise in the task / kill their worker process


def _square(item: int) -> int:
    if item == RAISES:
        raise ValueError(f"item {item} is cursed")
    if item == DIES:
        os._exit(7)
    return item * item


def _offset_task(state: dict, item: int) -> tuple[int, int, int]:
    """Uses the per-worker state; returns (item + offset, worker pid, init count in that worker)."""
    if item == RAISES:
        raise ValueError("cursed with state")
    if item == DIES:
        os._exit(7)
    state["calls"] += 1
    return item + state["offset"], os.getpid(), state["inits"]


_INITS = {"n": 0}


def _make_state(offset: int) -> dict:
    _INITS["n"] += 1
    return {"offset": offset, "calls": 0, "inits": _INITS["n"]}


def _failure_marker(i, item, reason):
    return ("failed", i, item, reason)


def _check_plain(results, executor_name):
    assert len(results) == len(ITEMS)
    for i, (item, result) in enumerate(zip(ITEMS, results)):
        if item == RAISES:
            assert isinstance(result, TaskFailure) and result.index == i
            assert "ValueError" in result.reason and "item 4 is cursed" in result.reason
        elif item == DIES and executor_name != "serial":
            assert isinstance(result, TaskFailure) and result.index == i
            assert "worker process died" in result.reason
        else:
            assert result == item * item


def test_serial_runs_in_order_and_turns_exceptions_into_failures():
    seen = []
    items = [x for x in ITEMS if x != DIES]  # os._exit would end the test process itself
    results = run_tasks(_square, items, "serial", on_result=lambda i, r: seen.append(i))
    assert seen == list(range(len(items)))
    assert [r for r in results if not isinstance(r, TaskFailure)] == [x * x for x in items if x != RAISES]
    assert isinstance(results[items.index(RAISES)], TaskFailure)


def test_serial_initializer_runs_once_and_need_not_pickle():
    state = {"offset": 100, "calls": 0, "inits": 1}
    results = run_tasks(_offset_task, [1, 2, 3], SerialExecutor(), init=lambda: state)
    assert [r[0] for r in results] == [101, 102, 103] and state["calls"] == 3


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_forked_process_pool_order_and_per_item_failures():
    seen = []
    results = run_tasks(_square, ITEMS, ProcessExecutor(workers=2, start_method="fork"),
                        on_result=lambda i, r: seen.append(i))
    assert sorted(seen) == list(range(len(ITEMS)))
    _check_plain(results, "process")


def test_spawned_pool_state_is_built_once_per_worker_and_failure_hook_is_used():
    results = run_tasks(_offset_task, ITEMS, ProcessExecutor(workers=2), init=_make_state, init_args=(10,),
                        on_failure=_failure_marker)
    for i, (item, result) in enumerate(zip(ITEMS, results)):
        if item in (RAISES, DIES):
            assert result[:3] == ("failed", i, item)
            assert ("cursed with state" if item == RAISES else "worker process died") in result[3]
        else:
            value, pid, inits = result
            assert value == item + 10 and pid != os.getpid()
            assert inits == 1  # every worker ran the initializer exactly once
    assert _INITS["n"] == 0  # and never in this process


def test_unknown_executor_and_empty_input():
    with pytest.raises(ConfigError, match="executor"):
        make_executor("dask")
    assert run_tasks(_square, [], "process") == []


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'torchtraj[ray]'; CI installs it)")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_order_state_and_per_item_failures(ray_instance):
    results = run_tasks(_offset_task, ITEMS, RayExecutor(workers=2), init=_make_state, init_args=(10,),
                        on_failure=_failure_marker)
    for i, (item, result) in enumerate(zip(ITEMS, results)):
        if item in (RAISES, DIES):
            assert result[:3] == ("failed", i, item)
            assert ("cursed with state" if item == RAISES else "worker process died") in result[3]
        else:
            assert result[0] == item + 10 and result[2] == 1
    assert ray_instance.is_initialized()  # the executor leaves an instance it did not start running


def _environment(item: str) -> str | None:
    return os.environ.get(item)


def test_ray_runtime_env_reaches_the_actors(ray_instance):
    """On an instance it did not start, the executor gives each actor the runtime environment
    (the job's when it connects itself: tests/test_study.py's Ray study)."""
    executor = RayExecutor(workers=2, runtime_env={"env_vars": {"TORCHTRAJ_RAY_PROBE": "shared"}})
    assert run_tasks(_environment, ["TORCHTRAJ_RAY_PROBE"] * 3, executor) == ["shared"] * 3
    assert run_tasks(_environment, ["TORCHTRAJ_RAY_PROBE"], RayExecutor(workers=1)) == [None]
