"""Strategies that sample around the user-given start ``x_0``: Halton (eq. 8) and two
baselines users ask for, uniform sampling in a ball and Latin hypercube sampling."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import qmc

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.strategies.base import Candidate, Strategy, StrategyContext, unit
from torchtraj.strategies.feasibility import make_feasible


def halton_direction(index: int, dim: int, scramble_seed: int | None = None) -> np.ndarray:
    """Point ``index`` (0-based) of the ``dim``-D Halton sequence, mapped from ``[0, 1]^dim``
    to ``[-1, 1]^dim`` so that directions cover every orthant.

    ``scramble_seed=None`` gives the unscrambled sequence (the paper's); an integer gives
    scipy's scrambled (Owen-type permutation) sequence drawn with that seed, so that runs with
    different seeds see different, equally well spread directions.
    """
    if scramble_seed is None:
        engine = qmc.Halton(d=dim, scramble=False)
    else:
        engine = qmc.Halton(d=dim, scramble=True, seed=np.random.default_rng([int(scramble_seed), 0x4A17]))
    if index:
        engine.fast_forward(index)
    return 2.0 * engine.random(1)[0] - 1.0


def run_seed(own: int | None, ctx: StrategyContext) -> int:
    """A strategy's effective seed: its own if set, else the run's (``ctx.seed``)."""
    return int(ctx.seed if own is None else own)


def _corrected(x_start, ctx: StrategyContext, name: str, nu_max: float) -> Candidate:
    fixed = make_feasible(x_start, ctx.x0, ctx.state_box, nu_max)
    return Candidate(fixed.x, np.asarray(ctx.x0, dtype=np.float64), name, fixed.how)


@dataclass
class HaltonStrategy(Strategy):
    """``x_0 + mu * h_i / ||h_i||`` for the next Halton point ``h_i``; no variance, no trajectory.

    The sequence starts at ``start_index`` (default 1: point 0 of the unscrambled sequence is
    the corner ``(-1, ..., -1)`` after mapping); points with ``h_i = 0`` are skipped.

    ``scramble=False`` (default) is the paper's deterministic sequence: every seed gives the
    same run.  With ``scramble=True`` the sequence is scrambled with ``seed`` (default: the
    run's seed), which gives the GP pipeline a measurable seed-to-seed spread.
    """

    mu: float = 0.3
    start_index: int = 1
    nu_max: float = 0.7
    scramble: bool = False
    seed: int | None = None
    name: str = "halton"
    index: int = field(default=-1, init=False)

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        if self.index < 0:
            self.index = self.start_index
        scramble_seed = run_seed(self.seed, ctx) if self.scramble else None
        while True:
            direction = unit(halton_direction(self.index, len(ctx.x0), scramble_seed))
            self.index += 1
            if direction is not None:
                return _corrected(np.asarray(ctx.x0) + self.mu * direction, ctx, self.name, self.nu_max)

    def state_dict(self) -> dict:
        return {"index": self.index}

    def load_state_dict(self, state: dict) -> None:
        self.index = int(state.get("index", -1))


@dataclass
class CountingStrategy(Strategy):
    """A strategy whose state is the number of starts it has proposed (``draws``), so that a
    resumed run continues its sequence."""

    draws: int = field(default=0, init=False, repr=False)

    def state_dict(self) -> dict:
        return {"draws": self.draws}

    def load_state_dict(self, state: dict) -> None:
        self.draws = int(state.get("draws", 0))


@dataclass
class UniformBallStrategy(CountingStrategy):
    """Baseline: start states drawn uniformly from the ball of ``radius`` around ``x_0``
    (``seed``: default the run's)."""

    radius: float = 0.3
    seed: int | None = None
    nu_max: float = 0.7
    name: str = "uniform_ball"

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        rng = np.random.default_rng([run_seed(self.seed, ctx), self.draws])  # reproducible per draw, resumable
        self.draws += 1
        n = len(ctx.x0)
        direction = unit(rng.standard_normal(n))
        radius = self.radius * rng.uniform() ** (1.0 / n)
        return _corrected(np.asarray(ctx.x0) + radius * direction, ctx, self.name, self.nu_max)


@dataclass
class LatinHypercubeStrategy(CountingStrategy):
    """Baseline (related work [7]): a Latin hypercube of ``samples`` points in the cube
    ``x_0 +/- half_width``, taken in turn; a new hypercube is drawn when one is used up
    (``seed``: default the run's)."""

    samples: int = 30
    half_width: float = 0.3
    seed: int | None = None
    nu_max: float = 0.7
    name: str = "latin_hypercube"

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        block, within = divmod(self.draws, self.samples)
        rng = np.random.default_rng([run_seed(self.seed, ctx), block])
        points = qmc.LatinHypercube(d=len(ctx.x0), seed=rng).random(self.samples)
        self.draws += 1
        x = np.asarray(ctx.x0) + self.half_width * (2.0 * points[within] - 1.0)
        return _corrected(x, ctx, self.name, self.nu_max)


@dataclass
class FixedStarts(CountingStrategy):
    """Start states given in the config, proposed once each in order (e.g. the previous work's
    extra trajectories near the goal, or a hand-picked curriculum)."""

    starts: list[list[float]] = field(default_factory=list)
    nu_max: float = 0.7
    name: str = "fixed"

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        if self.draws >= len(self.starts):
            return None
        x = np.asarray(self.starts[self.draws], dtype=np.float64)
        self.draws += 1
        if x.shape != np.shape(ctx.x0):
            raise ShapeError(f"{self.name}: start {self.draws - 1} has shape {x.shape}, expected {np.shape(ctx.x0)}")
        return _corrected(x, ctx, self.name, self.nu_max)

    def __len__(self) -> int:
        return len(self.starts) - self.draws


@dataclass
class GoalBallStrategy(CountingStrategy):
    """Reference [1]'s short trajectories near the goal: ``count`` starts at distance ``radius``
    from the context's ``x_goal`` along Halton directions."""

    count: int = 9
    radius: float = 0.05
    nu_max: float = 0.7
    name: str = "goal_ball"

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        if self.draws >= self.count:
            return None
        if ctx.x_goal is None:
            raise ConfigError(f"{self.name}: the strategy context holds no x_goal")
        goal = np.nan_to_num(np.asarray(ctx.x_goal, dtype=np.float64))
        direction = unit(halton_direction(self.draws + 1, goal.size))
        self.draws += 1
        fixed = make_feasible(goal + self.radius * direction, goal, ctx.state_box, self.nu_max)
        return Candidate(fixed.x, goal, self.name, fixed.how)

    def __len__(self) -> int:
        return self.count - self.draws
