"""Every built-in strategy against the shared strategy contract (torchtraj/strategies/testing.py), a
plain user strategy too; and a run's fingerprint from the strategies' settings, not their ``repr``:
a user strategy without ``__repr__`` resumes, and a run directory fingerprinted by ``repr``
(torchtraj 0.2.0) still resumes under its own fingerprint."""

import json

import numpy as np
import pytest

from approximators import ExactGP
from torchtraj.errors import ConfigError, UnfaithfulConfigError
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.run import RunDirectory
from torchtraj.strategies import (
    AdjointStrategy,
    Candidate,
    DAggerStrategy,
    FixedStarts,
    GoalBallStrategy,
    HaltonStrategy,
    LatinHypercubeStrategy,
    RoundRobin,
    SensitivityStrategy,
    SimulationStrategy,
    Strategy,
    UniformBallStrategy,
    make_feasible,
)
from torchtraj.strategies.testing import StrategyContract
from torchtraj.systems import DoubleIntegrator


class TestAdjointContract(StrategyContract):
    def make_strategy(self):
        return AdjointStrategy(mu=0.2)


class TestAdjointComponentsContract(StrategyContract):
    def make_strategy(self):
        return AdjointStrategy(signal="components", nu_max=0.5)


class TestSensitivityContract(StrategyContract):
    def make_strategy(self):
        return SensitivityStrategy(mu=0.2)


class TestSimulationContract(StrategyContract):
    def make_strategy(self):
        return SimulationStrategy(grid_points=60)


class TestHaltonContract(StrategyContract):
    def make_strategy(self):
        return HaltonStrategy(mu=7.0)  # most points outside the box: pulled back inside


class TestScrambledHaltonContract(StrategyContract):
    seed_matters = True

    def make_strategy(self):
        return HaltonStrategy(scramble=True)


class TestUniformBallContract(StrategyContract):
    seed_matters = True

    def make_strategy(self):
        return UniformBallStrategy(radius=8.0)


class TestLatinHypercubeContract(StrategyContract):
    seed_matters = True

    def make_strategy(self):
        return LatinHypercubeStrategy(samples=3)  # the drive's 4 rounds cross into a second hypercube


class TestFixedStartsContract(StrategyContract):
    def make_strategy(self):
        return FixedStarts(starts=[[0.2, 0.1], [9.0, 0.0], [-0.1, 0.3]])


class TestGoalBallContract(StrategyContract):
    def make_strategy(self):
        return GoalBallStrategy(count=3, radius=0.1)


class TestDAggerContract(StrategyContract):
    seed_matters = True

    def make_strategy(self):
        return DAggerStrategy(probes=4, horizon=1.0, grid_points=51)


class TestRoundRobinContract(StrategyContract):
    steps, resume_after = 5, 3

    def make_strategy(self):
        return RoundRobin([AdjointStrategy(signal="components"), SensitivityStrategy(grid_points=11),
                           UniformBallStrategy(radius=0.5)])


# --- a strategy of the user's own: no dataclass, no __repr__ ---------------------------------------
class Spiral(Strategy):
    """Starts on a spiral around ``x_0`` in the first two state components."""

    name = "spiral"

    def __init__(self, radius: float = 0.3, turns: float = 0.25):
        self.radius, self.turns = radius, turns
        self.k = 0

    def propose(self, ctx):
        angle, r = 2 * np.pi * self.turns * self.k, self.radius * (self.k + 1) / (self.k + 2)
        self.k += 1
        x = np.array(ctx.x0, dtype=np.float64)
        x[:2] += r * np.array([np.cos(angle), np.sin(angle)])
        fixed = make_feasible(x, ctx.x0, ctx.state_box)
        return Candidate(fixed.x, np.asarray(ctx.x0, dtype=np.float64), self.name, fixed.how)

    def state_dict(self):
        return {"k": self.k}

    def load_state_dict(self, state):
        self.k = int(state.get("k", 0))


class TestSpiralContract(StrategyContract):
    def make_strategy(self):
        return Spiral(radius=0.4)


