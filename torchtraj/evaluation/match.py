"""Whether a policy and a test set belong together (the system, its dimensions and the goal), checked
before an evaluation simulates anything or writes a file.

A trajectory store made by ``torchtraj testset`` records the system (alias or class path and its
arguments) and the problem it was solved for (``provenance["solver"]``); a list of trajectories
records only its dimensions.  :func:`check_testset_matches` compares them with the system and
problem the evaluation resolved and raises a :class:`~torchtraj.errors.ConfigError` that describes
both.  The test set's system class is never imported: a built-in one is rebuilt from
:data:`torchtraj.systems.SYSTEMS`, any other is compared by its class path and the arguments stored.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.systems import SYSTEMS, ControlSystem, system_path
from torchtraj.validation import jsonable

__all__ = ["check_testset_matches", "testset_provenance"]


def testset_provenance(testset) -> dict:
    """The provenance of a trajectory store (a directory or a ``TrajectoryStore``), ``{}`` for anything
    else (a list of trajectories) or a store that records none; read-only."""
    if isinstance(testset, (str, os.PathLike)):
        from torchtraj.ocp.store import MANIFEST

        try:
            data = json.loads((Path(testset) / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}  # the store's own reader reports a damaged manifest
        provenance = data.get("provenance") if isinstance(data, dict) else None
        return provenance if isinstance(provenance, dict) else {}
    provenance = getattr(testset, "provenance", None)
    return provenance if isinstance(provenance, dict) else {}


def _goal_text(goal) -> str:
    return "[" + ", ".join("free" if not np.isfinite(v) else f"{float(v):g}" for v in goal) + "]"


def _describe(path: str, args: dict, n_x, n_u, goal) -> str:
    dims = f"n_x={n_x}, n_u={n_u}" if n_x is not None else "dimensions unknown"
    goal_text = _goal_text(goal) if goal is not None else "unknown"
    return f"{path} {json.dumps(jsonable(args), sort_keys=True)} ({dims}, goal {goal_text})"


def check_testset_matches(testset, cases, system: ControlSystem, problem, *, policy: str = "the policy",
                          compare_args: bool = True) -> None:
    """Refuse to evaluate a policy for ``system`` / ``problem`` on ``testset`` (its ``cases``, loaded)
    when the test set was made for another system class, other constructor arguments (with
    ``compare_args``: not when the evaluation overrides the system on purpose), other dimensions or
    another goal; the :class:`ConfigError` describes both."""
    first = cases[0].trajectory if cases else None
    ts_n_x = None if first is None else int(np.shape(first.x)[-1])
    ts_n_u = None if first is None else int(np.shape(first.u)[-1])
    solver = testset_provenance(testset).get("solver") or {}
    ts_path, ts_args, ts_goal, builtin = "an unnamed system", {}, None, None
    ref = solver.get("system") if isinstance(solver, dict) else None
    if isinstance(ref, str) and ref:
        ts_args = dict(solver.get("system_config") or {})
        builtin = SYSTEMS.get(ref) or next((cls for cls in SYSTEMS.values() if system_path(cls) == ref), None)
        ts_path = system_path(builtin) if builtin is not None else ref
        if builtin is not None:
            try:
                ts_args = builtin(**ts_args).config()
            except (TypeError, ValueError, KeyError) as exc:
                raise ConfigError(f"testset {testset}: its system {ref} with {ts_args} cannot be rebuilt ({exc})") \
                    from None
        ts_problem = solver.get("problem")
        if isinstance(ts_problem, dict) and ts_problem.get("x_goal") is not None:
            ts_goal = np.asarray([np.nan if v is None else v for v in ts_problem["x_goal"]], dtype=np.float64)
    run_path, run_args = system_path(system), jsonable(system.config())
    goal = np.asarray(problem.x_goal, dtype=np.float64)
    reasons = []
    if ref and ts_path != run_path:
        reasons.append("another system")
    elif ref and compare_args:
        given = jsonable(ts_args)  # a built-in system's full arguments; another's as the store records them
        if (given != run_args) if builtin is not None else any(run_args.get(k) != v for k, v in given.items()):
            reasons.append("other system arguments")
    if ts_n_x is not None and (ts_n_x, ts_n_u) != (system.n_x, system.n_u):
        reasons.append("other dimensions")
    if ts_goal is not None and (ts_goal.shape != goal.shape or not np.allclose(ts_goal, goal, rtol=1e-9, atol=1e-12,
                                                                             equal_nan=True)):
        reasons.append("another goal")
    if reasons:
        raise ConfigError(
            f"testset {testset} does not belong to {policy} ({' and '.join(reasons)}): the test set was solved for "
            f"{_describe(ts_path, ts_args, ts_n_x, ts_n_u, ts_goal)}, the policy is evaluated for "
            f"{_describe(run_path, run_args, system.n_x, system.n_u, goal)}; make a test set for the policy's "
            "system (`torchtraj testset --system ...`) or evaluate a policy of the test set's")
