"""Direct collocation: LQ problems against Riccati, the Manutec r3 optimum and its co-states."""

import numpy as np
import pytest
import scipy.linalg as sl
from scipy.linalg import expm

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.transcription import radau_matrices, radau_points
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import DoubleIntegrator, ManutecR3

A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])
Q = np.diag([1.0, 0.5])
R = np.array([[0.2]])
X0 = np.array([1.0, -0.5])
HORIZON = 3.0


@pytest.fixture(scope="module")
def lq():
    """Double integrator, cost x'Qx + u'Ru over [0, 3] plus x(T)'P x(T) with P from the CARE:
    then V(x, t) = x'Px exactly, lambda(t) = 2 P x(t) and u = -R^-1 B'P x."""
    system = DoubleIntegrator(u_max=100.0, x_max=(100.0, 100.0))
    P = sl.solve_continuous_are(A, B, Q, R)
    problem = PointToPointProblem(x_start=X0, x_goal=[None, None], state_box=system.state_box,
                                  control_box=system.control_box, final_time=HORIZON, Q=Q, R=R, Q_f=P)
    return system, problem, P


@pytest.mark.parametrize("method, intervals, tol_lam, tol_cost", [
    ("trapezoidal", 40, 4e-3, 3e-3),
    ("hermite_simpson", 20, 3e-5, 1e-5),
    ("radau", 20, 3e-4, 1e-6),
])
def test_lq_costates_and_cost_match_riccati(lq, method, intervals, tol_lam, tol_cost):
    system, problem, P = lq
    traj = DirectCollocation(system, problem, method=method, intervals=intervals,
                             ipopt_options={"tol": 1e-12}).solve(X0)
    assert traj.success, traj.status
    exact_cost = X0 @ P @ X0
    assert abs(traj.cost - exact_cost) / exact_cost < tol_cost
    lam_exact = 2 * traj.x @ P
    scale = np.abs(lam_exact).max()
    assert np.abs(traj.costate - lam_exact).max() / scale < tol_lam
    # lambda(0) from the start constraint's multiplier is dJ*/dx_start of the discrete problem
    assert np.abs(traj.costate[0] - 2 * P @ X0).max() / scale < tol_lam
    assert np.allclose(traj.t[[0, -1]], [0.0, HORIZON])


def test_lq_costate_convergence_orders(lq):
    """Hermite-Simpson co-states converge at 4th order, trapezoidal at 2nd (errors vs Riccati)."""
    system, problem, P = lq

    def error(method, n):
        traj = DirectCollocation(system, problem, method=method, intervals=n,
                                 ipopt_options={"tol": 1e-12}).solve(X0)
        return np.abs(traj.costate - 2 * traj.x @ P).max()

    assert error("hermite_simpson", 10) / error("hermite_simpson", 20) > 12
    assert error("trapezoidal", 20) / error("trapezoidal", 40) > 3.5


@pytest.mark.parametrize("method, intervals, tol_x, tol_u, tol_lam", [
    ("trapezoidal", 60, 4e-3, 0.15, 5e-3),
    ("hermite_simpson", 20, 4e-4, 0.025, 4e-3),
    ("radau", 10, 2e-4, 5e-3, 1.2e-2),
])
def test_lq_interpolation_matches_closed_loop_solution(lq, method, intervals, tol_x, tol_u, tol_lam):
    system, problem, P = lq
    K = np.linalg.solve(R, B.T @ P)
    traj = DirectCollocation(system, problem, method=method, intervals=intervals,
                             ipopt_options={"tol": 1e-12}).solve(X0)
    t = np.linspace(0.0, HORIZON, 97)
    exact = np.stack([expm((A - B @ K) * s) @ X0 for s in t])
    assert np.abs(traj.state_at(t) - exact).max() < tol_x
    assert np.abs(traj.control_at(t)[:, 0] + exact @ K[0]).max() < tol_u
    assert np.abs(traj.costate_at(t) - 2 * exact @ P).max() < tol_lam
    # sample(): evenly spaced, end points included, consistent with state_at
    ts, xs, us = traj.sample(40)
    assert ts.shape == (40,) and xs.shape == (40, 2) and us.shape == (40, 1)
    assert ts[0] == 0.0 and ts[-1] == traj.final_time
    np.testing.assert_allclose(xs[0], X0, atol=1e-9)
    np.testing.assert_allclose(xs[7], traj.state_at(ts[7]))
    # grid values are reproduced at the grid
    np.testing.assert_allclose(traj.state_at(traj.t), traj.x, atol=1e-12)


def test_radau_quadrature_and_differentiation():
    for d in (1, 2, 3, 5):
        D, w = radau_matrices(d)
        pts = radau_points(d)
        assert D.shape == (d + 1, d) and pts[-1] == pytest.approx(1.0)
        # D differentiates polynomials of degree <= d exactly: p(tau) = tau^d
        np.testing.assert_allclose((pts**d) @ D, d * pts[1:] ** (d - 1), atol=1e-10)
        # the quadrature integrates tau^(2d-2) exactly
        np.testing.assert_allclose(w @ pts[1:] ** (2 * d - 2), 1.0 / (2 * d - 1), atol=1e-12)


@pytest.fixture(scope="module")
def robot():
    return ManutecR3()


