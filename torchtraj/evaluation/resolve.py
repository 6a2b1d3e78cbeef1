"""Which policy, system, problem and hand-over an evaluation runs (one of the evaluation's four
jobs: test sets, policy resolution, simulation with metrics, files and figures).

A run directory brings its own system, problem and hand-over settings (``run.json``); explicit
arguments override them and a contradicting override is a :class:`ConfigError`.  Anything else
(a Policy, an approximator, an entry point ``"pkg.mod:attr"``) needs the system given.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path

from torchtraj.errors import ConfigError
from torchtraj.policy import TrainedPolicy, _resolve_problem, _resolve_system, load_policy
from torchtraj.problem import PointToPointProblem
from torchtraj.run import RunDirectory
from torchtraj.simulation import Handover, Policy, SwitchedPolicy
from torchtraj.simulation.handover import read_settings_file
from torchtraj.systems import ControlSystem, as_system

__all__ = ["ResolvedPolicy", "load_entry_point", "resolve", "resolve_policy"]

#: the hand-over settings that may be given one by one
HANDOVER_KEYS = ("Q_x", "Q_u", "Q_i", "c_in", "c_out", "exit_distance", "on_exit", "joint_indices")


@dataclass
class ResolvedPolicy:
    """What an evaluation simulates: ``closed_loop`` for ``system`` on ``problem``; ``handover`` the
    settings used (``None`` without hand-over)."""

    closed_loop: Policy
    system: ControlSystem
    problem: PointToPointProblem
    handover: Handover | None
    source: str


def load_entry_point(spec: str):
    """The object at ``"package.module:attribute"`` (a zero-argument factory is called)."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"policy {spec!r}: expected a run directory or an entry point 'package.module:attribute'")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"policy {spec!r}: cannot import {module_name!r} ({exc})") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(f"policy {spec!r}: {module_name!r} has no attribute {attr!r}") from None
    if callable(obj) and not isinstance(obj, Policy) and not hasattr(obj, "predict_mean") \
            and not hasattr(obj, "closed_loop"):
        obj = obj()  # a factory
    return obj


def _settings(handover: Handover | dict | str | None) -> Handover | dict | None:
    """Hand-over settings given as an object, a dict, or the path of a YAML file of them (read as the
    dict it holds: like a dict, it adjusts a run's settings; its keys are checked here)."""
    if not isinstance(handover, (str, os.PathLike)):
        return handover
    data = read_settings_file(handover)
    Handover.from_dict(data)  # unknown keys or values are an error now, naming the file's settings
    return data


def resolve(policy, system=None, problem=None, handover: bool = False,
            handover_settings: Handover | dict | str | None = None, *, attempt: int | None = None,
            budget: int | None = None, **overrides) -> ResolvedPolicy:
    """Resolve ``policy`` (run directory, entry point, TrainedPolicy, approximator or Policy) into the
    closed loop an evaluation simulates.

    ``system`` / ``problem`` override the run's (or give them, for a policy without a run);
    ``handover_settings`` (a :class:`Handover` replaces the run's settings; a dict or a YAML path of
    them adjusts them) and ``overrides`` (``c_in``,
    ``c_out``, ``exit_distance``, ``on_exit``, ``Q_x``, ...; ``None`` means "the run's") adjust the hand-over.
    ``attempt`` / ``budget`` pick an earlier approximator of a run directory (see :func:`torchtraj.load_policy`).
    """
    unknown = sorted(set(overrides) - set(HANDOVER_KEYS))
    if unknown:
        raise ConfigError(f"unknown hand-over setting(s) {unknown}; known: {list(HANDOVER_KEYS)}")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    settings = _settings(handover_settings)
    source = type(policy).__name__
    is_path = isinstance(policy, (str, os.PathLike))
    is_run = is_path and Path(policy).is_dir() and RunDirectory(policy).info.is_file()
    if is_path and not is_run and (":" not in str(policy) or Path(policy).exists()):
        why = "is a folder without run.json" if Path(policy).is_dir() else "is a file" if Path(policy).exists() \
            else "does not exist"
        raise ConfigError(f"policy {str(policy)!r}: {why}; expected a run directory "
                          "or an entry point 'package.module:attribute' (`torchtraj fit` makes run directories)")
    if (attempt is not None or budget is not None) and not is_run:
        what = repr(policy) if is_path else f"a {source}"
        raise ConfigError(f"attempt and budget select an approximator of a run directory; {what} is not one")
    if is_path:
        source = str(policy)
        if is_run:
            policy = load_policy(Path(policy), attempt, budget=budget, system=system, problem=problem,
                                 handover=settings)
            system = problem = settings = None  # applied
        else:
            policy = load_entry_point(str(policy))
    if isinstance(policy, TrainedPolicy):
        if system is not None or problem is not None or settings is not None:
            base = policy.handover
            if isinstance(settings, Handover):
                base = settings
            elif settings is not None:
                base = base.replace(**dict(settings))
            policy = TrainedPolicy(policy.approximator, _resolve_system(policy.system, system),
                                   _resolve_problem(policy.problem, problem), base)
        trained = policy
    elif isinstance(policy, Policy) or hasattr(policy, "predict_mean"):
        if system is None:
            raise ConfigError(f"evaluating a {type(policy).__name__} needs the system: give system "
                              "(an alias, a class path or class_path/init_args); a run directory brings its own")
        system = as_system(system)
        problem = _resolve_problem(system.point_to_point(), problem)
        if isinstance(policy, Policy):
            used = None
            if handover and not isinstance(policy, SwitchedPolicy):
                used = Handover.from_dict(settings).replace(**overrides)
                policy = used.build(system, policy, problem.x_goal, problem.u_goal)
            return ResolvedPolicy(policy, system, problem, _as_built(used, policy), source)
        trained = TrainedPolicy(policy, system, problem, settings)
    elif hasattr(policy, "closed_loop"):  # a trained-policy-like object of the user's
        trained = policy
    else:
        raise ConfigError(f"cannot make a policy from a {type(policy).__name__}: need a Policy, "
                          "an approximator with predict_mean, or a trained policy")
    closed = trained.closed_loop(handover=handover, **(overrides if handover else {}))
    used = trained.handover.replace(**overrides) if handover and hasattr(trained, "handover") else None
    return ResolvedPolicy(closed, trained.system, trained.problem, _as_built(used, closed), source)


def _as_built(settings: Handover | None, closed: Policy) -> Handover | None:
    """The settings with the radii and integrated positions the hand-over was built with
    (defaults resolved for the system), for the record."""
    if settings is None or not isinstance(closed, SwitchedPolicy):
        return settings
    return settings.replace(c_in=closed.c_in, c_out=closed.c_out, joint_indices=list(closed.pi.joint_indices))


def resolve_policy(policy, system: ControlSystem | str | None = None, handover: bool = False, *,
                   problem=None, handover_settings=None, **overrides) -> Policy:
    """The simulation :class:`Policy` of :func:`resolve` (see there)."""
    return resolve(policy, system, problem, handover, handover_settings, **overrides).closed_loop
