"""Evaluation rows whose outcome is known: runs that come close to the goal and then fail.

The double integrator's closed loop under ``u = -(q + 2 v)`` is ``expm(A t) x0`` with a
double pole at -1; from ``(0.8, 0)`` it is within 0.1 of the goal at ``t = 4``.  A policy that
then misbehaves (pushes out of the box, returns NaN, leaves the PI region) ends with a failure
event after a closest approach ``d < 0.15``: such a row is no success and did not reach the goal.
"""

import math

import numpy as np
import pytest
import torch

from torchtraj.evaluation import FAILURE_EVENTS, ReferenceCase, evaluate_cases
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.simulation import CallablePolicy, LinearFeedback, LQRPIController, SwitchedPolicy, simulate
from torchtraj.systems import DoubleIntegrator

T_REF, T_SWITCH = 4.0, 4.0
X0 = np.array([0.8, 0.0])


def flow(x0, t):
    return np.exp(-t) * np.array([[1 + t, t], [-t, 1 - t]]) @ x0


def reference() -> list[ReferenceCase]:
    t = np.linspace(0.0, T_REF, 401)
    x = np.stack([flow(X0, s) for s in t])
    traj = Trajectory(t=t, x=x, u=-(x[:, :1] + 2 * x[:, 1:]), costate=np.zeros_like(x), x_start=X0,
                      final_time=T_REF, cost=T_REF + 1.0, success=True, status="closed form", lagrange_cost=1.0)
    return [ReferenceCase("r", traj, "g", 0.8)]


def settle_then(after, clip=True):
    """``u = -(q + 2 v)`` until T_SWITCH, then ``after(x)`` (clipped to |u| <= 1 if ``clip``)."""
    def fn(t, x):
        u = -(x[:, :1] + 2 * x[:, 1:])
        return torch.where((t < T_SWITCH).unsqueeze(-1), u, after(x))
    return CallablePolicy(fn, 1, DoubleIntegrator().control_box if clip else None)


HUGE = 1e308  # finite, but any sum of two such accelerations overflows


def test_closest_approach_before_the_misbehaviour_is_below_c_succ():
    d = np.linalg.norm(flow(X0, T_SWITCH))
    assert 0.05 < d < 0.15  # 0.094: close, but not in the 1e-3 goal ball


@pytest.mark.parametrize("after, clip, method, event", [
    (lambda x: torch.ones_like(x[:, :1]), True, "dopri5", "left_box"),  # accelerates into the wall at q = 5
    # the simulator's numerical-failure events: an overflowing state is rejected by dopri5 until the
    # step underflows, and ends an rk4 row as non-finite (the simulator gives NaN derivatives for an
    # overflowed stage state instead of letting the dynamics raise on it)
    (lambda x: torch.full_like(x[:, :1], HUGE), False, "dopri5", "step_size_underflow"),
    (lambda x: torch.full_like(x[:, :1], HUGE), False, "rk4", "non_finite"),
], ids=["left_box", "overflow_dopri5", "overflow_rk4"])
def test_a_failure_event_after_a_close_approach_is_no_success(after, clip, method, event):
    system = DoubleIntegrator()
    table, _ = evaluate_cases(settle_then(after, clip), reference(), system, method=method, step_size=1e-2,
                              progress=False)
    row = table.iloc[0]
    assert row["event"] == event and event in FAILURE_EVENTS
    assert row["final_distance"] < 0.15 and row["final_distance"] > 1e-3
    assert row["end_time"] == pytest.approx(T_SWITCH, abs=0.05) or row["end_time"] > T_SWITCH
    assert not row["success"] and not row["reached"]
    assert math.isnan(row["time_to_goal"])


def test_max_steps_is_a_failure_event():
    system = DoubleIntegrator()
    policy = LinearFeedback([[1.0, 2.0]], [0.0, 0.0], [0.0], system.control_box)
    res = simulate(system, policy, torch.tensor([[0.8, 0.0], [0.0, 0.0]]), 10.0, method="rk4", step_size=0.1,
                   max_steps=30, goal=torch.zeros(2), reach_tol=1e-3)
    assert res.event == ["max_steps", "reached_goal"]
    assert float(res.event_time[0]) == pytest.approx(3.0)
    np.testing.assert_allclose(res.x_final[0].numpy(), flow(X0, 3.0), atol=1e-5)


def pi_controller(u_goal=0.0, k_i=0.0):
    """u = u_goal - (q + 2 v) - k_i z, z = int q: with k_i < 0 the integral pushes the state away."""
    return LQRPIController([[1.0, 2.0]], [[k_i]], [0.0, 0.0], [u_goal], joint_indices=[0],
                           control_box=DoubleIntegrator().control_box)