def test_manutec_costate0_matches_finite_difference_gradient(robot):
    solver = DirectCollocation(robot, robot.point_to_point(), method="hermite_simpson", intervals=25,
                               ipopt_options={"tol": 1e-12})
    traj = solver.solve(robot.x0)
    assert traj.success, traj.status
    eps, grad = 1e-5, np.zeros(6)
    for i in range(6):
        step = np.zeros(6)
        step[i] = eps
        plus, minus = solver.solve(robot.x0 + step, warm_start=traj), solver.solve(robot.x0 - step, warm_start=traj)
        assert plus.success and minus.success
        grad[i] = (plus.cost - minus.cost) / (2 * eps)
    assert np.linalg.norm(traj.costate[0] - grad) / np.linalg.norm(grad) < 1e-4
    # the optimum has active joint-rate bounds, and co-states stay finite along them
    assert np.any(np.isclose(np.abs(traj.x[:, 3]), 3.1, atol=1e-6))
    assert np.all(np.isfinite(traj.costate))


def test_manutec_interior_costates_match_the_value_gradient_of_the_remaining_problem(robot):
    """Principle of optimality: the problem is autonomous with free t_f, so lambda(t_k) is
    dJ*/dx of the problem started at x(t_k); that gradient is the exact lambda(0) of a new solve."""
    solver = DirectCollocation(robot, robot.point_to_point(), method="hermite_simpson", intervals=30,
                               ipopt_options={"tol": 1e-10})
    traj = solver.solve(robot.x0)
    for k in (15, 30):
        rest = solver.solve(np.clip(traj.x[k], robot.state_box.lower, robot.state_box.upper))
        assert rest.success
        assert rest.final_time == pytest.approx(traj.final_time - traj.t[k], abs=1e-4)
        err = np.linalg.norm(traj.costate[k] - rest.costate[0]) / np.linalg.norm(rest.costate[0])
        assert err < 3e-3, (k, err)


def test_manutec_optimum_agrees_across_transcriptions(robot):
    """Costs of the finer grids agree to 1e-4 relative; final times to 1e-4 s."""
    problem = robot.point_to_point()
    results = {}
    for method, intervals in (("hermite_simpson", 50), ("radau", 25), ("trapezoidal", 200)):
        traj = DirectCollocation(robot, problem, method=method, intervals=intervals).solve(robot.x0)
        assert traj.success, (method, traj.status)
        results[method] = traj
    costs = np.array([t.cost for t in results.values()])
    assert (costs.max() - costs.min()) / costs.min() < 1e-4
    tfs = np.array([t.final_time for t in results.values()])
    assert tfs.max() - tfs.min() < 1e-4
    assert 0.4 < tfs[0] < 0.6  # "roughly half a second"
    for traj in results.values():
        np.testing.assert_allclose(traj.x[0], robot.x0, atol=1e-9)
        np.testing.assert_allclose(traj.x[-1], robot.x_goal, atol=1e-7)
        assert robot.control_box.contains(traj.u, tol=1e-7).all()
        # cost = t_f + 1e-3 * integral |u|^2, the integral recomputed from the interpolant
        t = np.linspace(0, traj.final_time, 4001)
        integral = np.trapezoid(np.sum(traj.control_at(t) ** 2, axis=1), t)
        assert abs(traj.final_time + 1e-3 * integral - traj.cost) < 2e-4
        assert np.isclose(traj.lagrange_cost, traj.cost - traj.final_time)


def test_warm_start_reuses_duals_and_saves_iterations(robot):
    solver = DirectCollocation(robot, robot.point_to_point(), method="hermite_simpson", intervals=30)
    base = solver.solve(robot.x0)
    direction = np.array([1.0, -1.0, 0.5, 0.0, 0.3, -0.2])
    near = robot.x0 + 0.05 * direction / np.linalg.norm(direction)
    cold, warm = solver.solve(near), solver.solve(near, warm_start=base)
    assert cold.success and warm.success
    assert warm.settings["warm_start"] and not cold.settings["warm_start"]
    assert warm.iterations < cold.iterations
    assert abs(warm.cost - cold.cost) / cold.cost < 1e-6
    # a trajectory from another grid seeds the primal values only
    other = DirectCollocation(robot, robot.point_to_point(), method="radau", intervals=10).solve(robot.x0)
    seeded = solver.solve(near, warm_start=other)
    assert seeded.success and not seeded.settings["warm_start"]
    assert abs(seeded.cost - cold.cost) / cold.cost < 1e-6


def test_settings_and_provenance_are_recorded(robot):
    solver = DirectCollocation(robot, method="radau", intervals=8, degree=2)
    traj = solver.solve()
    assert traj.method == "radau" and traj.degree == 2
    assert traj.settings["intervals"] == 8 and traj.settings["system"] == "ManutecR3"
    assert traj.settings["ipopt_options"]["print_level"] == 0
    np.testing.assert_array_equal(traj.x_start, robot.x0)
    assert traj.t.shape == (8 * 2 + 1,) and traj.x.shape == (17, 6) and traj.u.shape == (17, 3)
    assert traj.costate.shape == (17, 6) and traj.xdot.shape == (17, 6)
    assert traj.wall_time > 0 and traj.iterations > 0
    rebuilt = solver.spec().build()
    assert rebuilt.solve().cost == pytest.approx(traj.cost, rel=1e-9)


def test_bad_arguments_raise_typed_errors(robot):
    with pytest.raises(ConfigError, match="method"):
        DirectCollocation(robot, method="euler")
    with pytest.raises(ConfigError, match="intervals"):
        DirectCollocation(robot, intervals=0)
    with pytest.raises(ConfigError, match="IPOPT rejected"):
        DirectCollocation(DoubleIntegrator(), intervals=3, ipopt_options={"tol": "tight"})
    with pytest.raises(ShapeError, match="n_x"):
        DirectCollocation(robot, DoubleIntegrator().point_to_point())
    solver = DirectCollocation(DoubleIntegrator(), intervals=3)
    with pytest.raises(ShapeError, match="x_start"):
        solver.solve([1.0, 2.0, 3.0])
    traj = solver.solve()
    with pytest.raises(ShapeError, match="t"):
        traj.state_at(np.zeros((2, 2)))
