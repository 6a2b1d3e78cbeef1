"""torchtraj: learn near-optimal state-feedback policies from optimal trajectories."""

from torchtraj import errors
from torchtraj.problem import PointToPointProblem

__version__ = "0.1.0"

__all__ = ["PointToPointProblem", "__version__", "errors"]
