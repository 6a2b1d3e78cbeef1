"""torchtraj: learn near-optimal state-feedback policies from optimal trajectories."""

import os

# Idle OpenMP threads spin by default; on small machines running several processes (a study's
# workers, the simulator's many small kernels) that slows torch 10-100x.  Set before torch loads;
# an explicit setting of the user's wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from torchtraj import errors  # noqa: E402
from torchtraj.problem import PointToPointProblem  # noqa: E402

__version__ = "0.1.0"

__all__ = ["PointToPointProblem", "__version__", "errors", "load_policy"]


def load_policy(run_dir, attempt=None, budget=None):
    """The policy a learning run produced; see :func:`torchtraj.policy.load_policy`."""
    from torchtraj.policy import load_policy as _load_policy

    return _load_policy(run_dir, attempt=attempt, budget=budget)
