"""The MPC ceiling: re-solving the OCP from the simulated state reaches the goal."""

import numpy as np
import pytest
from scipy.integrate import quad

from torchtraj.errors import ConfigError
from torchtraj.evaluation.mpc import MPCResult, mpc_ceiling, mpc_rollout, summarize_ceiling
from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.systems import Box, DoubleIntegrator, ManutecR3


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


# --- the MPC loop itself, with a scripted stand-in for the OCP solver -------------------------------------
class ScriptedSolver:
    """Plans ``u(s) = control(s)`` on ``[0, t_f]`` in plan time ``s``; ``outcomes[k]`` says whether the
    k-th solve succeeds (later ones do).  Records what each solve was given."""

    def __init__(self, outcomes=(), control=lambda s: s, t_f=2.0):
        self.outcomes, self.control, self.t_f = list(outcomes), control, t_f
        self.calls = []

    def solve(self, x, warm_start=None):
        self.calls.append((np.array(x), warm_start))
        k = len(self.calls) - 1
        if k < len(self.outcomes) and not self.outcomes[k]:
            return Trajectory.failed(x, 1, "scripted failure")
        t, n_x = np.linspace(0.0, self.t_f, 201), len(x)
        return Trajectory(t=t, x=np.zeros((201, n_x)), u=np.asarray(self.control(t), float).reshape(201, -1),
                          costate=np.zeros((201, n_x)), x_start=np.array(x), final_time=self.t_f, cost=self.t_f,
                          success=True, status="scripted")


def _di():
    system = DoubleIntegrator()
    return system, system.point_to_point()


def test_a_failed_solve_keeps_applying_the_previous_plan_in_its_own_time():
    """u(s) = s planned at t = 0 and both later solves failing: the applied control is u(t) = t, so
    from (1, 0) the state is (1 + t^3 / 6, t^2 / 2) at the samples."""
    system, problem = _di()
    solver = ScriptedSolver([True, False, False])
    r = mpc_rollout(system, problem, solver, [1.0, 0.0], period=0.25, horizon=0.75)
    np.testing.assert_allclose(r.t, [0.0, 0.25, 0.5, 0.75], atol=1e-15)
    np.testing.assert_allclose(r.x, np.stack([1 + r.t ** 3 / 6, r.t ** 2 / 2], -1), atol=1e-10)
    assert (r.solves, r.failed_solves, r.event) == (3, 2, "horizon")
    plan = solver.calls[1][1]
    assert solver.calls[0][1] is None and plan.success and solver.calls[2][1] is plan  # warm starts
    np.testing.assert_allclose(solver.calls[1][0], r.x[1], atol=1e-15)  # solved from the simulated state
    assert (r.final_distance, r.end_time, r.success, r.reached) == (1.0, 0.0, False, False)
    every = mpc_rollout(system, problem, ScriptedSolver(), [1.0, 0.0], period=0.25, horizon=0.75)
    # re-planned every period: u = t - t_k on [t_k, t_k + 0.25], so v grows by 0.25^2 / 2 per sample
    np.testing.assert_allclose(every.x[-1], [1 + 0.25 * (0.03125 + 0.0625) + 3 * 0.25 ** 3 / 6, 3 * 0.25 ** 2 / 2],
                               atol=1e-10)
    assert (every.solves, every.failed_solves) == (3, 0)


def test_the_last_sample_is_cut_at_the_horizon_and_the_warm_start_is_used_first():
    system, problem = _di()
    solver, given = ScriptedSolver(), object()
    r = mpc_rollout(system, problem, solver, [1.0, 0.0], period=0.25, horizon=0.6, warm_start=given)
    np.testing.assert_allclose(r.t, [0.0, 0.25, 0.5, 0.6], atol=1e-15)
    assert r.solves == 3 and solver.calls[0][1] is given and solver.calls[1][1] is not given


def test_the_first_solve_failing_ends_the_run_and_is_no_success():
    system, problem = _di()
    r = mpc_rollout(system, problem, ScriptedSolver([False]), [0.05, 0.0])
    assert (r.event, r.solves, r.failed_solves, r.success, r.reached) == ("solve_failed", 1, 1, False, False)
    assert r.t.tolist() == [0.0] and r.final_distance == pytest.approx(0.05)


def test_the_measured_state_is_clipped_into_the_box_before_each_solve():
    system, problem = _di()
    solver = ScriptedSolver(control=lambda s: -np.ones_like(s))
    r = mpc_rollout(system, problem, solver, [5.1, 0.0], period=0.25, horizon=0.5)  # inside the widened box
    assert solver.calls[0][0].tolist() == [5.0, 0.0]
    assert r.x[1] == pytest.approx([5.1 - 0.25 ** 2 / 2, -0.25]) and solver.calls[1][0] == pytest.approx([5.0, -0.25])


