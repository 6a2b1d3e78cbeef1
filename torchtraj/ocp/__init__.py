"""Optimal trajectories: direct collocation with IPOPT, co-states, parallel solves, a store.

    from torchtraj.ocp import DirectCollocation
    solver = DirectCollocation(robot, robot.point_to_point(), method="hermite_simpson", intervals=50)
    traj = solver.solve(robot.x0)
    trajs = solve_many(solver, starts, executor="process")  # or solve_many(solver.spec(), starts)
"""

from torchtraj.ocp.collocation import DirectCollocation, SolverSpec
from torchtraj.ocp.parallel import solve_many
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.ocp.trajectory import Trajectory

__all__ = ["DirectCollocation", "SolverSpec", "Trajectory", "TrajectoryStore", "solve_many"]
