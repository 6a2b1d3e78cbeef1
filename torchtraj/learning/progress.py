"""Learning progress while a run learns: the current policy on a small validation set.

    validation = ValidationSettings(testset="data/cache/testsets/quickstart", every=5, limit=12)
    experiment.fit(..., validation=validation)     # or `validation: {testset: ..., every: 5}` in a fit config

Every ``every`` attempts the loop simulates the current approximator's policy (clipped mean,
with the run's LQR-PI hand-over if ``handover``) from the first ``limit`` starts of the stored
``testset`` and adds ``val_success`` (fraction of the starts with final distance below
``c_succ``), ``val_median_final_distance`` and ``val_n`` to the attempt's record: they reach
``log.csv`` and the run's logger.  Off by default; it changes nothing the run learns (the
random-number state is restored afterwards).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from torchtraj.errors import ConfigError

__all__ = ["ValidationSettings"]


@dataclass
class ValidationSettings:
    """Evaluate the current policy on ``limit`` starts of ``testset`` every ``every`` attempts.

    Args:
        testset: a trajectory-store directory (``torchtraj testset``).
        every: evaluate after every ``every``-th attempt (and after the last one).
        limit: the first ``limit`` test starts (``None``: all).
        handover: with the run's LQR-PI hand-over near the goal.
        rtol, atol, n_grid: integrator tolerances and output-grid points of the simulations.
    """

    testset: str
    every: int = 5
    limit: int | None = 12
    handover: bool = False
    rtol: float = 1e-6
    atol: float = 1e-8
    n_grid: int = 201

    def __post_init__(self) -> None:
        if int(self.every) < 1:
            raise ConfigError(f"validation.every must be at least 1, got {self.every}")
        if self.limit is not None and int(self.limit) < 1:
            raise ConfigError(f"validation.limit must be at least 1 or None, got {self.limit}")
        self._cases = None

    @classmethod
    def from_dict(cls, value) -> ValidationSettings | None:
        if value is None or isinstance(value, ValidationSettings):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"validation: expected a mapping with testset, every, limit; got {value!r}")
        try:
            return cls(**value)
        except TypeError as exc:
            raise ConfigError(f"validation: {exc}") from exc

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if not k.startswith("_")}

    def due(self, attempt: int, last: bool = False) -> bool:
        """Whether to validate after the (0-based) ``attempt``."""
        return last or (int(attempt) + 1) % int(self.every) == 0

    def cases(self):
        if self._cases is None:
            from torchtraj.evaluation.testset import load_testset

            if not Path(self.testset).is_dir():
                raise ConfigError(f"validation.testset {self.testset!r} is not a directory; build it with "
                                  "`torchtraj testset`")
            cases = load_testset(self.testset)
            self._cases = cases if self.limit is None else cases[: int(self.limit)]
        return self._cases

    def evaluate(self, approximator, system, problem, handover=None) -> dict:
        """``val_<name>`` of the current policy for each metric of the validation view (metric_table)."""
        from torchtraj.evaluation.evaluate import evaluate_cases
        from torchtraj.evaluation.metric_table import values
        from torchtraj.policy import TrainedPolicy

        policy = TrainedPolicy(approximator, system, problem, handover).closed_loop(self.handover)
        table, _ = evaluate_cases(policy, self.cases(), system, problem, handover=self.handover, rtol=self.rtol,
                                  atol=self.atol, n_grid=self.n_grid, progress=False)
        return {f"val_{name}": value for name, value in values("validation", table).items()}
