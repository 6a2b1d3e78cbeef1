"""The adaptive integrator step for step against scipy's RK45 (same Dormand-Prince pair, error
norm, step-size rule and first step): equal numbers of accepted steps and evaluations, the same
dense output; the fixed-step RK4 against a hand-rolled classical RK4 with cubic Hermite output."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from torchtraj.simulation import CallablePolicy, ConstantControl, LinearFeedback, simulate
from torchtraj.systems import DoubleIntegrator, Pendulum

F64 = torch.float64
PENDULUM = Pendulum(u_max=50.0, x_max=(50.0, 50.0))
GAIN, X_REF = np.array([[1.5, 0.4]]), np.array([0.3, 0.0])


def pendulum_rhs(t, x, cost=False):
    """The pendulum under ``u = -K (x - x_ref) + 0.5 sin 3t`` (numpy; time-varying, so that every
    stage's time matters), optionally with the running cost u^2."""
    g, m, ell, c = PENDULUM.gravity, PENDULUM.mass, PENDULUM.length, PENDULUM.damping
    u = float(-(GAIN @ (x[:2] - X_REF))[0]) + 0.5 * math.sin(3 * t)
    accel = (u - c * x[1] - m * g * ell * math.sin(x[0])) / (m * ell ** 2)
    return np.array([x[1], accel] + ([u * u] if cost else []))


def policy():
    feedback = LinearFeedback(GAIN, X_REF, [0.0])
    return CallablePolicy(lambda t, x: feedback(t, x) + 0.5 * torch.sin(3 * t).unsqueeze(-1), n_u=1)


@pytest.mark.parametrize("options", [
    {"rtol": 1e-8, "atol": 1e-9},
    {"rtol": 1e-4, "atol": 1e-6},            # large steps, rejections
    {"rtol": 1e-6, "atol": 1e-8, "max_step": 0.05},
    {"rtol": 1e-6, "atol": 1e-8, "first_step": 0.3},
    {"rtol": 1e-6, "atol": 1e-8, "first_step": 0.3, "max_step": 0.1},  # the first step capped too
    {"rtol": 1e-8, "atol": 1e-9, "t_final": 1e-3},  # the heuristic's trial step capped by the horizon
])
def test_dopri5_takes_scipys_rk45_steps(options):
    options = dict(options)
    t_final = options.pop("t_final", 4.0)
    x0 = np.array([[2.0, 0.0], [0.2, -1.0], [-2.8, 3.0]])
    grid = np.linspace(0.0, t_final, 57)
    res = simulate(PENDULUM, policy(), torch.tensor(x0), t_final, torch.tensor(grid), check_box=False, **options)
    assert res.event == ["horizon"] * 3
    for b in range(3):
        sol = solve_ivp(pendulum_rhs, (0.0, t_final), x0[b], method="RK45", dense_output=True, **options)
        assert sol.success
        assert int(res.n_steps[b]) == len(sol.t) - 1
        assert int(res.n_fev[b]) == sol.nfev  # 2 + 6 per attempted step: the rejections agree too
        start = 1 if "first_step" in options else 2  # f(x0), and the heuristic's trial unless given
        attempts, rest = divmod(sol.nfev - start, 6)
        assert rest == 0 and int(res.n_rejected[b]) == attempts - (len(sol.t) - 1)  # counted once each
        assert np.abs(res.x[b].numpy() - sol.sol(grid).T).max() < 1e-12  # same steps, same dense output
    assert int(res.n_rejected.sum()) > 0 or options["rtol"] < 1e-4  # the loose case does reject steps


def test_dopri5_with_a_running_cost_keeps_it_under_error_control():
    x0 = np.array([2.0, 0.5])
    grid = np.linspace(0.0, 3.0, 31)
    res = simulate(PENDULUM, policy(), torch.tensor(x0), 3.0, torch.tensor(grid), check_box=False, rtol=1e-6,
                   atol=1e-8, running_cost=lambda x, u: (u ** 2).sum(-1))
    sol = solve_ivp(lambda t, y: pendulum_rhs(t, y, cost=True), (0.0, 3.0), np.r_[x0, 0.0], method="RK45",
                    dense_output=True, rtol=1e-6, atol=1e-8)
    assert int(res.n_steps[0]) == len(sol.t) - 1 and int(res.n_fev[0]) == sol.nfev
    ref = sol.sol(grid).T
    assert np.abs(res.x[0].numpy() - ref[:, :2]).max() < 1e-12
    assert np.abs(res.cost[0].numpy() - ref[:, 2]).max() < 1e-12
    assert float(res.cost_final[0]) == pytest.approx(ref[-1, 2], abs=1e-12)


@pytest.mark.parametrize(("x0", "a"), [
    ((1.0, 0.0), 0.0),  # at rest: zero derivative, the heuristic's floor branch (1e-6, then growth)
    ((0.0, 0.0), 1.0),  # zero state, non-zero derivative: h0 = 1e-6 from the state's side
    ((0.0, 0.0), 0.0),  # both zero
    ((1e-10, 0.0), 1.0),  # a state below atol: d0 small but above the 1e-5 floor
    ((1.0, 1e-10), 0.0),  # a derivative below atol: d1 small but above the floor
])
def test_dopri5_first_steps_from_rest_follow_scipy(x0, a):
    """The first-step heuristic's special cases, against scipy on the double integrator ``v' = a``
    (steps grow tenfold while the error is zero, so the first step decides the count)."""
    system = DoubleIntegrator(u_max=5.0, x_max=(50.0, 50.0))
    res = simulate(system, ConstantControl([a]), torch.tensor([x0], dtype=F64), 3.0, check_box=False)
    sol = solve_ivp(lambda t, y: np.array([y[1], a]), (0.0, 3.0), np.array(x0), method="RK45", rtol=1e-8,
                    atol=1e-9)
    assert sol.success
    assert int(res.n_steps[0]) == len(sol.t) - 1 and int(res.n_fev[0]) == sol.nfev
    np.testing.assert_allclose(res.x_final[0].numpy(), sol.y[:, -1], rtol=0, atol=1e-12)


def _rk4_reference(f, x0, h, n):
    """Classical RK4 for ``xdot = f(t, x)`` with fixed step ``h`` for ``n`` steps; returns the step
    ends and the derivatives there."""
    xs, fs = [np.asarray(x0, float)], [f(0.0, x0)]
    for i in range(n):
        t, x, k1 = i * h, xs[-1], fs[-1]
        k2 = f(t + h / 2, x + h / 2 * k1)
        k3 = f(t + h / 2, x + h / 2 * k2)
        k4 = f(t + h, x + h * k3)
        xs.append(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        fs.append(f(t + h, xs[-1]))
    return np.array(xs), np.array(fs)


def test_rk4_is_the_classical_scheme_with_hermite_dense_output():
    h, t_final = 0.05, 1.0
    x0 = np.array([2.0, 0.0])
    grid = np.array([0.0, 0.013, 0.05, 0.31, 0.5, 0.77, 0.999, 1.0])
    res = simulate(PENDULUM, policy(), torch.tensor(x0), t_final, torch.tensor(grid), method="rk4", step_size=h,
                   check_box=False)
    xs, fs = _rk4_reference(pendulum_rhs, x0, h, 20)
    assert int(res.n_steps[0]) == 20 and int(res.n_fev[0]) == 1 + 4 * 20
    np.testing.assert_allclose(res.x_final[0].numpy(), xs[-1], rtol=0, atol=1e-13)
    for k, t in enumerate(grid):
        i = min(int(t // h), 19)
        s = (t - i * h) / h
        hermite = ((2 * s ** 3 - 3 * s ** 2 + 1) * xs[i] + (s ** 3 - 2 * s ** 2 + s) * h * fs[i]
                   + (-2 * s ** 3 + 3 * s ** 2) * xs[i + 1] + (s ** 3 - s ** 2) * h * fs[i + 1])
        np.testing.assert_allclose(res.x[0, k].numpy(), hermite, rtol=0, atol=1e-13, err_msg=f"t = {t}")


def test_rk4_shortens_its_last_step_to_land_on_the_horizon():
    system = DoubleIntegrator(u_max=5.0, x_max=(50.0, 50.0))
    res = simulate(system, ConstantControl([1.0]), torch.tensor([[0.0, 0.0]], dtype=F64), 0.23, method="rk4",
                   step_size=0.1)
    assert int(res.n_steps[0]) == 3 and float(res.event_time[0]) == pytest.approx(0.23, abs=1e-15)
    assert float(res.x_final[0, 0]) == pytest.approx(0.5 * 0.23 ** 2, abs=1e-15)  # exact for a quadratic
