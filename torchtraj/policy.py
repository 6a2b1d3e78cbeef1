"""Loading a learned policy from a run directory, usable without the CLI.

    policy = torchtraj.load_policy("runs/manutec_r3_gp")
    u = policy(x)                                  # (B, n_x) -> (B, n_u), approximator mean, clipped
    closed_loop = policy.closed_loop(handover=True)  # a simulation Policy with the LQR-PI hand-over
"""

from __future__ import annotations

import csv
from pathlib import Path

import torch

from approximators import Approximator
from torchtraj.errors import ConfigError, StoreError
from torchtraj.learning.rundir import RunDirectory
from torchtraj.problem import PointToPointProblem
from torchtraj.simulation import LearnedPolicy, Policy, SwitchedPolicy, design_lqr_pi
from torchtraj.systems import ControlSystem, make_system
from torchtraj.validation import as_tensor, check_matrix


class TrainedPolicy:
    """A learned state feedback: ``u = clip(mean(x))`` for ``x (B, n_x)`` -> ``(B, n_u)``.

    ``system`` and ``problem`` are the ones the run learned for; ``approximator`` gives
    access to the posterior (variances) as well.
    """

    def __init__(self, approximator: Approximator, system: ControlSystem, problem: PointToPointProblem):
        self.approximator, self.system, self.problem = approximator, system, problem

    def __call__(self, x) -> torch.Tensor:
        x = as_tensor(x, "x")
        check_matrix(x, self.system.n_x, "x")
        with torch.no_grad():
            return self.problem.control_box.clip(self.approximator.predict_mean(x))

    def closed_loop(self, handover: bool = False, c_in: float = 0.15, c_out: float = 0.6, **lqr) -> Policy:
        """The policy for :func:`torchtraj.simulation.simulate`; with ``handover`` the paper's
        switch to the LQR-designed PI controller near the goal (``lqr``: weights for
        :func:`~torchtraj.simulation.design_lqr_pi`)."""
        learned = LearnedPolicy(self.approximator, self.problem.control_box)
        if not handover:
            return learned
        pi = design_lqr_pi(self.system, self.problem.x_goal, self.problem.u_goal, **lqr)
        return SwitchedPolicy(learned, pi, c_in=c_in, c_out=c_out)


def attempt_for_budget(run_dir: str | Path, budget: int) -> int:
    """The (0-based) attempt after which the run at ``run_dir`` held ``budget`` successful
    trajectories, read from its ``log.csv``; a :class:`ConfigError` if it never did."""
    if int(budget) < 1:
        raise ConfigError(f"budget must be at least 1, got {budget}")
    run = RunDirectory(run_dir)
    if not run.log.is_file():
        raise StoreError(f"{run.log}: no log; is {run.root} a torchtraj run directory?")
    with open(run.log, newline="") as fh:
        for row in csv.DictReader(fh):
            if int(row["successes"]) >= int(budget):
                return int(row["attempt"])
    raise ConfigError(f"{run.root} never reached {budget} successful trajectories; continue it with a larger "
                      "budget or pick a smaller one")


def load_policy(run_dir: str | Path, attempt: int | None = None, budget: int | None = None) -> TrainedPolicy:
    """The policy a run learned: after its last iteration, after ``attempt`` (0-based), or after
    the attempt that completed ``budget`` successful trajectories (per-attempt approximators
    are kept, so a learning curve needs no retraining)."""
    run = RunDirectory(run_dir)
    if attempt is not None and budget is not None:
        raise ConfigError("give attempt or budget, not both")
    info = run.read_info_checked()
    system = make_system(info["system"], **info["system_config"])
    problem = PointToPointProblem.from_dict(info["problem"])
    if budget is not None:
        attempt = attempt_for_budget(run.root, budget)
    path = run.latest_approximator if attempt is None else run.approximator_at(attempt)
    if not path.is_file():
        raise StoreError(f"{path}: no approximator saved for attempt {attempt}")
    return TrainedPolicy(Approximator.load(path), system, problem)
