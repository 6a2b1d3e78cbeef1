"""Does an exported law fly like the library's?  The evaluation's closed loop, twice, start by start.

    report = closed_loop_agreement(load_policy(run), "policy.pt2", x0)   # x0 (B, n_x)
    report.same_events, report.max_final_difference

Both closed loops are the one the evaluation simulates (dopri5, the run's LQR-PI hand-over, box and
goal events): once with the approximator's mean, once with the exported file's law in its place.
``scripts/exported_closed_loop.py`` runs it from the starts of a stored test set.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch

__all__ = ["ClosedLoopAgreement", "closed_loop_agreement"]


@dataclass(frozen=True)
class ClosedLoopAgreement:
    """Per-start outcomes of the library's and the exported law's closed loops.

    ``library_events``, ``exported_events``: the event of each start (``B`` strings);
    ``final_difference (B,)``: ``max |x_final_exported - x_final_library|``;
    ``time_difference (B,)``: the same for the event times.
    """

    library_events: list[str]
    exported_events: list[str]
    final_difference: torch.Tensor
    time_difference: torch.Tensor

    @property
    def same_events(self) -> bool:
        return self.library_events == self.exported_events

    @property
    def max_final_difference(self) -> float:
        return float(self.final_difference.max()) if len(self.final_difference) else 0.0

    @property
    def max_time_difference(self) -> float:
        return float(self.time_difference.max()) if len(self.time_difference) else 0.0


class _LawAsApproximator:
    """The file's law where the learned-policy wrapper expects an approximator's mean."""

    def __init__(self, law):
        self.law = law

    def predict_mean(self, x: torch.Tensor) -> torch.Tensor:
        return self.law(x)


def closed_loop_agreement(policy, exported: str | os.PathLike, x0: torch.Tensor, horizon: float = 10.0,
                          handover: bool = True, **settings) -> ClosedLoopAgreement:
    """Simulate ``policy`` (a :class:`torchtraj.policy.TrainedPolicy`) and the law in ``exported``
    (a file of :meth:`TrainedPolicy.export`) from the starts ``x0 (B, n_x)`` for ``horizon`` seconds;
    ``settings`` override the run's hand-over settings in both (as in ``policy.closed_loop``).
    """
    from torchtraj.exported import load_exported
    from torchtraj.simulation import LearnedPolicy, simulate

    problem, system = policy.problem, policy.system
    x0 = torch.as_tensor(x0, dtype=torch.float64)
    goal = torch.as_tensor(problem.x_goal, dtype=x0.dtype)
    learned = LearnedPolicy(_LawAsApproximator(load_exported(exported)), problem.control_box)
    exported_loop = (policy.handover.replace(**settings).build(system, learned, problem.x_goal, problem.u_goal)
                     if handover else learned)
    library = simulate(system, policy.closed_loop(handover=handover, **settings), x0, horizon, goal=goal)
    flown = simulate(system, exported_loop, x0, horizon, goal=goal)
    return ClosedLoopAgreement(list(library.event), list(flown.event),
                               (flown.x_final - library.x_final).abs().amax(-1),
                               (flown.event_time - library.event_time).abs())
