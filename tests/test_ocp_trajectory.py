"""The Trajectory value object against closed forms: polynomial data that each scheme's interpolant
reproduces exactly, the failed-solve constructor, clipping, scalar shapes and the sampling rules."""

import numpy as np
import pytest

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.ocp.trajectory import Trajectory


def polynomial_trajectory(method: str, intervals: int = 4, degree: int = 3, t_f: float = 2.0,
                          slopes: bool = True) -> Trajectory:
    """x = (t^3, 1 - t) with its exact slopes, u = (t^2, 3) (u = t for Radau, whose control
    interpolant has one point fewer), co-state (2t, -t) on the scheme's grid."""
    from torchtraj.ocp.transcription import scheme_for

    t = t_f * scheme_for(method, degree).tau(intervals)
    x = np.stack([t**3, 1 - t], -1)
    xdot = np.stack([3 * t**2, -np.ones_like(t)], -1)
    u = np.stack([t**2 if method != "radau" or degree > 1 else t, np.full_like(t, 3.0)], -1)
    return Trajectory(t=t, x=x, u=u, costate=np.stack([2 * t, -t], -1), x_start=x[0], final_time=t_f,
                      cost=1.0, success=True, status="Solve_Succeeded", method=method,
                      xdot=xdot if slopes else None, degree=degree)


QUERIES = np.array([0.0, 0.13, 0.5, 0.77, 1.0, 1.31, 1.999, 2.0])


@pytest.mark.parametrize("method", ["hermite_simpson", "radau"])
def test_state_and_control_interpolants_are_exact_on_polynomials(method):
    traj = polynomial_trajectory(method)
    np.testing.assert_allclose(traj.state_at(QUERIES), np.stack([QUERIES**3, 1 - QUERIES], -1), atol=1e-12)
    np.testing.assert_allclose(traj.control_at(QUERIES), np.stack([QUERIES**2, np.full(8, 3.0)], -1), atol=1e-12)
    assert traj.points_per_interval == (2 if method == "hermite_simpson" else 3)


def test_trapezoidal_state_is_quadratic_from_the_slopes_and_control_linear():
    t = np.linspace(0.0, 2.0, 5)  # h = 0.5
    x = (t**2)[:, None]
    traj = Trajectory(t=t, x=x, u=(1 + 2 * t)[:, None], costate=np.zeros((5, 1)), x_start=x[0],
                      final_time=2.0, cost=0.0, success=True, status="ok", method="trapezoidal",
                      xdot=(2 * t)[:, None], degree=3)
    q = np.array([0.1, 0.6, 1.25, 1.9])
    np.testing.assert_allclose(traj.state_at(q)[:, 0], q**2, atol=1e-12)  # quadratic: exact
    np.testing.assert_allclose(traj.control_at(q)[:, 0], 1 + 2 * q, atol=1e-12)
    assert traj.points_per_interval == 1


def test_without_slopes_a_hermite_trajectory_falls_back_to_linear_interpolation():
    traj = polynomial_trajectory("hermite_simpson", slopes=False)
    grid = traj.t
    mid = (grid[3] + grid[4]) / 2
    expected = (traj.x[3] + traj.x[4]) / 2
    np.testing.assert_allclose(traj.state_at(mid), expected, atol=1e-12)
    assert abs(traj.state_at(mid)[0] - mid**3) > 1e-4  # the cubic is not reproduced: linear it is


