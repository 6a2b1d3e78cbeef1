"""The contract every start-state strategy must pass (pytest; import it only from tests).

Subclass :class:`StrategyContract` in a ``Test*`` class and supply ``make_strategy()``; pytest then
runs the whole suite for that strategy::

    class TestMyStrategy(StrategyContract):
        seed_matters = True            # it draws random numbers from the run's seed
        def make_strategy(self):
            return MyStrategy(radius=0.2)

A *drive* is what the learning loop does: in each of ``steps`` rounds the strategy observes a
trajectory and proposes a start.  The default scenario is the pendulum swing-up: three optimal
trajectories (Hermite-Simpson, 15 intervals), an ``ExactGP`` fitted on them, a fixed-control
flow and a learned-policy rollout (fixed-step RK4); override :meth:`StrategyContract.make_context`
and :meth:`StrategyContract.trajectories` for a strategy that needs another system.

It checks that proposals are candidates inside the state box; that they depend on the seed
only (the same under other global RNG states, and, with ``seed_matters``, different under
another seed); that ``state_dict()`` survives the checkpoint's ``torch.save`` / ``weights_only``
load and a strategy resumed from it proposes what an uninterrupted one does; and that
``spec()`` (what a run's fingerprint and ``run.json`` record) is plain data, the same for every
instance built alike, unchanged by running, and rebuilds a strategy that proposes the same.
"""

from __future__ import annotations

import io
import json
import random
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from approximators import ExactGP
from torchtraj.ocp.collocation import DirectCollocation
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.problem import PointToPointProblem
from torchtraj.simulation import ConstantControl, LearnedPolicy, simulate
from torchtraj.strategies import Candidate, Strategy, StrategyContext, as_strategy
from torchtraj.systems import ControlSystem, Pendulum

#: starts of the scenario's optimal trajectories (pendulum states)
STARTS = ((0.0, 0.0), (0.3, 0.0), (-0.3, 0.5))


@dataclass(frozen=True)
class Scenario:
    """A system, its problem, optimal trajectories and an approximator fitted on them (do not mutate)."""

    system: ControlSystem
    problem: PointToPointProblem
    trajectories: tuple[Trajectory, ...]
    approximator: ExactGP


@lru_cache(maxsize=1)
def pendulum_scenario() -> Scenario:
    """The default scenario, built once per process (about a second)."""
    system = Pendulum()
    problem = system.point_to_point()
    solver = DirectCollocation(system, problem, method="hermite_simpson", intervals=15)
    trajectories = tuple(solver.solve(np.array(s)) for s in STARTS)
    if not all(t.success for t in trajectories):
        raise RuntimeError(f"the contract scenario's solves failed: {[t.status for t in trajectories]}")
    samples = [t.sample(20) for t in trajectories]
    approximator = ExactGP(max_iter=20, seed=0)
    approximator.fit(torch.as_tensor(np.concatenate([x for _, x, _ in samples])),
                     torch.as_tensor(np.concatenate([u for _, _, u in samples])))
    return Scenario(system, problem, trajectories, approximator)


def scenario_context(scenario: Scenario, seed: int) -> StrategyContext:
    """Everything a strategy may look at, fixed-step RK4 integrators included."""
    system, box = scenario.system, scenario.problem.control_box
    policy = LearnedPolicy(scenario.approximator, box)

    def flow(x: torch.Tensor, u: torch.Tensor, dt: float) -> torch.Tensor:
        return simulate(system, ConstantControl(u), x, float(dt), method="rk4", step_size=float(dt) / 8,
                        check_box=False).x_final

    def rollout(x_start: np.ndarray, t: np.ndarray) -> np.ndarray:
        starts = np.asarray(x_start, dtype=np.float64)
        grid = torch.as_tensor(np.asarray(t, dtype=np.float64))
        run = simulate(system, policy, torch.as_tensor(np.atleast_2d(starts)), float(grid[-1]), grid, method="rk4",
                       step_size=0.1)
        x = run.x.cpu().numpy()  # (B, K, n_x), NaN once a row left the widened box
        return x if starts.ndim == 2 else x[0][np.isfinite(x[0]).all(axis=1)]

    problem = scenario.problem
    return StrategyContext(x0=problem.x_start, state_box=problem.state_box, approximator=scenario.approximator,
                           x_goal=problem.x_goal, flow=flow, rollout=rollout, seed=seed)


@contextmanager
def global_seeds(seed: int):
    """Seed torch's, numpy's and Python's global generators; restore their states afterwards."""
    saved = torch.get_rng_state(), np.random.get_state(), random.getstate()
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)
    try:
        yield
    finally:
        torch.set_rng_state(saved[0])
        np.random.set_state(saved[1])
        random.setstate(saved[2])


