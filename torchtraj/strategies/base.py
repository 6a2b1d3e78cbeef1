"""The strategy interface and the pieces all pool-based strategies share.

A strategy *observes* every new trajectory (growing its own candidate pool) and,
when it has the turn, *proposes* the next start state.  Pool-based strategies
choose the candidate with the largest predictive variance of the approximator
(summed over control outputs); it then leaves the pool.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.strategies.config import Configured
from torchtraj.strategies.feasibility import make_feasible
from torchtraj.validation import import_subclass

#: ``flow(x (B, n_x), u (B, n_u), dt) -> x(t + dt) (B, n_x)`` with the control held fixed
Flow = Callable[[torch.Tensor, torch.Tensor, float], torch.Tensor]
#: ``rollout(x_start (n_x,), t (K,)) -> x (K', n_x)`` under the current learned policy (K' <= K
#: if the simulation stopped early)
Rollout = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class StrategyContext:
    """What strategies may look at.  Built by the learning loop once per iteration."""

    x0: np.ndarray
    state_box: Box
    approximator: object | None = None
    x_goal: np.ndarray | None = None
    flow: Flow | None = None
    rollout: Rollout | None = None
    #: the run's seed: strategies that draw random numbers and have no seed of their own use it
    seed: int = 0


@dataclass(frozen=True)
class Candidate:
    """A proposed start state ``x (n_x,)``, derived from ``x_ref`` by ``strategy``."""

    x: np.ndarray
    x_ref: np.ndarray
    strategy: str
    correction: str = "none"

    def to_dict(self) -> dict:
        return {"x": self.x.tolist(), "x_ref": self.x_ref.tolist(), "strategy": self.strategy,
                "correction": self.correction}

    @classmethod
    def from_dict(cls, d: dict) -> Candidate:
        return cls(np.asarray(d["x"]), np.asarray(d["x_ref"]), d["strategy"], d["correction"])


def summed_variance(approximator, x: np.ndarray) -> np.ndarray:
    """Predictive variance summed over outputs, ``x (K, n_x) -> (K,)``."""
    posterior = approximator.posterior(torch.as_tensor(x, dtype=torch.float64))
    return posterior.variance.sum(-1).detach().cpu().numpy()


#: variances within this relative distance of the largest count as a tie (broken by pool order),
#: so that round-off (another BLAS thread count, another machine) cannot flip the choice
TIE_RTOL = 1e-9


def pick_max_variance(candidates: list[Candidate], approximator) -> int:
    """Index of the candidate with the largest summed variance (the first one if there is
    no fitted approximator yet); near-ties (``TIE_RTOL``) go to the earliest candidate."""
    if approximator is None or not getattr(approximator, "is_fitted", True) or len(candidates) == 1:
        return 0
    variance = summed_variance(approximator, np.stack([c.x for c in candidates]))
    best = float(np.max(variance))
    return int(np.flatnonzero(variance >= best - TIE_RTOL * abs(best))[0])


#: the range of the numeric settings strategies share by name: ``name -> (test, what is expected)``;
#: every other float setting of a dataclass strategy must be finite (:func:`check_settings`)
SETTING_RULES: dict[str, tuple[Callable[[float], bool], str]] = {
    **{name: (lambda v: v > 0, "a positive finite number")
       for name in ("mu", "radius", "half_width", "delta_t", "eps", "horizon")},
    "nu_max": (lambda v: 0 <= v <= 1, "a number in [0, 1]"),
    **{name: (lambda v: v >= 0, "a finite number >= 0") for name in ("peak_prominence", "r_min", "lead")},
    "margin": (lambda v: 0 <= v < 1, "a number in [0, 1)"),
}
#: the integer settings strategies share by name and their smallest allowed value
COUNT_RULES: dict[str, int] = {"grid_points": 2, "samples": 1, "probes": 1, "count": 0, "start_index": 0}


def check_settings(strategy) -> None:
    """Refuse a dataclass strategy's settings outside :data:`SETTING_RULES` / :data:`COUNT_RULES`, or a
    non-finite float setting, with a :class:`ConfigError` naming ``Class.setting``."""
    if not dataclasses.is_dataclass(strategy):
        return
    for f in dataclasses.fields(strategy):
        if not f.init:
            continue
        value, label = getattr(strategy, f.name), f"{type(strategy).__name__}.{f.name}"
        if f.name in COUNT_RULES:
            low = COUNT_RULES[f.name]
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
                raise ConfigError(f"{label} must be an integer of at least {low}, got {value!r}")
        elif f.name in SETTING_RULES:
            test, expected = SETTING_RULES[f.name]
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
                    or not test(value):
                raise ConfigError(f"{label} must be {expected}, got {value!r}")
        elif isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{label} must be finite, got {value!r}")


class Strategy(Configured, ABC):
    """One start-state selection strategy.

    A dataclass strategy's settings are checked when it is built (:func:`check_settings`); a
    subclass with its own ``__post_init__`` calls ``super().__post_init__()``.  Its settings are
    :meth:`config` (the init arguments, :mod:`torchtraj.strategies.config`), what it learns while it
    runs :meth:`state_dict`; a run's fingerprint records :meth:`spec`."""

    name: str = "strategy"
    _public_package = "torchtraj.strategies"

    def __post_init__(self):
        check_settings(self)

    def observe(self, trajectory: Trajectory, ctx: StrategyContext) -> int:
        """Grow the pool from a new successful trajectory; returns the number of candidates added."""
        return 0

    @abstractmethod
    def propose(self, ctx: StrategyContext) -> Candidate | None:
        """The next start state, or None if this strategy has nothing to offer now."""

    def __len__(self) -> int:
        """Candidates currently waiting (strategies without a pool report 0)."""
        return 0

    def state_dict(self) -> dict:
        """What the strategy learned while running (tensors and plain data; a run's checkpoint holds it)."""
        return {}

    def load_state_dict(self, state: dict) -> None:  # noqa: B027 - stateless strategies keep nothing
        """Restore what :meth:`state_dict` returned (for resuming a run)."""


