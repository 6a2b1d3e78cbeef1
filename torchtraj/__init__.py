"""torchtraj: learn near-optimal state-feedback policies from optimal trajectories."""

from torchtraj import errors
from torchtraj.problem import PointToPointProblem

__version__ = "0.1.0"

__all__ = ["PointToPointProblem", "__version__", "errors", "load_policy"]


def load_policy(run_dir, attempt=None):
    """The policy a learning run produced; see :func:`torchtraj.policy.load_policy`."""
    from torchtraj.policy import load_policy as _load_policy

    return _load_policy(run_dir, attempt)
