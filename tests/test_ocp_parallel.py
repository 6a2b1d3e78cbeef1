"""solve_many: process pool and Ray give the serial results, in order; failures stay per item."""

import importlib.util
import os

import numpy as np
import pytest

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.ocp import DirectCollocation, solve_many
from torchtraj.ocp.parallel import ProcessExecutor, RayExecutor
from torchtraj.systems import DoubleIntegrator

STARTS = np.array([[1.0, 0.0], [0.5, 0.2], [-1.0, 0.3], [9.0, 0.0], [0.2, -0.1], [-0.4, -0.6]])


@pytest.fixture(scope="module")
def solver():
    return DirectCollocation(DoubleIntegrator(), method="hermite_simpson", intervals=12)


@pytest.fixture(scope="module")
def serial(solver):
    return solve_many(solver, STARTS, executor="serial")


def _same(a, b):
    assert a.success == b.success and a.status == b.status
    np.testing.assert_array_equal(a.x_start, b.x_start)
    if a.success:
        assert a.cost == pytest.approx(b.cost, rel=1e-10)
        np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(a.costate, b.costate, rtol=1e-8, atol=1e-9)


def test_serial_results_match_single_solves(solver, serial):
    assert len(serial) == len(STARTS)
    for x, traj in zip(STARTS, serial):
        _same(traj, solver.solve(x))
    assert [t.success for t in serial] == [True, True, True, False, True, True]


@pytest.fixture(scope="module")
def pooled(solver):
    seen = []
    results = solve_many(solver, STARTS, executor="process", workers=2, on_result=lambda i, t: seen.append(i))
    assert sorted(seen) == list(range(len(STARTS)))
    return results


def test_process_pool_equals_serial_in_input_order(pooled, serial):
    for a, b in zip(pooled, serial):
        _same(a, b)


def test_module_level_solve_many_from_a_spec(solver, serial):
    results = solve_many(solver.spec(), STARTS[:3], executor="serial")
    for a, b in zip(results, serial[:3]):
        _same(a, b)


def _explosive_solve(original):
    def solve(self, x_start=None, warm_start=None):
        x = np.asarray(x_start)
        if x[0] == 0.5:
            raise RuntimeError("boom in a worker")
        if x[0] == -1.0:
            os._exit(3)  # the worker process dies
        return original(self, x_start, warm_start)
    return solve


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_a_worker_failure_is_that_items_failure(solver, serial, monkeypatch):
    monkeypatch.setattr(DirectCollocation, "solve", _explosive_solve(DirectCollocation.solve))
    results = solve_many(solver.spec(), STARTS, executor=ProcessExecutor(workers=2, start_method="fork"))
    assert not results[1].success and "boom in a worker" in results[1].status
    assert not results[2].success and "worker process died" in results[2].status
    for i in (0, 3, 4, 5):
        _same(results[i], serial[i])


def test_bad_batches_raise(solver):
    with pytest.raises(ShapeError, match="starts"):
        solve_many(solver, np.zeros((3, 5)), executor="serial")
    with pytest.raises(ConfigError, match="executor"):
        solve_many(solver, STARTS, executor="dask")
    assert solve_many(solver, np.zeros((0, 2)), executor="serial") == []


@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="Ray is not installed (pip install 'torchtraj[ray]'; CI installs it)")
def test_ray_executor_equals_process_pool(solver, pooled):
    results = solve_many(solver.spec(), STARTS, executor=RayExecutor(workers=2))
    for a, b in zip(results, pooled):
        _same(a, b)