@pytest.mark.parametrize("widening", [0.05, 0.0])
def test_leaving_the_widened_box_ends_the_run_at_the_crossing(widening):
    """u = 1 from (4.9, 2.9): p = 4.9 + 2.9 t + t^2 / 2 crosses 5 (1 + widening) first."""
    system, problem = _di()
    kw = {} if widening == 0.05 else {"box_widening": widening}
    r = mpc_rollout(system, problem, ScriptedSolver(control=np.ones_like), [4.9, 2.9], period=0.25, **kw)
    crossing = -2.9 + np.sqrt(2.9 ** 2 + 2 * (5 * (1 + widening) - 4.9))
    assert r.event == "left_box" and not r.success and not r.reached and r.solves == 1
    assert r.t[-1] == pytest.approx(crossing, abs=1e-6) and r.x[-1, 0] == pytest.approx(5 * (1 + widening), abs=1e-5)


def test_goal_ball_success_threshold_and_tolerances_are_passed_on():
    system, problem = _di()
    hold = ScriptedSolver(control=np.zeros_like)
    r = mpc_rollout(system, problem, hold, [5e-4, 0.0])
    assert (r.event, r.reached, r.success, r.t.tolist()) == ("reached_goal", True, True, [0.0, 0.0])
    r = mpc_rollout(system, problem, hold, [5e-4, 0.0], reach_tol=1e-4, horizon=0.1)
    assert (r.event, r.reached, r.success) == ("horizon", False, True)
    assert r.final_distance == pytest.approx(5e-4)
    r = mpc_rollout(system, problem, hold, [5e-4, 0.0], reach_tol=1e-4, c_succ=1e-4, horizon=0.1)
    assert not r.success
    r = mpc_rollout(system, problem, hold, [1.5e-3, 0.0], horizon=0.1)  # outside the default 1e-3 ball
    assert (r.event, r.reached, r.success) == ("horizon", False, True)
    offset = problem.replace(x_goal=[0.5, 0.0])
    r = mpc_rollout(system, offset, hold, [0.6, 0.0], horizon=0.1)
    assert r.final_distance == pytest.approx(0.1) and r.success and not r.reached  # distance to the goal
    wavy = ScriptedSolver(control=lambda s: np.sin(7 * s))
    tight = mpc_rollout(system, problem, wavy, [1.0, 0.0], period=0.5, horizon=1.0)
    loose = mpc_rollout(system, problem, wavy, [1.0, 0.0], period=0.5, horizon=1.0, rtol=1e-2, atol=1e-2)
    for one in ({"rtol": 1e-2}, {"atol": 1e-2}):  # each tolerance on its own reaches the simulation
        alone = mpc_rollout(system, problem, wavy, [1.0, 0.0], period=0.5, horizon=1.0, **one)
        assert abs(tight.x[-1, 1] - alone.x[-1, 1]) > 1e-9, one
    plan = wavy.solve([1.0, 0.0])  # re-planned at 0.5: v(1) = 2 int_0^0.5 u(s) ds of the plan's interpolant
    v = 2 * quad(lambda s: float(plan.control_at(s)[0]), 0.0, 0.5, epsabs=1e-13, limit=200)[0]
    assert v == pytest.approx(2 * (1 - np.cos(3.5)) / 7, abs=1e-5)
    assert tight.x[-1, 1] == pytest.approx(v, abs=1e-5) and loose.x[-1, 1] == pytest.approx(v, abs=1e-2)
    assert abs(tight.x[-1, 1] - loose.x[-1, 1]) > 1e-9  # the tolerances reach the simulation


def test_period_and_horizon_must_both_be_positive():
    system, problem = _di()
    for period, horizon in ((0.0, 1.0), (0.1, 0.0), (-0.1, 1.0), (0.1, -1.0)):
        with pytest.raises(ConfigError, match="need period > 0 and horizon > 0"):
            mpc_rollout(system, problem, ScriptedSolver(), [1.0, 0.0], period=period, horizon=horizon)


def test_mpc_ceiling_warm_starts_each_rollout_from_its_reference_and_forwards_settings():
    system, problem = _di()
    solver, refs = ScriptedSolver(), [object(), object()]
    results = mpc_ceiling(system, problem, solver, [[1.0, 0.0], [2.0, 0.0]], refs, period=0.5, horizon=1.0)
    assert [r.t.tolist() for r in results] == [[0.0, 0.5, 1.0]] * 2
    assert solver.calls[0][1] is refs[0] and solver.calls[2][1] is refs[1]
    assert solver.calls[2][0].tolist() == [2.0, 0.0]
    solver = ScriptedSolver()
    mpc_ceiling(system, problem, solver, [[1.0, 0.0]], period=0.5, horizon=0.5)
    assert solver.calls[0][1] is None


