"""The validation during learning: a learning-loop callback that evaluates the current policy.

    callback = ValidationCallback.for_run({"testset": "data/cache/testsets/quickstart", "every": 5}, system, problem)
    LearningLoop(..., callbacks=[callback]).run()     # experiment.fit(..., validation=...) builds it

Every ``every`` attempts (:class:`~torchtraj.learning.progress.ValidationSettings`) it simulates the
current approximator's policy from the first ``limit`` starts of the stored test set and returns the
validation view of the metric table as ``val_<name>`` (``val_success``, ``val_median_final_distance``,
``val_n``), which the loop adds to the attempt's record.
"""

from __future__ import annotations

import logging
from pathlib import Path

from torchtraj.errors import ConfigError, StoreError
from torchtraj.evaluation.evaluate import evaluate_cases
from torchtraj.evaluation.match import check_testset_matches
from torchtraj.evaluation.metric_table import values
from torchtraj.evaluation.testset import load_testset
from torchtraj.learning.callbacks import IterationEnd, LoopCallback
from torchtraj.learning.progress import ValidationSettings
from torchtraj.policy import TrainedPolicy
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import ControlSystem

__all__ = ["ValidationCallback"]

log = logging.getLogger("torchtraj.evaluation")


class ValidationCallback(LoopCallback):
    """The current policy on a few test starts every ``settings.every`` attempts (a
    :class:`ValidationSettings` or its dict)."""

    def __init__(self, settings: ValidationSettings | dict):
        self.settings = ValidationSettings.from_dict(settings)
        if self.settings is None:
            raise ConfigError("ValidationCallback needs validation settings (testset, every, limit)")
        self._cases = None

    @classmethod
    def for_run(cls, settings: ValidationSettings | dict | None, system: ControlSystem,
                problem: PointToPointProblem) -> ValidationCallback | None:
        """The callback with its test set read now (for reading only; the run uses these cases), or
        None without settings: a missing or damaged test set, or one of another system or goal, stops
        a fit before anything is written, not at the first validation."""
        settings = ValidationSettings.from_dict(settings)
        if settings is None:
            return None
        callback = cls(settings)
        try:
            cases = callback.cases()
        except StoreError as exc:
            raise ConfigError(f"validation.testset: {exc}") from exc
        check_testset_matches(settings.testset, cases, system, problem, policy="this run (validation.testset)")
        return callback

    def cases(self):
        """The first ``limit`` cases of the test set (read once)."""
        if self._cases is None:
            if not Path(self.settings.testset).is_dir():
                raise ConfigError(f"validation.testset {self.settings.testset!r} is not a directory; build it "
                                  "with `torchtraj testset`")
            cases = load_testset(self.settings.testset)
            self._cases = cases if self.settings.limit is None else cases[: int(self.settings.limit)]
        return self._cases

    def hparams(self) -> dict:
        return {"validation": self.settings.to_dict()}

    def evaluate(self, approximator, system, problem, handover=None) -> dict:
        """``val_<name>`` of the current policy for each metric of the validation view (metric_table)."""
        s = self.settings
        policy = TrainedPolicy(approximator, system, problem, handover).closed_loop(s.handover)
        table, _ = evaluate_cases(policy, self.cases(), system, problem, handover=s.handover, rtol=s.rtol,
                                  atol=s.atol, n_grid=s.n_grid, progress=False)
        return {f"val_{name}": value for name, value in values("validation", table).items()}

    def on_iteration_end(self, state: IterationEnd) -> dict:
        """The validation metrics after a due attempt of a fitted approximator (else none)."""
        if not getattr(state.approximator, "is_fitted", False) or not self.settings.due(state.attempt, state.last):
            return {}
        metrics = self.evaluate(state.approximator, state.system, state.problem, state.handover)
        log.info("attempt %d: validation success %.0f %% of %d starts, median final distance %.3g", state.attempt,
                 100 * metrics["val_success"], metrics["val_n"], metrics["val_median_final_distance"])
        return metrics
