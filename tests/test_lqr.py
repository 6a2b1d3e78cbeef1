"""LQR-designed PI controller: Riccati optimality on the double integrator, Manutec r3 stabilisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.integrate import simpson

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.simulation import Handover, LinearFeedback, LQRPIController, design_lqr_pi, simulate
from torchtraj.systems import CartPole, DoubleIntegrator, ManutecR3, Pendulum

#: the paper's Manutec r3 hand-over weights live in the configuration
PAPER_HANDOVER = Handover.from_dict(Path(__file__).resolve().parents[1] / "configs/handover/manutec_r3_paper.yaml")
PAPER_WEIGHTS = {"Q_x": PAPER_HANDOVER.Q_x, "Q_u": PAPER_HANDOVER.Q_u, "Q_i": PAPER_HANDOVER.Q_i}

F64 = torch.float64


def _lqr_cost(system, controller, x0, Q_x, Q_u, Q_i, t_final=40.0):
    """Infinite-horizon cost of the PI law from ``x0`` (z(0) = 0) by simulation and Simpson's rule."""
    grid = torch.linspace(0, t_final, 8001, dtype=F64)
    res = simulate(system, controller, torch.tensor(x0).unsqueeze(0), t_final, grid, check_box=False)
    x, u, z = (v[0].numpy() for v in (res.x, res.u, res.aux))
    dx, du = x - controller.x_goal.numpy(), u - controller.u_goal.numpy()
    integrand = (np.einsum("ti,ij,tj->t", dx, Q_x, dx) + np.einsum("ti,ij,tj->t", du, Q_u, du)
                 + np.einsum("ti,ij,tj->t", z, Q_i, z))
    return simpson(integrand, x=grid.numpy())


def test_design_is_the_riccati_optimum_on_the_double_integrator():
    system = DoubleIntegrator(u_max=1e6, x_max=(1e3, 1e3))
    Q_x, Q_u, Q_i = np.diag([2.0, 0.5]), np.array([[0.7]]), np.array([[1.5]])
    pi = design_lqr_pi(system, [0.0, 0.0], [0.0], Q_x, Q_u, Q_i, joint_indices=(0,), clip=False)
    d = pi.design
    assert d.care_residual() < 1e-10
    assert np.all(d.eigenvalues.real < 0)
    # augmented system: (p, v, z) with zdot = p
    assert np.array_equal(d.A_aug, [[0, 1, 0], [0, 0, 0], [1, 0, 0]])
    assert np.allclose(np.hstack([d.K, d.K_i]), d.B_aug.T @ d.P / 0.7)
    x0 = np.array([1.0, -0.5])
    optimal = float(np.r_[x0, 0.0] @ d.P @ np.r_[x0, 0.0])
    cost = _lqr_cost(system, pi, x0, Q_x, Q_u, Q_i)
    assert cost == pytest.approx(optimal, rel=1e-6)
    # any other stabilising gain costs more
    for delta in ([0.2, 0.0, 0.0], [0.0, -0.3, 0.0], [0.0, 0.0, 0.25]):
        other = LQRPIController(d.K + np.array(delta[:2]), d.K_i + np.array(delta[2:]), [0.0, 0.0], [0.0], (0,))
        assert _lqr_cost(system, other, x0, Q_x, Q_u, Q_i) > optimal * (1 + 1e-4)


def test_manutec_r3_closed_loop_linearisation_is_stable():
    system = ManutecR3()
    pi = design_lqr_pi(system, **PAPER_WEIGHTS)
    d = pi.design
    assert d.care_residual() < 1e-8
    assert np.all(d.eigenvalues.real < 0)
    assert d.slowest_pole == pytest.approx(-0.3535, abs=5e-3)  # the method spec: near -0.35 1/s
    # the controller as implemented linearises to A_aug - B_aug [K K_i] (autograd at the goal)
    xg = torch.tensor(system.x_goal)

    def closed_loop(y):
        x, z = y[:6].unsqueeze(0), y[6:].unsqueeze(0)
        u = pi.control(torch.zeros(1, dtype=F64), x, z, torch.zeros(1, dtype=torch.long))
        return torch.cat([system.dynamics(x, u)[0], pi.aux_derivative(None, x, z, None)[0]])

    J = torch.autograd.functional.jacobian(closed_loop, torch.cat([xg, torch.zeros(3, dtype=F64)]))
    assert np.allclose(J.numpy(), d.A_aug - d.B_aug @ np.hstack([d.K, d.K_i]), atol=1e-9)
    # u_goal holds the arm: the goal is an equilibrium of the nonlinear closed loop
    assert float(closed_loop(torch.cat([xg, torch.zeros(3, dtype=F64)])).abs().max()) < 1e-12


def _near_goal_states(system, radii, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(len(radii), system.n_x))
    return system.x_goal + np.asarray(radii)[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True)


