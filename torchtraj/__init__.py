"""torchtraj: learn near-optimal state-feedback policies from optimal trajectories.

Importing torchtraj changes nothing in the process (no environment variables, no matplotlib
backend, no thread counts).  The ``torchtraj`` command and the workers of
:mod:`torchtraj.parallel` apply the thread settings of :func:`torchtraj.runtime.configure_threads`;
a library user who runs many processes side by side calls it first thing (before torch loads).
"""

from torchtraj import errors
from torchtraj.version import __version__

__all__ = ["PointToPointProblem", "__version__", "errors", "load_policy"]


def __getattr__(name: str):
    if name == "PointToPointProblem":  # lazily: importing torchtraj does not load torch
        from torchtraj.problem import PointToPointProblem

        return PointToPointProblem
    raise AttributeError(f"module 'torchtraj' has no attribute {name!r}")


def load_policy(run_dir, attempt=None, **overrides):
    """The policy a learning run produced; see :func:`torchtraj.policy.load_policy`."""
    from torchtraj.policy import load_policy as _load_policy

    return _load_policy(run_dir, attempt, **overrides)