def as_strategy(value) -> Strategy:
    """A strategy from an instance or a ``{"class_path", "init_args"}`` dict (:meth:`Strategy.spec`)."""
    if isinstance(value, Strategy):
        return value
    if not isinstance(value, dict) or "class_path" not in value or set(value) - {"class_path", "init_args"}:
        raise ConfigError(f"a strategy is an instance or a dict with keys class_path and init_args, got {value!r}")
    cls = import_subclass(value["class_path"], Strategy, ConfigError)
    return cls(**dict(value.get("init_args") or {}))


@dataclass
class PoolStrategy(Strategy):
    """A strategy with a candidate pool and the variance-based choice.

    Subclasses implement :meth:`raw_candidates` (states before the feasibility
    correction, each with the state it was derived from).
    """

    nu_max: float = 0.7
    pool: list[Candidate] = field(default_factory=list, init=False, repr=False)

    @abstractmethod
    def raw_candidates(self, trajectory: Trajectory, ctx: StrategyContext) -> list[tuple[np.ndarray, np.ndarray]]:
        """``[(x_start (n_x,), x_ref (n_x,)), ...]`` derived from ``trajectory``."""

    def observe(self, trajectory: Trajectory, ctx: StrategyContext) -> int:
        added = 0
        for x_start, x_ref in self.raw_candidates(trajectory, ctx):
            fixed = make_feasible(x_start, x_ref, ctx.state_box, self.nu_max)
            self.pool.append(Candidate(fixed.x, np.asarray(x_ref, dtype=np.float64), self.name, fixed.how))
            added += 1
        return added

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        if not self.pool:
            return None
        return self.pool.pop(pick_max_variance(self.pool, ctx.approximator))

    def __len__(self) -> int:
        return len(self.pool)

    def state_dict(self) -> dict:
        return {"pool": [c.to_dict() for c in self.pool]}

    def load_state_dict(self, state: dict) -> None:
        self.pool = [Candidate.from_dict(d) for d in state.get("pool", [])]


def unit(v: np.ndarray) -> np.ndarray | None:
    """``v / ||v||``, or None for a zero vector."""
    norm = float(np.linalg.norm(v))
    return None if norm == 0.0 or not np.isfinite(norm) else v / norm