def test_pi_controller_brings_the_manutec_r3_to_the_goal():
    system = ManutecR3()
    pi = design_lqr_pi(system, **PAPER_WEIGHTS)
    x0 = torch.tensor(_near_goal_states(system, [0.05, 0.07, 0.1, 0.1]))
    res = simulate(system, pi, x0, 20.0, goal=system.x_goal, reach_tol=1e-3)
    assert res.event == ["reached_goal"] * 4
    assert bool((res.event_time < 20.0).all())
    assert float((res.x_final - torch.tensor(system.x_goal)).norm(dim=-1).max()) <= 1e-3 + 1e-12


def test_integral_action_removes_the_offset_of_a_wrong_load():
    """Designed for no load, run with a 3 kg load: PI reaches 1e-3, the P part alone does not."""
    design_sys, plant = ManutecR3(), ManutecR3(load_mass=3.0)
    pi = design_lqr_pi(design_sys, **PAPER_WEIGHTS)
    x0 = torch.tensor(_near_goal_states(plant, [0.08], seed=1))
    res = simulate(plant, pi, x0, 25.0, goal=plant.x_goal)
    assert res.event == ["reached_goal"]
    p_only = LinearFeedback(pi.K, pi.x_goal, pi.u_goal, control_box=plant.control_box)
    res = simulate(plant, p_only, x0, 25.0, goal=plant.x_goal)
    assert res.event == ["horizon"]
    assert float(res.closest_distance[0]) > 5e-3


