"""Optimal trajectories: direct collocation with IPOPT, co-states, parallel solves, a store."""

from torchtraj.ocp.collocation import DirectCollocation, SolverSpec
from torchtraj.ocp.trajectory import Trajectory

__all__ = ["DirectCollocation", "SolverSpec", "Trajectory", "solve_many"]


def solve_many(*args, **kwargs):
    """See :func:`torchtraj.ocp.parallel.solve_many`."""
    from torchtraj.ocp.parallel import solve_many as _solve_many

    return _solve_many(*args, **kwargs)
