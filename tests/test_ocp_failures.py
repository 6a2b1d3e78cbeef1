"""Failed solves come back as values (success=False with the reason), never as exceptions."""

import numpy as np
import pytest

from torchtraj.ocp import DirectCollocation
from torchtraj.systems import DoubleIntegrator


class SqrtIntegrator(DoubleIntegrator):
    """``vdot = a + sqrt(p - 0.5)``: NaN wherever ``p < 0.5`` (the default guess goes there)."""

    def rhs(self, x, u, ops):
        return [x[1], u[0] + ops.sqrt(x[0] - 0.5)]


class RaisingSolver(DirectCollocation):
    def _make_solver(self, options):
        real = super()._make_solver(options)

        class Exploding:
            def __call__(self, **kwargs):
                raise RuntimeError("evaluation exploded")

            def stats(self):
                return real.stats()

        return Exploding()


@pytest.fixture(scope="module")
def system():
    return DoubleIntegrator()


def _is_failure(traj, pattern):
    assert traj.success is False
    assert pattern in traj.status, traj.status
    assert traj.x_start.shape == (2,)


def test_start_outside_the_box_is_a_failure(system):
    traj = DirectCollocation(system, intervals=5).solve([9.0, 0.0])
    _is_failure(traj, "outside the state box")
    assert "'p'" in traj.status and traj.t.shape == (0,) and np.isnan(traj.cost)


def test_non_finite_start_is_a_failure(system):
    traj = DirectCollocation(system, intervals=5).solve([np.nan, 0.0])
    _is_failure(traj, "not finite")


def test_maximum_iterations_is_a_failure_with_the_last_iterate(system):
    traj = DirectCollocation(system, intervals=10, ipopt_options={"max_iter": 2}).solve([1.0, 0.0])
    _is_failure(traj, "Maximum_Iterations_Exceeded")
    assert traj.iterations == 2 and traj.x.shape == (21, 2)  # the last iterate is kept


def test_infeasible_problem_is_a_failure(system):
    # from (1, 0) to rest at 0 with |a| <= 1 takes t_f >= 2; allow at most 0.5 s
    problem = system.point_to_point().replace(final_time_bounds=(0.1, 0.5))
    traj = DirectCollocation(system, problem, intervals=10).solve([1.0, 0.0])
    _is_failure(traj, "Infeasible_Problem_Detected")


def test_failed_restoration_phase_is_a_failure(system):
    # the infeasible problem sends IPOPT into its restoration phase; allowing it no
    # iterations there makes the restoration fail, long before max_iter (IPOPT reports
    # this under its iteration-limit status)
    problem = system.point_to_point().replace(final_time_bounds=(0.1, 0.5))
    traj = DirectCollocation(system, problem, intervals=10, ipopt_options={"max_resto_iter": 0}).solve([1.0, 0.0])
    _is_failure(traj, "Maximum_Iterations_Exceeded")
    assert traj.iterations < 50


def test_nan_in_the_dynamics_is_a_failure():
    sqrt_system = SqrtIntegrator()
    traj = DirectCollocation(sqrt_system, intervals=10).solve([1.0, 0.0])
    _is_failure(traj, "Invalid_Number_Detected")


def test_solver_exception_is_a_failure(system):
    traj = RaisingSolver(system, intervals=5).solve([1.0, 0.0])
    _is_failure(traj, "evaluation exploded")


def test_the_solver_recovers_after_failures(system):
    solver = DirectCollocation(system, intervals=10)
    assert not solver.solve([9.0, 0.0]).success
    good = solver.solve([1.0, 0.0])
    bad = solver.solve([1.0, 0.0], warm_start=solver.solve([np.nan, 0.0]))  # empty warm start: ignored
    assert good.success and bad.success and bad.cost == pytest.approx(good.cost, rel=1e-8)