def test_design_rejects_bad_input():
    system = ManutecR3()
    with pytest.raises(ShapeError, match="Q_i"):
        # six integrals: see the spec
        design_lqr_pi(system, Q_x=PAPER_WEIGHTS["Q_x"], Q_i=(10.0, 4500.0, 800.0, 0.0, 0.0, 0.0))
    with pytest.raises(ShapeError, match="x_goal"):
        design_lqr_pi(system, x_goal=[1.0, 2.0], u_goal=[0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="joint_indices"):
        design_lqr_pi(system, joint_indices=(0, 0, 1))
    with pytest.raises(ConfigError, match="stabilising"):
        # integrating all six errors with three inputs is not stabilisable
        design_lqr_pi(system, Q_i=np.ones(6), joint_indices=range(6))


@pytest.mark.parametrize("system", [DoubleIntegrator(), Pendulum(), ManutecR3()],
                         ids=lambda s: type(s).__name__)
def test_default_design_scales_to_the_system_and_stabilises_it(system):
    """No weights given: Bryson's rule from the system's boxes, integrals on its declared positions."""
    pi = design_lqr_pi(system)
    d = pi.design
    assert pi.joint_indices == system.position_indices
    assert d.care_residual() < 1e-6 * max(1.0, float(np.abs(d.P).max()))
    assert np.all(d.eigenvalues.real < 0)
    half_x = (system.state_box.upper - system.state_box.lower) / 2
    half_u = (system.control_box.upper - system.control_box.lower) / 2
    n_x = system.n_x
    assert np.allclose(np.diag(d.Q_aug)[:n_x], 1 / half_x**2)
    assert np.allclose(np.diag(d.Q_aug)[n_x:], 1 / half_x[list(system.position_indices)] ** 2)
    assert np.allclose(np.diag(d.R), 1 / half_u**2)


def test_a_system_without_declared_positions_is_told_what_to_declare():
    class Bare(DoubleIntegrator):
        position_indices = None

    with pytest.raises(ConfigError, match=r"^Bare declares no position_indices \(which states are positions\): set the "
                       r"class attributes position_indices and velocity_indices, or pass joint_indices$"):
        design_lqr_pi(Bare())
    assert design_lqr_pi(Bare(), joint_indices=(0,)).joint_indices == (0,)

    class Mismatched(DoubleIntegrator):
        velocity_indices = (0,)

    with pytest.raises(ConfigError, match="velocity_indices"):
        design_lqr_pi(Mismatched())
    # underactuated: integrating both positions of the cart-pole with one force is not stabilisable
    with pytest.raises(ConfigError, match=r"^CartPole has 2 positions but 1 control\(s\): integral action on every "
                       r"position is not stabilisable; choose joint_indices \(at most n_u\)$"):
        design_lqr_pi(CartPole())
    assert np.all(design_lqr_pi(CartPole(), joint_indices=(0,)).design.eigenvalues.real < 0)


def test_half_widths_fall_back_to_one_where_a_bound_is_infinite_or_without_width():
    from torchtraj.box import Box
    from torchtraj.simulation.lqr import _half_widths, default_weights

    box = Box([-np.inf, 2.0, -0.25, -3.0], [1.0, 2.0, 0.25, 1.0])
    np.testing.assert_array_equal(_half_widths(box), [1.0, 1.0, 0.25, 2.0])
    np.testing.assert_array_equal(_half_widths(box, [3, 2]), [2.0, 0.25])
    system = ManutecR3()
    assert all(np.array_equal(a, b) for a, b in zip(default_weights(system),
                                                    default_weights(system, system.position_indices)))


def test_a_goal_given_in_part_takes_the_rest_from_the_problem():
    system = ManutecR3()
    problem = system.point_to_point()
    both = design_lqr_pi(system, **PAPER_WEIGHTS)
    only_x = design_lqr_pi(system, x_goal=problem.x_goal.reshape(1, -1), **PAPER_WEIGHTS)  # (1, n_x) is flattened
    only_u = design_lqr_pi(system, u_goal=problem.u_goal.reshape(1, -1), **PAPER_WEIGHTS)
    for pi in (only_x, only_u):
        np.testing.assert_array_equal(pi.x_goal.numpy(), problem.x_goal)
        np.testing.assert_array_equal(pi.u_goal.numpy(), problem.u_goal)
        np.testing.assert_allclose(pi.K.numpy(), both.K.numpy(), rtol=1e-12, atol=1e-12)
    assert float(np.abs(problem.u_goal).max()) > 1.0  # the arm's holding torques: a zero u_goal would show
    A, B = system.linearize(problem.x_goal, problem.u_goal)
    np.testing.assert_array_equal(both.design.A, A)
    np.testing.assert_array_equal(both.design.B, B)
    assert both.control_box is system.control_box
    assert design_lqr_pi(system, clip=False, **PAPER_WEIGHTS).control_box is None
    with pytest.raises(ConfigError, match=r"^x_goal and u_goal must be fully specified \(no NaN\) for the LQR design$"):
        design_lqr_pi(system, x_goal=np.r_[problem.x_goal[:5], np.nan], u_goal=problem.u_goal)


def test_bad_indices_and_weights_are_refused_naming_them():
    system = ManutecR3()
    for joints in ((0, 6), (6,), (-1, 2), ()):
        with pytest.raises(ConfigError, match=r"joint_indices .* must be distinct indices into the 6 states"):
            design_lqr_pi(system, joint_indices=joints)
    with pytest.raises(ConfigError, match=r"^CartPole has 2 positions but 1 control\(s\)"):
        design_lqr_pi(CartPole())
    with pytest.raises(ShapeError, match=r"^Q_x: expected a scalar, \(6,\) or \(6, 6\)"):
        design_lqr_pi(system, Q_x=np.ones(5))
    with pytest.raises(ShapeError, match=r"^Q_u: expected a scalar, \(3,\) or \(3, 3\)"):
        design_lqr_pi(system, Q_u=np.ones(2))
    with pytest.raises(ShapeError, match=r"^Q_i: expected a scalar, \(2,\) or \(2, 2\)"):
        design_lqr_pi(system, Q_i=np.ones(3), joint_indices=(0, 1))


def test_declared_indices_are_checked_naming_the_system():
    class NoPositions(DoubleIntegrator):
        position_indices = None

    class Overlapping(DoubleIntegrator):
        position_indices, velocity_indices = (0,), (0,)

    with pytest.raises(ConfigError, match=r"^NoPositions declares no position_indices"):
        design_lqr_pi(NoPositions())
    with pytest.raises(ConfigError, match=r"^Overlapping: velocity_indices \(0,\) must pair one-to-one"):
        design_lqr_pi(Overlapping())



def test_the_fast_integral_handover_reaches_the_goal_sooner_than_the_papers():
    """configs/handover/manutec_r3_fast_integral.yaml: slowest pole near -1.12 1/s (paper: -0.35); from
    the same states at rest 0.14 from the goal in the joints (inside c_in) it reaches 1e-3 sooner from
    every one, and the slowest start in at most 60 % of the paper's time (about 4 s against 7.8 s)."""
    configs = Path(__file__).resolve().parents[1] / "configs" / "handover"
    system = ManutecR3()
    offsets = np.random.default_rng(0).normal(size=(6, 3))
    x0 = np.tile(system.x_goal, (6, 1))
    x0[:, :3] += 0.14 * offsets / np.linalg.norm(offsets, axis=1, keepdims=True)
    found = {}
    for name in ("manutec_r3_paper", "manutec_r3_fast_integral"):
        settings = Handover.from_dict(configs / f"{name}.yaml")
        pi = design_lqr_pi(system, Q_x=settings.Q_x, Q_u=settings.Q_u, Q_i=settings.Q_i)
        res = simulate(system, pi, torch.tensor(x0), 20.0, goal=system.x_goal, reach_tol=1e-3)
        assert res.event == ["reached_goal"] * 6
        found[name] = (pi.design.slowest_pole, res.event_time.numpy())
    (slow_paper, t_paper), (slow_fast, t_fast) = found["manutec_r3_paper"], found["manutec_r3_fast_integral"]
    assert slow_paper == pytest.approx(-0.3535, abs=5e-3) and slow_fast == pytest.approx(-1.116, abs=5e-3)
    assert np.all(t_fast < t_paper) and t_fast.max() < 0.6 * t_paper.max()