def test_summarize_ceiling_by_hand():
    def result(event, d, t_end, success, reached, solves, failed):
        return MPCResult(np.zeros(1), np.zeros((1, 2)), event, d, t_end, success, reached, solves, failed)

    summary = summarize_ceiling([result("reached_goal", 1e-3, 2.0, True, True, 10, 0),
                                 result("left_box", 0.5, 0.3, False, False, 2, 1),
                                 result("horizon", 0.1, 5.0, True, False, 30, 4)])
    assert summary == {"n": 3, "successes": 2, "reached": 1, "left_box": 1, "median_final_distance": 0.1,
                       "median_end_time": 2.0, "failed_solves": 5, "solves": 42,
                       "events": {"horizon": 1, "left_box": 1, "reached_goal": 1}, "max_final_distance": 0.5}
    with pytest.raises(ConfigError, match="no MPC results"):
        summarize_ceiling([])


def test_the_default_sampling_period_and_horizon():
    system, problem = _di()
    r = mpc_rollout(system, problem, ScriptedSolver(control=np.zeros_like), [1.0, 0.0])
    assert r.solves == 75 and r.event == "horizon"  # 1.5 s in samples of 0.02 s
    np.testing.assert_allclose(np.diff(r.t), 0.02, atol=1e-12)
    assert r.t[-1] == pytest.approx(1.5, abs=1e-12)


def test_a_failed_first_solve_applies_the_warm_start_from_its_beginning_and_integer_starts_work():
    system, problem = _di()
    warm = ScriptedSolver().solve([1.0, 0.0])  # u(s) = s
    r = mpc_rollout(system, problem, ScriptedSolver([False, False]), [1, 0], period=0.25, horizon=0.5,
                    warm_start=warm)
    assert (r.solves, r.failed_solves, r.event) == (2, 2, "horizon") and r.x.dtype == np.float64
    np.testing.assert_allclose(r.x, np.stack([1 + r.t ** 3 / 6, r.t ** 2 / 2], -1), atol=1e-10)


def test_the_problems_boxes_bound_the_applied_control_and_the_state():
    system, problem = _di()
    r = mpc_rollout(system, problem, ScriptedSolver(control=lambda s: np.full_like(s, 2.0)), [1.0, 0.0],
                    period=0.25, horizon=0.5)
    np.testing.assert_allclose(r.x[-1], [1 + 0.5 ** 2 / 2, 0.5], atol=1e-10)  # u = 2 clipped to 1
    narrow = problem.replace(state_box=Box([-1.2, -3.0], [1.2, 3.0]))  # p leaves 1.2 * 1.05 = 1.26
    r = mpc_rollout(system, narrow, ScriptedSolver(control=np.ones_like), [1.0, 0.0], period=0.5, horizon=1.0)
    assert r.event == "left_box" and r.t[-1] == pytest.approx(np.sqrt(2 * 0.26), abs=1e-6)
    tight = problem.replace(state_box=Box([-0.1, -3.0], [0.1, 3.0]))
    r = mpc_rollout(system, tight, ScriptedSolver(control=np.ones_like), [0.05, 0.0], period=0.5, horizon=1.0)
    assert r.event == "left_box" and r.final_distance == pytest.approx(0.05)
    assert not r.success and not r.reached  # close to the goal, but it left the box


def test_mpc_with_several_controls_on_the_manutec_r3():
    system = ManutecR3()
    problem = system.point_to_point()
    hold = ScriptedSolver(control=lambda s: np.tile(problem.u_goal, (len(s), 1)))
    r = mpc_rollout(system, problem, hold, problem.x_goal + 0.01, period=0.01, horizon=0.02)
    assert r.x.shape == (3, 6) and r.event == "horizon" and r.solves == 2
    assert np.abs(r.x[-1] - r.x[0]).max() < 1e-2


def test_a_numerical_failure_of_the_simulation_ends_the_run_as_no_success():
    """A finite control so large that the state overflows: DOPRI5 rejects every step until the step
    size underflows (a segment that never advances would otherwise be simulated again and again)."""
    system, problem = _di()
    huge = 1e308
    unbounded = problem.replace(control_box=Box([-huge], [huge]))
    r = mpc_rollout(system, unbounded, ScriptedSolver(control=lambda s: np.full_like(s, huge)), [0.05, 0.0],
                    period=0.25, horizon=1.0)
    assert r.event == "step_size_underflow" and r.solves == 1
    assert not r.success and not r.reached and r.final_distance == pytest.approx(0.05)
