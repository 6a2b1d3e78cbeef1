"""Closed-loop simulator: closed forms, scipy RK45, per-trajectory events, hand-over, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import torch
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from torchtraj.errors import ConfigError, DTypeError, NonFiniteError, ShapeError
from torchtraj.simulation import (
    CallablePolicy,
    ConstantControl,
    Handover,
    LinearFeedback,
    LQRPIController,
    SwitchedPolicy,
    design_lqr_pi,
    simulate,
)
from torchtraj.systems import DoubleIntegrator, ManutecR3, Pendulum

#: the paper's Manutec r3 hand-over weights live in the configuration
PAPER_HANDOVER = Handover.from_dict(Path(__file__).resolve().parents[1] / "configs/handover/manutec_r3_paper.yaml")
PAPER_WEIGHTS = {"Q_x": PAPER_HANDOVER.Q_x, "Q_u": PAPER_HANDOVER.Q_u, "Q_i": PAPER_HANDOVER.Q_i}

F64 = torch.float64


def di_closed_loop(K):
    return np.array([[0.0, 1.0], [0.0, 0.0]]) - np.array([[0.0], [1.0]]) @ np.asarray(K)


def test_linear_feedback_matches_matrix_exponential():
    system = DoubleIntegrator(u_max=100.0, x_max=(50.0, 50.0))
    K = np.array([[2.0, 3.0]])
    x0 = torch.tensor([[1.0, 0.0], [0.5, -1.0], [-2.0, 1.5]], dtype=F64)
    grid = torch.linspace(0, 4, 17, dtype=F64)
    res = simulate(system, LinearFeedback(K, [0.0, 0.0], [0.0]), x0, 4.0, grid)
    A = di_closed_loop(K)
    exact = np.stack([[scipy.linalg.expm(A * t) @ x for t in grid.numpy()] for x in x0.numpy()])
    assert np.abs(res.x.numpy() - exact).max() < 1e-8
    assert np.allclose(res.u.numpy()[..., 0], -(exact @ K.T)[..., 0], atol=1e-8)
    assert res.event == ["horizon"] * 3
    assert torch.allclose(res.event_time, torch.full((3,), 4.0, dtype=F64))
    assert torch.allclose(res.x_final, res.x[:, -1], atol=0)


def _scipy_pi_rollout(system, pi, x0, grid, t_final, with_cost):
    """Reference: scipy RK45 on the same augmented system (x, z, cost), one trajectory."""
    f = system.casadi_dynamics()
    K, K_i = pi.design.K, pi.design.K_i
    xg, ug = pi.x_goal.numpy(), pi.u_goal.numpy()
    lo, hi = system.control_box.lower, system.control_box.upper

    def rhs(_t, y):
        x, z = y[:6], y[6:9]
        u = np.clip(ug - K @ (x - xg) - K_i @ z, lo, hi)
        parts = [np.asarray(f(x, u)).ravel(), x[:3] - xg[:3]]
        if with_cost:
            parts.append([1e-3 * u @ u])
        return np.concatenate(parts)

    y0 = np.concatenate([x0, np.zeros(3), [0.0] if with_cost else []])
    sol = solve_ivp(rhs, (0.0, t_final), y0, method="RK45", rtol=1e-8, atol=1e-9, t_eval=grid)
    assert sol.success
    return sol.y.T


def test_agrees_with_scipy_rk45_on_manutec_r3():
    system = ManutecR3()
    pi = design_lqr_pi(system, **PAPER_WEIGHTS)
    problem = system.point_to_point()
    rng = np.random.default_rng(3)
    d = rng.normal(size=(3, 6))
    x0 = system.x_goal + 0.3 * d / np.linalg.norm(d, axis=1, keepdims=True)
    grid = np.linspace(0.0, 2.0, 41)
    res = simulate(system, pi, torch.tensor(x0), 2.0, torch.tensor(grid), running_cost=problem.running_cost,
                   check_box=False)
    assert res.event == ["horizon"] * 3
    # the controls saturate early on: the clipped, non-smooth case is covered
    assert float(res.u.abs().max()) == pytest.approx(7.5)
    for b in range(3):
        ref = _scipy_pi_rollout(system, pi, x0[b], grid, 2.0, with_cost=True)
        assert np.abs(res.x[b].numpy() - ref[:, :6]).max() < 1e-6
        assert np.abs(res.aux[b].numpy() - ref[:, 6:9]).max() < 1e-6
        assert np.abs(res.cost[b].numpy() - ref[:, 9]).max() < 1e-6


def test_per_trajectory_step_sizes_and_batched_equals_single():
    system = Pendulum(u_max=50.0, x_max=(50.0, 50.0))
    policy = LinearFeedback([[0.0, 0.0]], [0.0, 0.0], [0.0])  # free swing, damped
    x0 = torch.tensor([[0.05, 0.0], [3.0, 0.0], [1.0, 5.0]], dtype=F64)
    grid = torch.linspace(0, 3, 13, dtype=F64)
    batch = simulate(system, policy, x0, 3.0, grid)
    steps = batch.n_steps.tolist()
    assert len(set(steps)) == 3  # each row took its own number of steps
    for b in range(3):
        single = simulate(system, policy, x0[b:b + 1], 3.0, grid)
        assert int(single.n_steps[0]) == steps[b]
        assert torch.allclose(single.x[0], batch.x[b], atol=1e-12, rtol=0)
    # the small-amplitude swing is close to the linearised damped oscillator
    A = np.array([[0.0, 1.0], [-9.81, -0.1]])
    lin = np.stack([scipy.linalg.expm(A * t) @ x0[0].numpy() for t in grid.numpy()])
    assert np.abs(batch.x[0].numpy() - lin).max() < 2e-4


def test_events_per_trajectory_in_one_batch():
    """One row leaves the box, one reaches the goal, one runs to its horizon; times in closed form."""
    system = DoubleIntegrator(u_max=50.0, x_max=(5.0, 10.0))
    K = np.array([[1.0, 2.0]])  # double pole at -1
    A = di_closed_loop(K)
    x0 = np.array([[5.0, 6.0], [1.0, 0.0], [3.0, 0.0]])
    t_final = torch.tensor([10.0, 10.0, 2.0], dtype=F64)
    flow = lambda x, t: scipy.linalg.expm(A * t) @ x  # noqa: E731
    t_box = brentq(lambda t: flow(x0[0], t)[0] - 5.25, 0.0, 1.0)  # p crosses the 5 % widened bound
    t_goal = brentq(lambda t: np.linalg.norm(flow(x0[1], t)) - 1e-3, 1.0, 20.0)
    grid = torch.linspace(0, 10, 21, dtype=F64)
    for method in ("dopri5", "rk4"):
        res = simulate(system, LinearFeedback(K, [0.0, 0.0], [0.0]), torch.tensor(x0), t_final, grid,
                       method=method, step_size=4e-3, goal=[0.0, 0.0])
        assert res.event == ["left_box", "reached_goal", "horizon"]
        assert float(res.event_time[0]) == pytest.approx(t_box, abs=1e-8)
        assert float(res.x_final[0, 0]) == pytest.approx(5.25, abs=1e-9)
        # the distance decays slowly (1e-3 / s) there, so a 1e-9 state error is a 1e-6 time error
        assert float(res.event_time[1]) == pytest.approx(t_goal, abs=1e-6)
        assert float(res.closest_distance[1]) == pytest.approx(1e-3, abs=1e-9)
        assert float(res.event_time[2]) == 2.0
        assert np.allclose(res.x_final[2].numpy(), flow(x0[2], 2.0), atol=1e-8)
        # grid points after an event are NaN, before it they follow the closed form
        for b, t_end in enumerate((t_box, t_goal, 2.0)):
            inside = grid <= t_end
            assert torch.isnan(res.x[b, ~inside]).all()
            assert bool((res.mode[b, ~inside] == -1).all())
            exact = np.stack([flow(x0[b], t) for t in grid[inside].numpy()])
            assert np.abs(res.x[b, inside].numpy() - exact).max() < 1e-7


def test_start_outside_box_or_at_goal_ends_at_time_zero():
    system = DoubleIntegrator()
    x0 = torch.tensor([[6.0, 0.0], [0.0, 0.0]], dtype=F64)
    res = simulate(system, ConstantControl([0.0]), x0, 1.0, goal=[0.0, 0.0])
    assert res.event == ["left_box", "reached_goal"]
    assert torch.equal(res.event_time, torch.zeros(2, dtype=F64))
    assert torch.equal(res.n_steps, torch.zeros(2, dtype=torch.long))


def test_constant_control_polynomial_is_exact_and_cost_integrates():
    system = DoubleIntegrator(u_max=2.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[1.0, 0.5], [-1.0, 0.0]], dtype=F64)
    a = torch.tensor([[0.3], [-1.2]], dtype=F64)
    grid = torch.linspace(0, 2, 11, dtype=F64)
    cost = lambda x, u: (u ** 2).sum(-1)  # noqa: E731
    for method in ("dopri5", "rk4"):
        res = simulate(system, ConstantControl(a), x0, 2.0, grid, method=method, step_size=0.05,
                       running_cost=cost)
        t = grid.unsqueeze(0)
        p = x0[:, :1] + x0[:, 1:] * t + 0.5 * a * t ** 2
        assert torch.allclose(res.x[..., 0], p, atol=1e-12)
        assert torch.allclose(res.cost, a ** 2 * t, atol=1e-12)
        assert torch.allclose(res.u[..., 0], a.expand(2, 11))


def test_rk4_agrees_with_dopri5():
    system = Pendulum()
    policy = LinearFeedback([[4.0, 2.0]], [math.pi, 0.0], [0.0], control_box=system.control_box)
    x0 = torch.tensor([[2.5, 0.0], [3.5, 1.0]], dtype=F64)
    grid = torch.linspace(0, 3, 31, dtype=F64)
    ref = simulate(system, policy, x0, 3.0, grid, check_box=False)
    rk4 = simulate(system, policy, x0, 3.0, grid, method="rk4", step_size=2e-3, check_box=False)
    assert (rk4.x - ref.x).abs().max() < 5e-6  # O(h^4), less smooth where the torque saturates
    assert torch.equal(rk4.n_steps, torch.full((2,), 1500))


def test_switched_policy_hands_over_at_located_time_and_fails_outside_pi_region():
    system = DoubleIntegrator(u_max=5.0, x_max=(5.0, 3.0))
    pi = design_lqr_pi(system, [0.0, 0.0], [0.0], Q_x=(1.0, 0.0), Q_u=1.0, Q_i=(1.0,), joint_indices=(0,))
    learned = CallablePolicy(lambda t, x: torch.full((x.shape[0], 1), -0.5, dtype=x.dtype), n_u=1)
    x0 = torch.tensor([[1.0, 0.0]], dtype=F64)
    grid = torch.linspace(0, 20, 201, dtype=F64)
    # the learned part is exactly quadratic, so DOPRI5 would take huge steps over the c_in ball: cap them
    opts = {"goal": [0.0, 0.0], "max_step": 0.1}
    res = simulate(system, SwitchedPolicy(learned, pi, c_in=0.15, c_out=2.0), x0, 40.0, grid, **opts)
    t_in = math.sqrt(2 * (1 - 0.15) / 0.5)  # p = 1 - t^2 / 4 reaches 0.15
    assert float(res.switch_time[0]) == pytest.approx(t_in, abs=1e-9)
    before = res.t[0] < t_in
    assert torch.equal(res.mode[0, before], torch.zeros(int(before.sum()), dtype=torch.long))
    assert torch.all(res.aux[0, before] == 0)  # the integral starts at the hand-over
    assert res.event == ["reached_goal"]
    assert float((res.x_final[0]).norm()) == pytest.approx(1e-3, abs=1e-9)
    # after the hand-over the speed is 0.92 > c_out = 0.5: the run fails at once
    res = simulate(system, SwitchedPolicy(learned, pi, c_in=0.15, c_out=0.5), x0, 40.0, **opts)
    assert res.event == ["left_pi_region"]
    assert float(res.event_time[0]) == pytest.approx(t_in, abs=1e-9)
    assert float(res.switch_time[0]) == pytest.approx(t_in, abs=1e-9)  # the hand-over happened, then the exit
    # a destabilising "PI" gain leaves the region c_out = 2 at a located time
    bad = LQRPIController(-pi.K, -pi.K_i, [0.0, 0.0], [0.0], (0,))
    res = simulate(system, SwitchedPolicy(learned, bad, c_in=0.15, c_out=2.0), x0, 40.0, **opts)
    assert res.event == ["left_pi_region"]
    assert float(res.x_final[0].norm()) == pytest.approx(2.0, abs=1e-9)
    assert float(res.event_time[0]) > t_in


def test_switched_policy_starting_inside_pi_region():
    system = DoubleIntegrator()
    pi = design_lqr_pi(system, [0.0, 0.0], [0.0], Q_x=(1.0, 0.0), Q_u=1.0, Q_i=(1.0,), joint_indices=(0,))
    learned = CallablePolicy(lambda t, x: torch.zeros(x.shape[0], 1, dtype=x.dtype), n_u=1)
    x0 = torch.tensor([[0.1, 0.0], [1.0, 0.0]], dtype=F64)
    res = simulate(system, SwitchedPolicy(learned, pi), x0, 1.0, goal=[0.0, 0.0])
    assert res.mode_final.tolist() == [1, 0]
    assert float(res.switch_time[0]) == 0.0 and math.isnan(float(res.switch_time[1]))


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_dtype_device_and_shapes_follow_the_input(dtype):
    """Every float field in the input's dtype, counters and modes as long; a grid of K != B points."""
    system = DoubleIntegrator(u_max=10.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[1.0, 0.0], [0.5, 0.5]], dtype=dtype)
    grid = [0.0, 0.5, 1.0]  # a list: the grid takes the state's dtype
    res = simulate(system, LinearFeedback([[1.0, 1.0]], [0.0, 0.0], [0.0]), x0, 1.0, grid, rtol=1e-5, atol=1e-6)
    shapes = {"t": (2, 3), "x": (2, 3, 2), "u": (2, 3, 1), "aux": (2, 3, 0), "cost": (2, 3), "event_time": (2,),
              "x_final": (2, 2), "u_final": (2, 1), "aux_final": (2, 0), "cost_final": (2,), "switch_time": (2,),
              "closest_distance": (2,), "closest_time": (2,)}
    for name, shape in shapes.items():
        value = getattr(res, name)
        assert value.dtype == dtype and value.device == x0.device and value.shape == shape, name
    for name, shape in {"mode": (2, 3), "mode_final": (2,), "n_steps": (2,), "n_rejected": (2,), "n_fev": (2,)}.items():
        value = getattr(res, name)
        assert value.dtype == torch.long and value.device == x0.device and value.shape == shape, name
    assert torch.isnan(res.cost_final).all() and torch.isnan(res.cost).all()  # no running cost
    assert res.event == ["horizon", "horizon"] and res.mode.eq(0).all()