def checkpointed(state: dict) -> dict:
    """``state`` through a run checkpoint's serialisation (``torch.save``, ``weights_only=True``)."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    return torch.load(buffer, weights_only=True)


def same_proposals(a: list[Candidate | None], b: list[Candidate | None]) -> bool:
    """Whether two drives proposed bitwise the same candidates (None in the same rounds)."""
    if len(a) != len(b):
        return False
    for p, q in zip(a, b):
        if (p is None) != (q is None):
            return False
        if p is not None and not (np.array_equal(p.x, q.x) and np.array_equal(p.x_ref, q.x_ref)
                                  and (p.strategy, p.correction) == (q.strategy, q.correction)):
            return False
    return True


class StrategyContract:
    """Strategy-independent tests; subclasses implement :meth:`make_strategy`."""

    #: observe-then-propose rounds of a drive, and the round after which a run is interrupted
    steps: int = 4
    resume_after: int = 2
    #: proposals (not None) a drive must give, so that the checks check something
    min_proposals: int = 1
    #: whether another seed must change the proposals (strategies that draw random numbers)
    seed_matters: bool = False

    def make_strategy(self) -> Strategy:
        raise NotImplementedError

    def make_context(self, seed: int = 0) -> StrategyContext:
        return scenario_context(pendulum_scenario(), seed)

    def trajectories(self) -> tuple[Trajectory, ...]:
        return pendulum_scenario().trajectories

    def drive(self, strategy: Strategy, ctx: StrategyContext, steps: int, start: int = 0) -> list[Candidate | None]:
        """Rounds ``start .. start + steps - 1``: observe trajectory ``round % n``, then propose."""
        trajectories = self.trajectories()
        out = []
        for i in range(start, start + steps):
            strategy.observe(trajectories[i % len(trajectories)], ctx)
            out.append(strategy.propose(ctx))
        return out

    # ------------------------------------------------------------------ proposals
    def test_proposals_are_candidates_inside_the_state_box(self):
        strategy, ctx = self.make_strategy(), self.make_context()
        proposals = self.drive(strategy, ctx, self.steps)
        given = [c for c in proposals if c is not None]
        assert len(given) >= self.min_proposals, f"{len(given)} proposals in {self.steps} rounds"
        n_x = len(ctx.x0)
        for c in given:
            assert isinstance(c, Candidate) and isinstance(c.strategy, str) and isinstance(c.correction, str)
            assert c.x.shape == (n_x,) and c.x.dtype == np.float64 and bool(np.isfinite(c.x).all())
            assert np.shape(c.x_ref) == (n_x,)
            assert bool(ctx.state_box.contains(c.x)), (c.x, ctx.state_box)
        assert isinstance(len(strategy), int) and len(strategy) >= 0

    def test_proposals_depend_on_the_seed_only(self):
        drives = []
        for global_seed in (1, 2):
            with global_seeds(global_seed):
                drives.append(self.drive(self.make_strategy(), self.make_context(seed=0), self.steps))
        assert same_proposals(*drives), "the same seed gave other proposals (global RNG state used?)"
        if self.seed_matters:
            other = self.drive(self.make_strategy(), self.make_context(seed=1), self.steps)
            assert not same_proposals(drives[0], other), "another seed gave the same proposals"

    # ------------------------------------------------------------------ resume
    def test_a_resumed_strategy_proposes_what_an_uninterrupted_one_does(self):
        uninterrupted = self.make_strategy()
        whole = self.drive(uninterrupted, self.make_context(), self.steps)
        first = self.make_strategy()
        before = self.drive(first, self.make_context(), self.resume_after)
        state = checkpointed(first.state_dict())
        resumed = self.make_strategy()  # as a resumed run builds it: from the configuration
        resumed.load_state_dict(state)
        after = self.drive(resumed, self.make_context(), self.steps - self.resume_after, start=self.resume_after)
        assert same_proposals(before + after, whole)
        assert len(resumed) == len(uninterrupted)

    # ------------------------------------------------------------------ configuration
    def test_spec_is_plain_data_that_rebuilds_the_strategy(self):
        strategy = self.make_strategy()
        spec = strategy.spec()
        assert set(spec) == {"class_path", "init_args"} and json.loads(json.dumps(spec)) == spec
        assert self.make_strategy().spec() == spec, "two strategies built alike differ in spec (an id in it?)"
        rebuilt = as_strategy(json.loads(json.dumps(spec)))
        assert type(rebuilt) is type(strategy) and rebuilt.spec() == spec
        assert type(strategy)(**json.loads(json.dumps(spec["init_args"]))).spec() == spec
        proposals = self.drive(strategy, self.make_context(), self.steps)
        assert strategy.spec() == spec, "running changed the settings (state belongs in state_dict)"
        assert same_proposals(self.drive(rebuilt, self.make_context(), self.steps), proposals)
