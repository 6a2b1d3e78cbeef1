"""The learning loop's stopping rules and a deep ensemble in the loop (double integrator, tiny)."""

import numpy as np
import torch

from approximators import Approximator, DeepEnsemble, ExactGP
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.strategies import FixedStarts, HaltonStrategy, SimulationStrategy
from torchtraj.systems import DoubleIntegrator

INFEASIBLE = [4.9, 3.0]  # cannot stop inside |p| <= 5 with |a| <= 1


def loop(run_dir, approximator, strategies, budget, **kw):
    return LearningLoop(DoubleIntegrator(), approximator, strategies, run_dir, solver=HermiteSimpson(intervals=15),
                        budget=budget, progress=False, logger="none", **kw)


def test_stops_after_more_than_max_failures(tmp_path):
    result = loop(tmp_path / "run", ExactGP(max_iter=20), [FixedStarts(starts=[INFEASIBLE] * 3 + [[0.5, 0.0]])],
                  budget=3, max_failures=1).run()
    assert result.stopped_because == "more than 1 failed solves"
    assert result.successes == 1 and result.attempts == 3
    assert [r["success"] for r in result.records] == [1, 0, 0]


def test_stops_when_no_candidate_is_left(tmp_path):
    result = loop(tmp_path / "run", ExactGP(max_iter=20), [FixedStarts(starts=[[0.5, 0.0]])], budget=5).run()
    assert result.stopped_because == "no candidate start states left"
    assert result.successes == 2 and [r["strategy"] for r in result.records] == ["initial", "fixed"]
    assert result.records[-1]["pool_size"] == 0
    # run again with the same settings: it resumes and stops at once for the same reason
    again = loop(tmp_path / "run", ExactGP(max_iter=20), [FixedStarts(starts=[[0.5, 0.0]])], budget=5).run()
    assert again.stopped_because == "no candidate start states left" and again.attempts == 2


def test_deep_ensemble_in_the_loop(tmp_path):
    ensemble = DeepEnsemble(n_members=3, width=16, depth=2, max_epochs=40, patience=10, seed=0)
    run = tmp_path / "run"
    result = loop(run, ensemble, [SimulationStrategy(), HaltonStrategy()], budget=3).run()
    assert result.successes == 3 and result.stopped_because == "budget reached"
    # the simulation strategy's rollout under the ensemble's mean gave the second start
    assert [r["strategy"] for r in result.records] == ["initial", "simulation", "halton"]
    assert result.records[-1]["n_train"] == 120  # no filter for the MLP backends: 3 x 40 points
    loaded = Approximator.load(run / "approximator.pt")
    assert isinstance(loaded, DeepEnsemble)
    x = torch.tensor([[1.0, 0.0], [0.3, -0.4], [3.0, 2.0]], dtype=torch.float64)
    posterior = loaded.posterior(x)
    assert posterior.mean.shape == (3, 1) and bool((posterior.variance > 0).all())
    # members disagree more far from the data (x = (3, 2)) than on it
    assert float(posterior.variance[2]) > float(posterior.variance[:2].max())
    assert np.isfinite([r["fit_loss"] for r in result.records]).all()