def tiny_loop(run_dir, strategies, budget):
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=40, warm_max_iter=15), strategies, run_dir,
                        solver=HermiteSimpson(intervals=15), budget=budget, progress=False, logger="none")


def test_a_user_strategy_without_repr_resumes(tmp_path):
    run = tmp_path / "run"
    assert "0x" in repr(Spiral())  # the default repr names the object's address
    assert tiny_loop(run, [Spiral()], budget=2).run().successes == 2
    result = tiny_loop(run, [Spiral()], budget=3).run()  # another object, the same settings
    assert result.successes == 3 and [r["strategy"] for r in result.records] == ["initial", "spiral", "spiral"]
    entry = RunDirectory(run).read_info().strategies[0]
    assert (entry["class_path"], entry["init_args"]) == ("tests.test_strategies_contract.Spiral",
                                                         {"radius": 0.3, "turns": 0.25})
    with pytest.raises(ConfigError, match="other settings"):
        tiny_loop(run, [Spiral(radius=0.2)], budget=4).run()


def test_a_run_fingerprinted_by_repr_resumes_under_its_own_fingerprint(tmp_path):
    run = tmp_path / "run"
    old = tiny_loop(run, [HaltonStrategy()], budget=1)
    old.fingerprint = old._legacy_fingerprint  # what torchtraj 0.2.0 hashed: the strategies' repr
    old.run()
    new = tiny_loop(run, [HaltonStrategy()], budget=2)
    assert new.fingerprint != old.fingerprint
    assert new.run().successes == 2
    assert new.fingerprint == old.fingerprint == RunDirectory(run).read_info().fingerprint
    with pytest.raises(ConfigError, match="other settings"):
        tiny_loop(run, [HaltonStrategy(mu=0.2)], budget=3).run()


def unit_weight(x):
    return 1.0


def test_a_setting_that_is_not_plain_data_is_refused_before_the_run_starts(tmp_path):
    class Weighted(Spiral):
        def __init__(self, weight=unit_weight):
            super().__init__()
            self.weight = weight

    with pytest.raises(UnfaithfulConfigError, match=r"Weighted.weight is a function .*give the class a config\(\)"):
        tiny_loop(tmp_path / "run", [Weighted()], budget=1)
    assert not (tmp_path / "run").exists()

    class Named(Weighted):
        def config(self):
            return {"weight": self.weight.__name__}

    assert Named().spec()["init_args"] == {"weight": "unit_weight"}
    with pytest.raises(UnfaithfulConfigError, match=r"\*args"):
        type("Star", (Spiral,), {"__init__": lambda self, *args: Spiral.__init__(self)})(1.0).config()


def test_configs_are_settings_not_state():
    halton = HaltonStrategy(mu=0.2)
    halton.index = 7
    assert halton.config() == {"mu": 0.2, "start_index": 1, "nu_max": 0.7, "scramble": False, "seed": None,
                               "name": "halton"}
    combo = RoundRobin([halton, FixedStarts(starts=np.zeros((2, 2)))])
    spec = json.loads(json.dumps(combo.spec()))
    assert spec["class_path"] == "torchtraj.strategies.RoundRobin"
    assert spec["init_args"]["strategies"][1]["init_args"]["starts"] == [[0.0, 0.0], [0.0, 0.0]]
    assert RoundRobin(**spec["init_args"]).spec() == spec


def test_the_contract_catches_a_lost_state_and_the_global_rng():
    class Forgetful(Spiral):  # keeps nothing: a resumed run starts its spiral over
        def state_dict(self):
            return {}

    class Global(Spiral):  # draws from the global generator, not the run's seed
        def propose(self, ctx):
            self.turns = float(np.random.uniform())
            return super().propose(ctx)

    class TestForgetful(StrategyContract):
        def make_strategy(self):
            return Forgetful()

    class TestGlobal(StrategyContract):
        def make_strategy(self):
            return Global()

    TestForgetful().test_proposals_are_candidates_inside_the_state_box()
    with pytest.raises(AssertionError):
        TestForgetful().test_a_resumed_strategy_proposes_what_an_uninterrupted_one_does()
    with pytest.raises(AssertionError, match="global RNG"):
        TestGlobal().test_proposals_depend_on_the_seed_only()
