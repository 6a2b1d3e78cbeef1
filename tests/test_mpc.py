"""The MPC ceiling: re-solving the OCP from the simulated state reaches the goal."""

import numpy as np
import pytest

from torchtraj.errors import ConfigError
from torchtraj.evaluation.mpc import mpc_ceiling, mpc_rollout, summarize_ceiling
from torchtraj.ocp import DirectCollocation
from torchtraj.systems import DoubleIntegrator


def test_mpc_on_the_double_integrator_reaches_the_goal_and_tracks_the_open_loop_optimum():
    system = DoubleIntegrator()
    problem = system.point_to_point()
    solver = DirectCollocation(system, problem, method="hermite_simpson", intervals=30)
    x_start = np.array([1.0, 0.0])
    open_loop = solver.solve(x_start)
    result = mpc_rollout(system, problem, solver, x_start, period=0.1, horizon=6.0)
    assert result.event == "reached_goal" and result.success and result.reached
    assert result.final_distance <= 1e-3 * (1 + 1e-9)
    # without disturbances MPC follows the optimal trajectory: it arrives near the optimal t_f
    assert result.end_time == pytest.approx(open_loop.final_time, rel=0.05)
    mid = len(result.t) // 2
    np.testing.assert_allclose(result.x[mid], open_loop.state_at(result.t[mid]), atol=2e-3)
    assert result.solves >= 10 and result.failed_solves == 0


def test_mpc_ceiling_summary_and_bad_input():
    system = DoubleIntegrator()
    problem = system.point_to_point()
    solver = DirectCollocation(system, problem, method="hermite_simpson", intervals=20)
    results = mpc_ceiling(system, problem, solver, [[1.0, 0.0], [-0.5, 0.5]], period=0.2, horizon=6.0)
    summary = summarize_ceiling(results)
    assert summary["n"] == 2 and summary["successes"] == 2 and summary["left_box"] == 0
    with pytest.raises(ConfigError):
        mpc_rollout(system, problem, solver, [1.0, 0.0], period=0.0)
    with pytest.raises(ConfigError):
        mpc_ceiling(system, problem, solver, [[1.0, 0.0]], references=[None, None])
