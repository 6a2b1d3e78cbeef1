"""The settings of the learning progress: the current policy on a small validation set.

    validation = ValidationSettings(testset="data/cache/testsets/quickstart", every=5, limit=12)
    experiment.fit(..., validation=validation)     # or `validation: {testset: ..., every: 5}` in a fit config

Every ``every`` attempts the current approximator's policy (clipped mean, with the run's LQR-PI
hand-over if ``handover``) is simulated from the first ``limit`` starts of the stored ``testset``
and ``val_success`` (fraction of the starts with final distance below ``c_succ``),
``val_median_final_distance`` and ``val_n`` join the attempt's record: they reach ``log.csv`` and
the run's logger.  Off by default; it changes nothing the run learns (the random-number state is
restored afterwards).  These are plain settings; the validation itself is a loop callback of the
evaluation (:class:`torchtraj.evaluation.progress.ValidationCallback`, built by
:func:`torchtraj.experiment.fit`), so that the learning imports no evaluation.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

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
        return asdict(self)

    def due(self, attempt: int, last: bool = False) -> bool:
        """Whether to validate after the (0-based) ``attempt``."""
        return last or (int(attempt) + 1) % int(self.every) == 0