def test_bad_input_raises_typed_errors():
    system = DoubleIntegrator()
    policy = ConstantControl([0.0])
    with pytest.raises(ShapeError, match="x0"):
        simulate(system, policy, torch.zeros(2, 3, dtype=F64), 1.0)
    with pytest.raises(NonFiniteError, match=r"^x0: 1 non-finite"):
        simulate(system, policy, torch.tensor([[float("nan"), 0.0]]), 1.0)
    with pytest.raises(DTypeError, match=r"^x0: expected a numeric array, got str"):
        simulate(system, policy, "rest", 1.0)
    with pytest.raises(ConfigError, match="method"):
        simulate(system, policy, torch.zeros(1, 2), 1.0, method="euler")
    with pytest.raises(ConfigError, match="sorted"):
        simulate(system, policy, torch.zeros(1, 2), 1.0, t_eval=[0.0, 0.5, 0.2])
    with pytest.raises(ShapeError, match="controls"):
        simulate(system, ConstantControl([0.0, 1.0]), torch.zeros(1, 2), 1.0)
    with pytest.raises(ShapeError, match="ConstantControl"):
        simulate(system, ConstantControl(torch.zeros(3, 1)), torch.zeros(2, 2), 1.0)
    with pytest.raises(ConfigError, match=r"must be a torchtraj.simulation.Policy, got function"):
        simulate(system, lambda t, x: x[:, :1], torch.zeros(1, 2), 1.0)
    with pytest.raises(ShapeError, match="goal"):
        simulate(system, policy, torch.zeros(1, 2), 1.0, goal=[0.0])