def slow_learned():
    """u = -(0.04 q + 0.4 v): a double pole at -0.2, a slow approach."""
    return LinearFeedback([[0.04, 0.4]], [0.0, 0.0], [0.0], DoubleIntegrator().control_box)


def test_handover_then_leaving_the_pi_region_after_a_close_approach_is_no_success():
    system = DoubleIntegrator()
    # the PI stage holds q near 0.05 at first, then its positive integral feedback drives it out of c_out
    policy = SwitchedPolicy(slow_learned(), pi_controller(u_goal=0.05, k_i=-1.0), c_in=0.15, c_out=0.6)
    table, _ = evaluate_cases(policy, reference(), system, handover=True, handover_horizon=30.0, progress=False)
    row = table.iloc[0]
    assert row["event"] == "left_pi_region"
    assert row["handover_time"] > 0 and row["event_time"] > row["handover_time"]
    assert row["final_distance"] < 0.15 and row["final_distance"] > 1e-3
    assert not row["success"] and not row["reached"]
    # the same run with the integral off settles at q = 0.05 (d = 0.05 < 0.15): a success that never reaches
    good = SwitchedPolicy(slow_learned(), pi_controller(u_goal=0.05, k_i=0.0), c_in=0.15, c_out=0.6)
    table, _ = evaluate_cases(good, reference(), system, handover=True, handover_horizon=30.0, progress=False)
    row = table.iloc[0]
    assert row["event"] == "horizon" and row["final_distance"] == pytest.approx(0.05, abs=1e-4)
    assert bool(row["success"]) and not row["reached"]


def test_switch_back_hands_the_run_back_to_the_learned_policy():
    """on_exit="switch_back": leaving the PI region is no failure; the learned policy takes over again."""
    system = DoubleIntegrator()
    pi = pi_controller(u_goal=0.05, k_i=-1.0)
    x0 = torch.tensor([[0.8, 0.0]], dtype=torch.float64)
    fail = simulate(system, SwitchedPolicy(slow_learned(), pi, 0.15, 0.6), x0, 30.0)
    back = simulate(system, SwitchedPolicy(slow_learned(), pi, 0.15, 0.6, on_exit="switch_back"), x0, 30.0,
                    torch.linspace(0, 30, 301, dtype=torch.float64))
    assert fail.event == ["left_pi_region"]
    t_exit = float(fail.event_time[0])
    assert back.event == ["horizon"]
    np.testing.assert_allclose(float(back.switch_time[0]), float(fail.switch_time[0]))
    modes = back.mode[0].numpy()
    t = back.t[0].numpy()
    assert (modes[t < float(back.switch_time[0])] == 0).all()
    assert (modes[(t > float(back.switch_time[0])) & (t < t_exit)] == 1).all()
    assert (modes[(t > t_exit + 1e-6)][:3] == 0).all()  # back to the learned policy after the exit
    # with the learned (stable) law in charge again the run does not blow up: it stays in the box
    assert np.isfinite(back.x[0].numpy()).all()


def test_reference_cost_is_the_stored_lagrange_term_else_the_cost_less_its_mayer_term():
    import dataclasses

    system = DoubleIntegrator()
    problem = dataclasses.replace(system.point_to_point(), time_weight=0.5, Q_f=np.diag([2.0, 3.0]))
    policy = LinearFeedback(np.array([[1.0, 2.0]]), [0.0, 0.0], [0.0], control_box=system.control_box)
    traj = reference()[0].trajectory
    fast = dict(horizon_factor=0.25, n_grid=11, nmse_points=5, progress=False)
    # the stored Lagrange term is used as it is (deliberately not the cost less the Mayer term here)
    stored = dataclasses.replace(traj, cost=10.0, lagrange_cost=0.25)
    table, _ = evaluate_cases(policy, [ReferenceCase("r", stored, "g", 0.8)], system, problem, **fast)
    assert table["cost_ref"][0] == 0.25
    # without it: the cost less 0.5 t_f + (x_f - x_goal)' Q_f (x_f - x_goal), x_goal = 0
    x_f = traj.x[-1]
    # (a final time of 4.1, which float32 would round, keeps the Mayer term in float64)
    bare = dataclasses.replace(traj, cost=10.0, lagrange_cost=float("nan"), final_time=4.1)
    table, _ = evaluate_cases(policy, [ReferenceCase("r", bare, "g", 0.8)], system, problem, **fast)
    assert table["cost_ref"][0] == pytest.approx(10.0 - 0.5 * 4.1 - 2.0 * x_f[0] ** 2 - 3.0 * x_f[1] ** 2,
                                                 rel=1e-15)
    assert table["cost_ratio"][0] == pytest.approx(table["cost_sim"][0] / table["cost_ref"][0], rel=1e-14)
