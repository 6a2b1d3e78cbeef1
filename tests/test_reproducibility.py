"""Runs store the same data whatever the process's thread setting (the loop pins its threads),
and the GP pipeline has a real seed: scrambled Halton directions differ between seeds."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from torchtraj.box import Box
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.strategies import HaltonStrategy, StrategyContext, UniformBallStrategy
from torchtraj.threads import pinned_threads

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import sys, torch
torch.set_num_threads(int(sys.argv[2]))
from approximators import ExactGP
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.strategies import HaltonStrategy, SimulationStrategy
from torchtraj.systems import ManutecR3
loop = LearningLoop(ManutecR3(), ExactGP(lengthscale_lower=0.5, max_iter=60, warm_max_iter=20),
                    [SimulationStrategy(grid_points=60), HaltonStrategy(scramble=True)], sys.argv[1],
                    solver=HermiteSimpson(intervals=20), budget=4, points_per_trajectory=20,
                    progress=False, logger="none", seed=3)
result = loop.run()
print(result.successes)
"""


def _run(run_dir: Path, threads: int) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OPENBLAS_NUM_THREADS": str(threads),
           "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", SCRIPT, str(run_dir), str(threads)], check=True, env=env,
                   cwd=ROOT, timeout=600, capture_output=True)


def test_a_short_manutec_run_stores_the_same_dataset_under_1_and_2_threads(tmp_path):
    _run(tmp_path / "one", 1)
    _run(tmp_path / "two", 2)
    a, b = TrajectoryStore(tmp_path / "one" / "trajectories"), TrajectoryStore(tmp_path / "two" / "trajectories")
    assert a.keys() == b.keys() and len(a.keys()) >= 4
    for key in a.keys():
        ta, tb = a.read(key), b.read(key)
        assert ta.success == tb.success
        np.testing.assert_allclose(ta.x_start, tb.x_start, rtol=0, atol=1e-6)
        np.testing.assert_allclose(ta.x, tb.x, rtol=0, atol=1e-6)
        np.testing.assert_allclose(ta.u, tb.u, rtol=0, atol=1e-6)
    strategies = [[a.meta(k)["strategy"] for k in a.keys()], [b.meta(k)["strategy"] for k in b.keys()]]
    assert strategies[0] == strategies[1] and "halton" in strategies[0]


def test_pinned_threads_sets_and_restores_the_thread_count():
    before = torch.get_num_threads()
    with pinned_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with pinned_threads(None):
        assert torch.get_num_threads() == before


def _ctx(seed: int) -> StrategyContext:
    return StrategyContext(x0=np.zeros(6), state_box=Box.symmetric([10.0] * 6), seed=seed)


def _draws(strategy, ctx, n=5):
    return np.stack([strategy.propose(ctx).x for _ in range(n)])


def test_unscrambled_halton_is_the_same_for_every_seed_and_on_the_sphere():
    a, b = _draws(HaltonStrategy(mu=0.3), _ctx(0)), _draws(HaltonStrategy(mu=0.3), _ctx(7))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 0.3)
    # point 1 of the unscrambled 6-D Halton sequence is (1/2, 1/3, 1/5, 1/7, 1/11, 1/13)
    first = 2 * np.array([1 / 2, 1 / 3, 1 / 5, 1 / 7, 1 / 11, 1 / 13]) - 1
    np.testing.assert_allclose(a[0], 0.3 * first / np.linalg.norm(first))


def test_scrambled_halton_follows_the_run_seed_unless_the_strategy_has_its_own():
    a = _draws(HaltonStrategy(scramble=True), _ctx(0))
    b = _draws(HaltonStrategy(scramble=True), _ctx(1))
    again = _draws(HaltonStrategy(scramble=True), _ctx(0))
    own = _draws(HaltonStrategy(scramble=True, seed=0), _ctx(1))
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a, again)
    np.testing.assert_array_equal(a, own)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 0.3)
    # a resumed strategy continues its sequence
    s = HaltonStrategy(scramble=True)
    first = _draws(s, _ctx(0), 3)
    resumed = HaltonStrategy(scramble=True)
    resumed.load_state_dict(json.loads(json.dumps(s.state_dict())))
    np.testing.assert_array_equal(np.concatenate([first, _draws(resumed, _ctx(0), 2)]), a)


def test_uniform_ball_draws_follow_the_run_seed():
    a = _draws(UniformBallStrategy(), _ctx(0))
    b = _draws(UniformBallStrategy(), _ctx(1))
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a, _draws(UniformBallStrategy(seed=0), _ctx(5)))
    assert (np.linalg.norm(a, axis=1) <= 0.3 + 1e-12).all()
