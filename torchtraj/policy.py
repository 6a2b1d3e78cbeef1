"""Loading a learned policy from a run directory, usable without the CLI.

    policy = torchtraj.load_policy("runs/manutec_r3_gp")
    u = policy(x)                                  # (B, n_x) -> (B, n_u), approximator mean, clipped
    closed_loop = policy.closed_loop(handover=True)  # a simulation Policy with the LQR-PI hand-over

The system, the problem and the hand-over settings come from the run's ``run.json``; each can
be overridden explicitly (``load_policy(run, system=..., problem={...}, handover={...})``).  An
override that contradicts the run (another system, other dimensions) is a :class:`ConfigError`.
"""

from __future__ import annotations

import logging
import numbers
from pathlib import Path

import torch

from approximators import Approximator
from torchtraj.errors import ConfigError
from torchtraj.problem import PointToPointProblem
from torchtraj.run import RunDirectory
from torchtraj.simulation import Handover, LearnedPolicy, Policy
from torchtraj.systems import ControlSystem, as_system, system_path
from torchtraj.validation import as_tensor, check_matrix

log = logging.getLogger("torchtraj.policy")


class TrainedPolicy:
    """A learned state feedback: ``u = clip(mean(x))`` for ``x (B, n_x)`` -> ``(B, n_u)``.

    ``system`` and ``problem`` are the ones the run learned for; ``approximator`` gives
    access to the posterior (variances) as well; ``handover`` the run's hand-over settings.
    """

    def __init__(self, approximator: Approximator, system: ControlSystem, problem: PointToPointProblem,
                 handover: Handover | dict | None = None):
        self.approximator, self.system, self.problem = approximator, system, problem
        self.handover = Handover.from_dict(handover)

    def __call__(self, x) -> torch.Tensor:
        x = as_tensor(x, "x")
        check_matrix(x, self.system.n_x, "x")
        with torch.no_grad():
            u = self.approximator.predict_mean(x)
        u = torch.as_tensor(u).to(device=x.device, dtype=torch.result_type(x, u))
        return self.problem.control_box.clip(u)

    def closed_loop(self, handover: bool = False, **settings) -> Policy:
        """The policy for :func:`torchtraj.simulation.simulate`: the clipped approximator mean, and with
        ``handover`` the paper's switch to the LQR-designed PI controller near the goal.

        ``settings`` override the run's hand-over settings (:class:`~torchtraj.simulation.Handover`:
        ``Q_x``, ``Q_u``, ``Q_i``, ``c_in``, ``c_out``, ``exit_distance``, ``on_exit``,
        ``joint_indices``); the controller is designed at the problem's goal."""
        learned = LearnedPolicy(self.approximator, self.problem.control_box)
        if not handover:
            if settings:
                raise ConfigError(f"hand-over settings {sorted(settings)} given without handover=True")
            return learned
        return self.handover.replace(**settings).build(self.system, learned, self.problem.x_goal,
                                                       self.problem.u_goal)


    def export(self, out, overwrite: bool = False, **options):
        """Write this policy as a torch-only export file (:func:`torchtraj.export.export_policy`:
        the clipped mean, the hand-over gains, provenance and probes); returns the path."""
        from torchtraj.export import export_policy

        return export_policy(self, out, overwrite, **options)

    def controller(self, handover: bool = True, **settings):
        """A :class:`~torchtraj.exported.Controller` (``reset()``, ``step(x, dt) -> u``) of this
        policy with the evaluation's LQR-PI hand-over (``settings`` as in :meth:`closed_loop`)."""
        from torchtraj.controller import controller_from_policy

        return controller_from_policy(self, handover, **settings)


def _resolve_system(recorded: ControlSystem, override) -> ControlSystem:
    if override is None:
        return recorded
    system = as_system(override)
    if type(system) is not type(recorded) or (system.n_x, system.n_u) != (recorded.n_x, recorded.n_u):
        raise ConfigError(f"the run learned for {system_path(recorded)}; the system override "
                          f"{system_path(system)} contradicts it")
    if system.config() != recorded.config():
        log.info("system override: %r instead of the run's %r", system, recorded)
    return system


def _resolve_problem(recorded: PointToPointProblem, override) -> PointToPointProblem:
    if override is None:
        return recorded
    problem = override if isinstance(override, PointToPointProblem) else \
        PointToPointProblem.from_dict(dict(override), base=recorded)
    if (problem.n_x, problem.n_u) != (recorded.n_x, recorded.n_u):
        raise ConfigError(f"the problem override has n_x={problem.n_x}, n_u={problem.n_u} but the run learned "
                          f"n_x={recorded.n_x}, n_u={recorded.n_u}")
    return problem


def _check_index(name: str, value, minimum: int) -> int:
    """``value`` if it is an integer (not a bool, float or string) of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ConfigError(f"{name} must be an integer of at least {minimum}, got {value!r}")
    return int(value)


def attempt_for_budget(run_dir: str | Path, budget: int) -> int:
    """The (0-based) attempt after which the run at ``run_dir`` held ``budget`` successful
    trajectories, read from its ``log.csv``; a :class:`ConfigError` if it never did."""
    return RunDirectory(run_dir).attempt_for_budget(_check_index("budget", budget, 1))


def load_policy(run_dir: str | Path, attempt: int | None = None, *, budget: int | None = None, system=None,
                problem=None, handover: Handover | dict | None = None) -> TrainedPolicy:
    """The policy a run learned: after its last iteration, after ``attempt`` (0-based), or after the
    attempt that completed ``budget`` successful trajectories (per-attempt approximators are kept, so
    a learning curve needs no retraining).

    ``system`` (an instance, alias, class path or ``{class_path, init_args}``) must be the run's system
    class (other constructor arguments are allowed, e.g. another load); ``problem`` (a problem or a dict
    of overrides of the run's) must keep its dimensions; ``handover`` overrides hand-over settings.
    """
    if attempt is not None:
        attempt = _check_index("attempt", attempt, 0)
    if budget is not None:
        budget = _check_index("budget", budget, 1)
    run = RunDirectory(run_dir)
    info = run.read_info()
    trusted = () if system is None else (type(as_system(system)),)  # a system passed in is trusted
    resolved_system = _resolve_system(info.build_system(trusted), system)
    resolved_problem = _resolve_problem(info.build_problem(), problem)
    settings = info.build_handover()
    if isinstance(handover, Handover):
        settings = handover
    elif handover is not None:
        settings = settings.replace(**dict(handover))
    if attempt is not None and budget is not None:
        raise ConfigError("give attempt or budget, not both")
    if budget is not None:
        attempt = attempt_for_budget(run.root, budget)
    return TrainedPolicy(run.load_approximator(attempt), resolved_system, resolved_problem, settings)
