"""A fifth strategy, beyond the paper: solve from where the current policy goes wrong.

The paper's strategies look at the training trajectories (co-states, sensitivities, the
policy's drift from its own references).  A policy learned from optimal trajectories also
fails from starts it was never trained near, and compounding errors take it into states no
optimal trajectory visits.  Like DAgger (Ross et al., 2011), this strategy simulates the
current policy from fresh probe starts and asks the optimal controller what to do in the
states the policy actually reaches there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.strategies.base import Candidate, StrategyContext, unit
from torchtraj.strategies.sampling import CountingStrategy, halton_direction, run_seed


@dataclass
class DAggerStrategy(CountingStrategy):
    """Roll the current policy out from ``probes`` starts and propose a state it visits.

    Each proposal draws ``probes`` starts ``x_0 + r h / ||h||`` (``h``: scrambled Halton
    directions seeded with the run, ``r`` uniform in ``[r_min, radius]``), simulates the learned
    policy for ``horizon`` seconds (batched) and takes the rollout that leaves the widened state
    box first.  The candidate is its state ``lead`` seconds before the exit, clipped into the
    state box shrunk by ``margin`` (a start on an active bound makes the OCP infeasible up to
    round-off).  If no rollout leaves the box, the one ending furthest from the goal gives the
    state where it came closest to the goal (the policy stalled there); without a fitted
    approximator the first probe start itself is proposed.
    """

    probes: int = 16
    radius: float = 0.3
    r_min: float = 0.05
    horizon: float = 1.5
    lead: float = 0.1
    margin: float = 0.02
    grid_points: int = 301
    seed: int | None = None
    name: str = "dagger"

    def __post_init__(self):
        super().__post_init__()
        if self.probes < 1 or self.grid_points < 2:
            raise ConfigError(f"{self.name}: need probes >= 1 and grid_points >= 2")
        if not (0 <= self.r_min <= self.radius and self.horizon > 0 and self.lead >= 0 and 0 <= self.margin < 1):
            raise ConfigError(f"{self.name}: need 0 <= r_min <= radius, horizon > 0, lead >= 0, 0 <= margin < 1")

    def probe_starts(self, ctx: StrategyContext) -> np.ndarray:
        """The ``(probes, n_x)`` probe starts of the current draw (reproducible per draw)."""
        seed = run_seed(self.seed, ctx)
        rng = np.random.default_rng([seed, 0xDA66, self.draws])
        x0 = np.asarray(ctx.x0, dtype=np.float64)
        starts = []
        index = 1 + self.draws * self.probes
        while len(starts) < self.probes:
            direction = unit(halton_direction(index, x0.size, scramble_seed=seed))
            index += 1
            if direction is not None:
                starts.append(x0 + rng.uniform(self.r_min, self.radius) * direction)
        return ctx.state_box.clip(np.stack(starts))

    def propose(self, ctx: StrategyContext) -> Candidate | None:
        starts = self.probe_starts(ctx)
        self.draws += 1
        x0 = np.asarray(ctx.x0, dtype=np.float64)
        inner = ctx.state_box.widened(-self.margin)
        if ctx.approximator is None or not getattr(ctx.approximator, "is_fitted", True) or ctx.rollout is None:
            return Candidate(inner.clip(starts[0]), x0, self.name, "probe start")
        t = np.linspace(0.0, self.horizon, self.grid_points)
        x = np.asarray(ctx.rollout(starts, t), dtype=np.float64)  # (probes, K, n_x), NaN after leaving
        finite = np.isfinite(x).all(-1)
        n_valid = finite.sum(-1)  # grid points before the exit
        left = n_valid < len(t)
        if left.any():
            b = int(np.flatnonzero(left)[np.argmin(n_valid[left])])  # the earliest exit
            k_exit = int(n_valid[b]) - 1
            k = max(0, k_exit - int(round(self.lead / (t[1] - t[0]))))
            how = f"left the box at t={t[k_exit]:.3f} s"
        else:
            goal = np.nan_to_num(np.asarray(ctx.x_goal if ctx.x_goal is not None else x0, dtype=np.float64))
            dist = np.linalg.norm(x - goal, axis=-1)  # (probes, K)
            b = int(np.argmax(dist[:, -1]))
            k = int(np.argmin(dist[b]))
            how = f"closest approach {dist[b, k]:.3f}"
        return Candidate(inner.clip(x[b, k]), starts[b], self.name, how)
