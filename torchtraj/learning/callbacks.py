"""What the learning loop calls after every iteration: the interface, not what is done with it.

    class Printer(LoopCallback):
        def on_iteration_end(self, state):
            print(state.attempt, state.record["status"])
            return {}                                   # or {"my_metric": 0.5}: into the record

    LearningLoop(..., callbacks=[Printer()]).run()

A callback returns the numbers to add to the attempt's record (``log.csv`` and the run's logger
get them); :meth:`LoopCallback.hparams` adds its settings to the logger's hyperparameters.  The
loop runs every callback with the random-number state saved and restored around it, so a callback
changes nothing the run learns.  The validation on a few test starts
(:class:`torchtraj.evaluation.progress.ValidationCallback`) is one, built by
:func:`torchtraj.experiment.fit`; the loop itself knows no evaluation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torchtraj.problem import PointToPointProblem
from torchtraj.simulation.handover import Handover
from torchtraj.systems import ControlSystem

__all__ = ["IterationEnd", "LoopCallback"]


@dataclass(frozen=True)
class IterationEnd:
    """What a callback sees after an iteration (to read; the loop's objects, not copies).

    Args:
        attempt: the (0-based) attempt just completed.
        last: whether it is the run's last (the budget is reached).
        record: the attempt's record so far (status, cost, timings, ...).
        approximator: the approximator after this attempt's fit.
        system, problem, handover: what the run learns for (``handover`` as recorded, or None).
        run_dir: the run directory.
    """

    attempt: int
    last: bool
    record: Mapping[str, Any]
    approximator: Any
    system: ControlSystem
    problem: PointToPointProblem
    handover: Handover | None
    run_dir: Path


class LoopCallback:
    """The base of a learning-loop callback (override what you need)."""

    def hparams(self) -> dict:
        """Settings to record among the run's hyperparameters (the logger's ``hparams``)."""
        return {}

    def on_iteration_end(self, state: IterationEnd) -> dict:
        """Numbers to add to the attempt's record (``{}``: none)."""
        return {}