def test_costate_is_piecewise_linear_and_queries_are_clipped():
    traj = polynomial_trajectory("hermite_simpson")
    np.testing.assert_allclose(traj.costate_at(QUERIES), np.stack([2 * QUERIES, -QUERIES], -1), atol=1e-12)
    # outside [0, t_f] every interpolant holds its end value
    np.testing.assert_allclose(traj.state_at([-1.0, 5.0]), traj.x[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(traj.control_at([-1.0, 5.0]), traj.u[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(traj.costate_at([-1.0, 5.0]), traj.costate[[0, -1]], atol=1e-12)


def test_scalar_and_vector_queries_have_the_documented_shapes():
    traj = polynomial_trajectory("hermite_simpson")
    assert traj.state_at(0.5).shape == (2,) and traj.state_at([0.5]).shape == (1, 2)
    assert traj.control_at(0.5).shape == (2,) and traj.costate_at(0.5).shape == (2,)
    assert traj.n_x == 2 and traj.n_u == 2
    with pytest.raises(ShapeError, match="scalar or shape"):
        traj.state_at(np.zeros((2, 2)))


def test_failed_solve_holds_empty_arrays_nan_cost_and_its_status():
    settings = {"tol": 1e-8}
    traj = Trajectory.failed([0.5, -1, 2], 2, "Infeasible_Problem_Detected", method="radau", settings=settings,
                             degree=5)
    assert traj.t.shape == (0,) and traj.x.shape == (0, 3) and traj.u.shape == (0, 2)
    assert traj.costate.shape == (0, 3)
    assert traj.x_start.dtype == np.float64 and traj.x_start.tolist() == [0.5, -1.0, 2.0]
    assert np.isnan(traj.final_time) and np.isnan(traj.cost)
    assert traj.success is False and traj.status == "Infeasible_Problem_Detected"
    assert traj.method == "radau" and traj.degree == 5 and traj.n_x == 3 and traj.n_u == 2
    assert traj.settings == settings and traj.settings is not settings  # a copy
    with pytest.raises(ShapeError, match="Infeasible_Problem_Detected"):
        traj.state_at(0.0)
    default = Trajectory.failed(np.zeros(2), 1, "Maximum_Iterations_Exceeded")
    assert default.method == "hermite_simpson" and default.degree == 3 and default.settings == {}


def test_sample_uniform_and_control_spaced():
    traj = polynomial_trajectory("hermite_simpson")
    t, x, u = traj.sample(5)
    np.testing.assert_allclose(t, [0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(x, traj.state_at(t)) and np.testing.assert_allclose(u, traj.control_at(t))
    # a control that changes at a constant rate (in every output that changes) is spaced uniformly
    lin = Trajectory(t=np.linspace(0, 1, 9), x=np.zeros((9, 1)), u=np.stack([np.linspace(0, 1, 9),
                     np.ones(9)], -1), costate=np.zeros((9, 1)), x_start=np.zeros(1), final_time=1.0, cost=0.0,
                     success=True, status="ok", method="hermite_simpson", xdot=np.zeros((9, 1)))
    np.testing.assert_allclose(lin.sample(11, spacing="control")[0], np.linspace(0, 1, 11), atol=1e-9)
    # a constant control has no rate at all: uniform as well
    const = Trajectory(t=lin.t, x=lin.x, u=np.ones((9, 2)), costate=lin.costate, x_start=lin.x_start,
                       final_time=1.0, cost=0.0, success=True, status="ok", method="hermite_simpson",
                       xdot=lin.xdot)
    np.testing.assert_allclose(const.sample(11, spacing="control")[0], np.linspace(0, 1, 11), atol=1e-12)
    with pytest.raises(ShapeError, match="n >= 2"):
        traj.sample(1)
    with pytest.raises(ConfigError, match="spacing"):
        traj.sample(5, spacing="random")


def test_control_spaced_times_invert_the_closed_form_density():
    """u1 linear over [0, 1] (span 2), u2 a ramp of span 3 on [0.5, 0.75] only: per unit time each
    output carries a total rate of 1, so the density is 0.5 (uniform) + 0.5 (u1 + u2) / 2, i.e.
    0.75 + 1 inside the ramp, and the samples are the inverse of that CDF."""
    t = np.linspace(0.0, 1.0, 9)  # Hermite-Simpson: nodes every 0.25, the ramp's kinks on nodes
    u = np.stack([2 * t - 1, 3 * np.clip((t - 0.5) / 0.25, 0.0, 1.0)], -1)
    traj = Trajectory(t=t, x=np.zeros((9, 1)), u=u, costate=np.zeros((9, 1)), x_start=np.zeros(1),
                      final_time=1.0, cost=0.0, success=True, status="ok", method="hermite_simpson",
                      xdot=np.zeros((9, 1)))
    levels = np.linspace(0.0, 1.0, 17)
    inverse = np.interp(levels, [0.0, 0.375, 0.8125, 1.0], [0.0, 0.5, 0.75, 1.0])
    times, _, controls = traj.sample(17, spacing="control")
    np.testing.assert_allclose(times, inverse, atol=2e-3)  # the 2000-point grid's resolution
    np.testing.assert_allclose(controls, traj.control_at(times))


def test_interpolation_edge_cases_and_defaults():
    two = Trajectory(t=np.array([0.0, 1.0]), x=np.array([[0.0], [2.0]]), u=np.array([[1.0], [3.0]]),
                     costate=np.array([[0.0], [1.0]]), x_start=np.zeros(1), final_time=1.0, cost=0.0,
                     success=True, status="ok", method="trapezoidal", xdot=np.array([[2.0], [2.0]]))
    np.testing.assert_allclose(two.state_at(0.25), [0.5])  # two grid points are enough to interpolate
    np.testing.assert_allclose(two.control_at(0.25), [1.5])
    assert two.sample(2)[0].tolist() == [0.0, 1.0]  # n = 2: the end points
    assert polynomial_trajectory("hermite_simpson").sample()[0].shape == (40,)  # docs/method.md: 40 points
    ints = Trajectory.failed([1, 2, 3], 1, "x")
    assert ints.x_start.dtype == np.float64
