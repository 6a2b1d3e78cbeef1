"""Strategies taking turns, one per iteration, in the configured order."""

from __future__ import annotations

from torchtraj.errors import ConfigError
from torchtraj.strategies.base import Candidate, Strategy, StrategyContext, as_strategy


class RoundRobin(Strategy):
    """Takes turns between ``strategies`` (instances or ``class_path``/``init_args`` dicts); one whose
    pool is empty yields to the next.

    Every strategy observes every trajectory.  ``propose`` returns the candidate of the
    first strategy (from the current turn on) that has one, and moves the turn past it.
    """

    name = "round_robin"

    def __init__(self, strategies: list[Strategy]):
        if not strategies:
            raise ConfigError("RoundRobin needs at least one strategy")
        strategies = [as_strategy(s) for s in strategies]
        names = [s.name for s in strategies]
        if len(set(names)) != len(names):
            raise ConfigError(f"strategy names must be unique, got {names}")
        self.strategies = list(strategies)
        self.turn = 0

    def observe(self, trajectory, ctx: StrategyContext) -> int:
        return sum(strategy.observe(trajectory, ctx) for strategy in self.strategies)

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        n = len(self.strategies)
        for offset in range(n):
            index = (self.turn + offset) % n
            candidate = self.strategies[index].propose(ctx)
            if candidate is not None:
                self.turn = (index + 1) % n
                return candidate
        return None

    def __len__(self) -> int:
        return sum(len(s) for s in self.strategies)

    def pool_sizes(self) -> dict[str, int]:
        return {s.name: len(s) for s in self.strategies}

    def state_dict(self) -> dict:
        return {"turn": self.turn, "strategies": {s.name: s.state_dict() for s in self.strategies}}

    def load_state_dict(self, state: dict) -> None:
        self.turn = int(state.get("turn", 0))
        for s in self.strategies:
            s.load_state_dict(state.get("strategies", {}).get(s.name, {}))
