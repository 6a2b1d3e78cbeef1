"""Training solves with tightened velocity bounds (``Transcription(velocity_margin=...)``)."""

from __future__ import annotations

import numpy as np
import pytest

from torchtraj.errors import ConfigError
from torchtraj.learning import HermiteSimpson, Radau
from torchtraj.systems import DoubleIntegrator, ManutecR3


def test_only_the_declared_velocities_are_tightened():
    robot = ManutecR3()
    problem = robot.point_to_point()
    tight = HermiteSimpson(intervals=20, velocity_margin=0.05).training_problem(robot, problem)
    np.testing.assert_allclose(tight.state_box.upper[3:], 0.95 * problem.state_box.upper[3:], rtol=1e-15)
    np.testing.assert_allclose(tight.state_box.lower[3:], 0.95 * problem.state_box.lower[3:], rtol=1e-15)
    np.testing.assert_array_equal(tight.state_box.upper[:3], problem.state_box.upper[:3])
    np.testing.assert_array_equal(tight.state_box.lower[:3], problem.state_box.lower[:3])
    assert HermiteSimpson().training_problem(robot, problem) is problem
    assert "velocity_margin" not in HermiteSimpson().to_dict()
    assert Radau(velocity_margin=0.1).to_dict()["velocity_margin"] == 0.1


def test_the_solve_respects_the_tightened_bound_where_the_nominal_one_is_active():
    system = DoubleIntegrator(x_max=(5.0, 0.6))  # the time-optimal rest-to-rest move would reach v = 1
    problem = system.point_to_point()
    x0 = problem.x_start
    nominal = HermiteSimpson(intervals=30).build(system, problem).solve(x0)
    vmax = float(np.abs(nominal.x[:, 1]).max())
    bound = float(problem.state_box.upper[1])
    assert nominal.success
    margin = 0.2
    tight = HermiteSimpson(intervals=30, velocity_margin=margin).build(system, problem).solve(x0)
    assert tight.success
    if vmax > (1 - margin) * bound:  # the nominal optimum uses the velocity the margin takes away
        assert float(np.abs(tight.x[:, 1]).max()) <= (1 - margin) * bound + 1e-6
        assert tight.final_time > nominal.final_time
    else:
        pytest.fail(f"the nominal solve never comes near the velocity bound ({vmax} of {bound}): choose another margin")


@pytest.mark.parametrize("margin", [-0.1, 0.6, float("nan"), True, "0.1"])
def test_bad_margins_are_refused(margin):
    with pytest.raises(ConfigError, match="^velocity_margin must be a number in"):
        HermiteSimpson(velocity_margin=margin)
