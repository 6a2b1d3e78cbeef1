"""Start-state selection strategies (paper Sec. II-B) and their combination."""

from torchtraj.strategies.adjoint import AdjointStrategy
from torchtraj.strategies.base import Candidate, PoolStrategy, Strategy, StrategyContext, as_strategy
from torchtraj.strategies.combination import RoundRobin
from torchtraj.strategies.dagger import DAggerStrategy
from torchtraj.strategies.feasibility import Correction, make_feasible
from torchtraj.strategies.peaks import distinguished_peak, qualifying_peaks, rising_start
from torchtraj.strategies.sampling import (
    FixedStarts,
    GoalBallStrategy,
    HaltonStrategy,
    LatinHypercubeStrategy,
    UniformBallStrategy,
)
from torchtraj.strategies.sensitivity import SensitivityStrategy
from torchtraj.strategies.simulation import SimulationStrategy

__all__ = [
    "AdjointStrategy", "Candidate", "Correction", "DAggerStrategy", "FixedStarts", "GoalBallStrategy", "HaltonStrategy",
    "LatinHypercubeStrategy", "PoolStrategy", "RoundRobin", "SensitivityStrategy", "SimulationStrategy",
    "Strategy", "StrategyContext", "UniformBallStrategy", "as_strategy", "distinguished_peak", "make_feasible",
    "qualifying_peaks", "rising_start",
]
