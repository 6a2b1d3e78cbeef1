"""Hand-over settings and the policies' own contracts: defaults computed by hand, the settings'
round trips and errors, each policy against its formula, transitions at the start of a run, and a
row whose state overflows ending alone."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch

from torchtraj.errors import ConfigError, DTypeError, NonFiniteError, ShapeError
from torchtraj.simulation import (
    CallablePolicy,
    ConstantControl,
    Handover,
    LearnedPolicy,
    LinearFeedback,
    LQRPIController,
    SwitchedPolicy,
    design_lqr_pi,
    simulate,
)
from torchtraj.simulation.policies import Policy
from torchtraj.simulation.simulator import numpy_result
from torchtraj.systems import DoubleIntegrator, ManutecR3

F64 = torch.float64


# --- Handover settings ----------------------------------------------------------------------------------------
def test_default_radii_are_three_percent_of_the_position_half_widths_and_four_times_that():
    system = ManutecR3()
    lo, hi = system.state_box.lower, system.state_box.upper
    half = (hi - lo)[list(system.position_indices)] / 2
    c_in, c_out = Handover().radii(system)
    assert c_in == pytest.approx(0.03 * math.sqrt(float((half ** 2).sum())), rel=1e-15)
    assert c_out == pytest.approx(4 * c_in, rel=1e-15)
    # joint_indices choose the positions; c_out given alone keeps the scaled c_in
    c_in0, c_out0 = Handover(joint_indices=[0], c_out=5.0).radii(system)
    assert c_in0 == pytest.approx(0.03 * half[0], rel=1e-15) and c_out0 == 5.0
    assert Handover(c_in=0.2).radii(system) == (0.2, pytest.approx(0.8))
    # radii given are refused when the settings are made; a scaled c_in above a given c_out for the system
    for c_in, c_out in ((0.0, 1.0), (-0.1, 0.5)):
        with pytest.raises(ConfigError, match=r"^handover\.c_in must be a positive finite number"):
            Handover(c_in=c_in, c_out=c_out)
    for c_in, c_out in ((0.5, 0.5), (0.6, 0.5)):
        with pytest.raises(ConfigError, match=r"^handover\.c_in must be below handover\.c_out"):
            Handover(c_in=c_in, c_out=c_out)
    with pytest.raises(ConfigError, match=r"need 0 < c_in < c_out"):
        Handover(c_out=1e-6).radii(system)


def test_settings_round_trip_through_dicts_files_and_replace(tmp_path):
    settings = Handover(Q_x=np.array([1.0, 2.0]), Q_u=np.float64(0.5), Q_i=[3.0], c_in=0.1, c_out=0.4,
                        exit_distance="joints", on_exit="switch_back", joint_indices=[0])
    plain = settings.to_dict()
    assert plain == {"Q_x": [1.0, 2.0], "Q_u": 0.5, "Q_i": [3.0], "c_in": 0.1, "c_out": 0.4,
                     "exit_distance": "joints", "on_exit": "switch_back", "joint_indices": [0]}
    assert type(plain["Q_u"]) is float and type(plain["Q_x"]) is list  # plain data (YAML / JSON)
    assert Handover.from_dict(plain) == Handover(**plain)
    assert Handover.from_dict(settings) is settings
    assert Handover.from_dict(None) == Handover()
    path = tmp_path / "handover.yaml"
    path.write_text("c_in: 0.1\nc_out: 0.3\non_exit: switch_back\n")
    assert Handover.from_dict(str(path)) == Handover(c_in=0.1, c_out=0.3, on_exit="switch_back")
    assert Handover.from_dict(path) == Handover.from_dict(str(path))
    assert settings.replace(c_in=0.2, c_out=None).to_dict() == {**plain, "c_in": 0.2}  # None keeps the value


def test_bad_settings_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown hand-over setting\(s\) \['c_inn'\]; known: \['Q_x'"):
        Handover.from_dict({"c_inn": 0.1})
    with pytest.raises(ConfigError, match=r"exit_distance must be 'state' or 'joints', got 'full'"):
        Handover(exit_distance="full")
    with pytest.raises(ConfigError, match=r"on_exit must be 'fail' or 'switch_back', got 'stop'"):
        Handover(on_exit="stop")
    with pytest.raises(ConfigError, match=r"hand-over settings file .*nope\.yaml does not exist"):
        Handover.from_dict(tmp_path / "nope.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"list\.yaml: hand-over settings must be a mapping, got list"):
        Handover.from_dict(tmp_path / "list.yaml")
    (tmp_path / "empty.yaml").write_text("")
    assert Handover.from_dict(tmp_path / "empty.yaml") == Handover()


def test_build_designs_the_pi_controller_with_these_settings():
    system = DoubleIntegrator()
    learned = ConstantControl([0.0])
    settings = Handover(Q_x=[2.0, 0.5], Q_u=0.7, Q_i=[1.5], c_in=0.2, c_out=0.9, exit_distance="joints",
                        on_exit="switch_back")
    switched = settings.build(system, learned, x_goal=[0.5, 0.0], u_goal=[0.0])
    reference = design_lqr_pi(system, [0.5, 0.0], [0.0], Q_x=[2.0, 0.5], Q_u=0.7, Q_i=[1.5])
    assert isinstance(switched, SwitchedPolicy) and switched.learned is learned
    np.testing.assert_array_equal(switched.pi.K.numpy(), reference.K.numpy())
    np.testing.assert_array_equal(switched.pi.K_i.numpy(), reference.K_i.numpy())
    np.testing.assert_array_equal(switched.pi.x_goal.numpy(), [0.5, 0.0])
    assert (switched.c_in, switched.c_out, switched.on_exit, switched.exit_distance) == (0.2, 0.9, "switch_back",
                                                                                       "joints")
    assert switched.pi.control_box is system.control_box  # the controls are clipped
    default = Handover().build(system, learned)  # the system's goal, scaled weights and radii
    assert (default.c_in, default.c_out) == Handover().radii(system)
    np.testing.assert_array_equal(default.pi.x_goal.numpy(), system.point_to_point().x_goal)
    # a goal control of its own and integrals on two of the arm's three joints reach the design
    arm = ManutecR3()
    problem = arm.point_to_point()
    weights = {"Q_x": [80.0, 350.0, 100.0, 0.0, 0.0, 0.0], "Q_i": [10.0, 4500.0]}
    u_goal = problem.u_goal + 0.5
    switched = Handover(**weights, joint_indices=[0, 1]).build(arm, ConstantControl(problem.u_goal), problem.x_goal,
                                                               u_goal)
    reference = design_lqr_pi(arm, problem.x_goal, u_goal, **weights, joint_indices=[0, 1])
    assert switched.pi.joint_indices == (0, 1)
    np.testing.assert_array_equal(switched.pi.u_goal.numpy(), u_goal)
    np.testing.assert_array_equal(switched.pi.K_i.numpy(), reference.K_i.numpy())


# --- the policies -------------------------------------------------------------------------------------------
def test_each_policy_follows_its_formula_and_clips():
    system = DoubleIntegrator(u_max=1.0)
    x = torch.tensor([[0.5, -0.2], [3.0, 1.0], [-2.0, 0.0]], dtype=F64)
    K = np.array([[0.8, 0.3]])
    linear = LinearFeedback(K, [0.1, 0.0], [0.2], control_box=system.control_box)
    raw = 0.2 - (x.numpy() - [0.1, 0.0]) @ K.T
    np.testing.assert_allclose(linear(0.0, x).numpy(), np.clip(raw, -1.0, 1.0), rtol=0, atol=1e-15)
    assert float(linear(0.0, x).abs().max()) == 1.0  # rows 2 and 3 saturate
    np.testing.assert_allclose(LinearFeedback(K, [0.1, 0.0], [0.2])(0.0, x).numpy(), raw, atol=1e-15)

    fn = CallablePolicy(lambda t, x: x[:, :1] * 2 + t.unsqueeze(-1), n_u=1, control_box=system.control_box)
    np.testing.assert_allclose(fn(0.1, x).numpy(), np.clip(2 * x.numpy()[:, :1] + 0.1, -1, 1), rtol=0,
                               atol=1e-15)
    free = CallablePolicy(lambda t, x: x[:, :1] * 2 + t.unsqueeze(-1), n_u=1)  # unclipped: t shows
    np.testing.assert_allclose(free(0.1, x).numpy(), 2 * x.numpy()[:, :1] + 0.1, rtol=0,
                               atol=1e-15)  # t in the state's dtype (0.1 in float32 is off by 1.5e-9)

    class Linear:  # predict_mean as numpy float32: cast to the state's dtype
        def predict_mean(self, x):
            return (x.numpy() @ np.array([[1.0], [-1.0]])).astype(np.float32)

    learned = LearnedPolicy(Linear(), system.control_box)
    u = learned(0.0, x)
    assert u.dtype == F64 and learned.n_u == 1
    np.testing.assert_allclose(u.numpy(), np.clip(x.numpy() @ [[1.0], [-1.0]], -1, 1), atol=1e-6)

    class Single:  # a float32 tensor too
        def predict_mean(self, x):
            return torch.ones(x.shape[0], 1, dtype=torch.float32) * 0.5

    assert LearnedPolicy(Single(), system.control_box)(0.0, x).dtype == F64
    assert CallablePolicy(lambda t, x: torch.zeros(x.shape[0], 1, dtype=torch.float32), n_u=1)(0.0, x).dtype == F64

    pi = LQRPIController([[1.0, 2.0]], [[0.5]], [1.0, 0.0], [0.3], (0,), control_box=None)
    z = torch.tensor([[0.4], [-1.0], [0.0]], dtype=F64)
    mode = torch.zeros(3, dtype=torch.long)
    expected = 0.3 - (x.numpy() - [1.0, 0.0]) @ [[1.0], [2.0]] - 0.5 * z.numpy()
    np.testing.assert_allclose(pi.control(torch.zeros(3), x, z, mode).numpy(), expected, atol=1e-15)
    np.testing.assert_allclose(pi.aux_derivative(None, x, z, mode).numpy(), x.numpy()[:, :1] - 1.0, atol=1e-15)
    assert pi.n_aux == 1 and pi.n_u == 1


def test_switched_policy_uses_each_part_in_its_mode_and_integrates_only_in_pi_mode():
    pi = LQRPIController([[1.0, 2.0]], [[0.5]], [0.0, 0.0], [0.0], (0,))
    learned = ConstantControl(torch.tensor([[0.7], [0.8], [0.9]], dtype=F64))
    switched = SwitchedPolicy(learned, pi, c_in=0.3, c_out=1.0, exit_distance="joints")
    x = torch.tensor([[0.2, 2.0], [1.0, 0.0], [0.1, 0.1]], dtype=F64)
    aux = torch.cat([learned.initial_aux(x), torch.tensor([[0.1], [0.2], [0.3]], dtype=F64)], -1)
    mode = torch.tensor([1, 0, 1])
    t = torch.zeros(3, dtype=F64)
    u = switched.control(t, x, aux, mode)
    np.testing.assert_allclose(u[:, 0].numpy(), [-(0.2 + 4.0 + 0.05), 0.8, -(0.1 + 0.2 + 0.15)], atol=1e-15)
    d = switched.aux_derivative(t, x, aux, mode)
    np.testing.assert_array_equal(d.numpy(), [[0.0, 0.2], [0.0, 0.0], [0.0, 0.1]])  # z moves in PI mode only
    # guard: entry by the joints (c_in - |q|), exit by the joints here (|q| - c_out), by the state otherwise
    np.testing.assert_allclose(switched.guard(t, x, aux, mode).numpy(), [0.2 - 1.0, 0.3 - 1.0, 0.1 - 1.0])
    by_state = SwitchedPolicy(learned, pi, c_in=0.3, c_out=1.0)
    np.testing.assert_allclose(by_state.guard(t, x, aux, mode).numpy(),
                               [math.hypot(0.2, 2.0) - 1.0, 0.3 - 1.0, math.hypot(0.1, 0.1) - 1.0])
    assert switched.initial_mode(x).tolist() == [1, 0, 1]
    fired = torch.tensor([True, True, False])
    new_aux, new_mode, failed = switched.transition(t, x, aux, mode, fired)
    assert new_mode.tolist() == [1, 1, 1] and failed.tolist() == [True, False, False]
    assert new_aux[:, 1].tolist() == [0.1, 0.0, 0.3]  # z restarts at zero on entry only
    back = SwitchedPolicy(learned, pi, c_in=0.3, c_out=1.0, on_exit="switch_back")
    _, new_mode, failed = back.transition(t, x, aux, mode, fired)
    assert new_mode.tolist() == [0, 1, 1] and not bool(failed.any())


class Timed(Policy):
    """``u = t``, one auxiliary state with ``z' = t``: shows the time a wrapper passes on."""

    n_u, n_aux = 1, 1

    def control(self, t, x, aux, mode):
        return t.unsqueeze(-1).to(x)

    def aux_derivative(self, t, x, aux, mode):
        return t.unsqueeze(-1).to(x)


def test_switched_policy_passes_the_time_on_and_is_callable_from_the_state():
    pi = LQRPIController([[1.0, 2.0]], [[0.5]], [0.0, 0.0], [0.0], (0,))
    switched = SwitchedPolicy(Timed(), pi, c_in=0.3, c_out=1.0)
    x = torch.tensor([[1.0, 0.0], [0.1, 0.5]], dtype=F64)  # learned mode, PI mode
    aux = torch.tensor([[0.0, 0.0], [0.0, 0.2]], dtype=F64)
    t = torch.tensor([0.25, 0.75], dtype=F64)
    mode = torch.tensor([0, 1])
    u = switched.control(t, x, aux, mode)
    np.testing.assert_allclose(u[:, 0].numpy(), [0.25, -(0.1 + 1.0 + 0.1)], rtol=0, atol=1e-15)
    d = switched.aux_derivative(t, x, aux, mode)
    # the learned part's states run in both modes (for a switch back), the integrator in PI mode only
    np.testing.assert_allclose(d.numpy(), [[0.25, 0.0], [0.75, 0.1]], rtol=0, atol=1e-15)
    # policy(t, x): the initial mode from the state, zero auxiliary states
    np.testing.assert_allclose(switched(0.5, x)[:, 0].numpy(), [0.5, -(0.1 + 1.0)], rtol=0, atol=1e-15)


def test_switched_policy_defaults_error_control_and_entry_on_the_boundary():
    pi = LQRPIController([[1.0, 2.0]], [[0.5]], [0.0, 0.0], [0.0], (0,))
    switched = SwitchedPolicy(ConstantControl([0.0]), pi)
    assert (switched.c_in, switched.c_out, switched.on_exit, switched.exit_distance) == (0.15, 0.6, "fail", "state")
    assert switched.aux_error_control is False  # the constant controls stay outside the error control
    assert SwitchedPolicy(LinearFeedback([[1.0, 1.0]], [0.0, 0.0], [0.0]), pi).aux_error_control is True
    on_boundary = SwitchedPolicy(ConstantControl([0.0]), pi, c_in=0.25, c_out=1.0)
    x0 = torch.tensor([[0.25, 3.0], [-0.25, 0.0], [0.2500001, 0.0]], dtype=F64)
    assert on_boundary.initial_mode(x0).tolist() == [1, 1, 0]  # ||q - q_goal|| <= c_in hands over


def test_learned_policy_takes_n_u_from_the_argument_before_the_box():
    from torchtraj.box import Box

    class Two:
        def predict_mean(self, x):
            return torch.stack([x[:, 0], -x[:, 0]], -1) * 3

    policy = LearnedPolicy(Two(), Box([-1.0], [1.0]), n_u=2)  # one bound for both controls
    assert policy.n_u == 2
    np.testing.assert_allclose(policy(0.0, torch.tensor([[0.2, 0.0], [1.0, 0.0]], dtype=F64)).numpy(),
                               [[0.6, -0.6], [1.0, -1.0]], rtol=0, atol=1e-15)


def test_policies_refuse_bad_shapes_and_settings():
    system = DoubleIntegrator()
    x = torch.zeros(3, 2, dtype=F64)
    with pytest.raises(ShapeError, match=r"x: expected shape \(B, n_x\), got \(2,\)"):
        LinearFeedback([[1.0, 1.0]], [0.0, 0.0], [0.0])(0.0, torch.zeros(2))
    with pytest.raises(ShapeError, match=r"policy function returned shape \(3, 2\), expected \(3, 1\)"):
        CallablePolicy(lambda t, x: x, n_u=1)(0.0, x)
    with pytest.raises(ConfigError, match=r"object has no predict_mean\(x\) method"):
        LearnedPolicy(object(), system.control_box)

    class Wide:
        def predict_mean(self, x):
            return torch.zeros(x.shape[0], 2, dtype=x.dtype)

    with pytest.raises(ShapeError, match=r"predict_mean returned shape \(3, 2\), expected \(3, 1\)"):
        LearnedPolicy(Wide(), system.control_box)(0.0, x)
    with pytest.raises(ShapeError, match=r"K: expected shape \(n_u, n_x\), got \(2,\)"):
        LinearFeedback([1.0, 1.0], [0.0, 0.0], [0.0])
    with pytest.raises(ShapeError, match=r"x_ref \(3,\) / u_ref \(1,\) do not match K \(1, 2\)"):
        LinearFeedback([[1.0, 1.0]], [0.0, 0.0, 0.0], [0.0])
    with pytest.raises(DTypeError, match=r"^x: expected a numeric array, got str"):
        LinearFeedback([[1.0, 1.0]], [0.0, 0.0], [0.0])(0.0, "state")
    with pytest.raises(DTypeError, match=r"^u: expected a numeric array, got str"):
        ConstantControl("full throttle")
    with pytest.raises(DTypeError, match=r"^u: expected a numeric array, got str"):
        CallablePolicy(lambda t, x: "full throttle", n_u=1)(0.0, x)

    class Talker:
        def predict_mean(self, x):
            return "full throttle"

    with pytest.raises(DTypeError, match=r"^predict_mean\(x\): expected a numeric array, got str"):
        LearnedPolicy(Talker(), system.control_box)(0.0, x)
    with pytest.raises(NonFiniteError, match=r"^u: 1 non-finite"):
        ConstantControl([0.0, math.nan])
    with pytest.raises(ShapeError, match=r"u: expected shape \(n_u,\) or \(B, n_u\), got \(1, 1, 1\)"):
        ConstantControl(torch.zeros(1, 1, 1))
    with pytest.raises(ShapeError, match=r"^ConstantControl holds 3 controls but x has 4 rows"):
        ConstantControl(torch.zeros(3, 1)).initial_aux(torch.zeros(4, 2))
    for name in ("K", "x_ref", "u_ref"):
        args = {"K": [[1.0, 1.0]], "x_ref": [0.0, 0.0], "u_ref": [0.0], name: "zero"}
        with pytest.raises(DTypeError, match=rf"^{name}: expected a numeric array, got str"):
            LinearFeedback(**args)
    good = {"K": [[1.0, 2.0]], "K_i": [[0.5]], "x_goal": [0.0, 0.0], "u_goal": [0.0]}
    for name in good:  # each argument named at the start of its message
        with pytest.raises(DTypeError, match=rf"^{name}: expected a numeric array, got str"):
            LQRPIController(**{**good, name: "zero"}, joint_indices=(0,))
    with pytest.raises(ShapeError, match=r"^K: expected shape \(n, 3\), got \(1, 2\)"):
        LQRPIController(**{**good, "x_goal": [0.0, 0.0, 0.0]}, joint_indices=(0,))
    with pytest.raises(ShapeError, match=r"^K_i: expected shape \(n, 2\), got \(1, 1\)"):
        LQRPIController(**good, joint_indices=(0, 1))
    with pytest.raises(ShapeError, match=r"disagree in n_u"):
        LQRPIController([[1.0, 2.0]], [[0.5], [0.5]], [0.0, 0.0], [0.0], (0,))
    pi = LQRPIController([[1.0, 2.0]], [[0.5]], [0.0, 0.0], [0.0], (0,))
    learned = ConstantControl([0.0])
    for c_in, c_out in ((0.5, 0.5), (0.0, 0.5)):
        with pytest.raises(ConfigError, match=rf"need 0 < c_in < c_out, got c_in={c_in}, c_out={c_out}"):
            SwitchedPolicy(learned, pi, c_in=c_in, c_out=c_out)
    with pytest.raises(ConfigError, match=r"on_exit must be 'fail' or 'switch_back', got 'x'"):
        SwitchedPolicy(learned, pi, on_exit="x")
    with pytest.raises(ConfigError, match=r"exit_distance must be 'state' or 'joints', got 'x'"):
        SwitchedPolicy(learned, pi, exit_distance="x")
    with pytest.raises(ShapeError, match=r"learned policy has n_u=2 but the PI controller 1"):
        SwitchedPolicy(ConstantControl([0.0, 0.0]), pi)


# --- the simulator around the policies ------------------------------------------------------------------------
def test_a_run_starting_in_the_pi_region_but_outside_its_exit_fails_or_switches_back_at_time_zero():
    system = DoubleIntegrator(u_max=5.0, x_max=(5.0, 5.0))
    pi = design_lqr_pi(system, [0.0, 0.0], [0.0], Q_x=(1.0, 0.0), Q_u=1.0, Q_i=(1.0,), joint_indices=(0,))
    learned = ConstantControl([-1.0])
    x0 = torch.tensor([[0.1, 2.0], [0.1, 0.1], [2.0, 0.0]], dtype=F64)  # fast near the goal / in the region / far
    grid = torch.linspace(0, 0.5, 6, dtype=F64)
    res = simulate(system, SwitchedPolicy(learned, pi, c_in=0.3, c_out=1.0), x0, 0.5, grid)
    assert res.event == ["left_pi_region", "horizon", "horizon"]
    assert float(res.event_time[0]) == 0.0 and int(res.n_steps[0]) == 0
    assert res.switch_time[:2].tolist() == [0.0, 0.0] and math.isnan(float(res.switch_time[2]))
    assert torch.isnan(res.x[0, 1:]).all() and torch.equal(res.x[0, 0], x0[0])
    back = simulate(system, SwitchedPolicy(learned, pi, c_in=0.3, c_out=1.0, on_exit="switch_back"), x0[:1], 0.5,
                    grid)
    assert back.event == ["horizon"] and int(back.mode[0, 0]) == 0  # the learned policy drives it from t = 0
    np.testing.assert_allclose(back.u[0, :, 0].numpy(), -1.0)
    np.testing.assert_allclose(back.x[0, :, 1].numpy(), 2.0 - grid.numpy(), atol=1e-12)
    assert float(back.switch_time[0]) == 0.0  # it was in PI mode at the start, then switched back


def test_a_derivative_that_overflows_the_error_scale_starts_at_scipys_floor_step():
    """|u| = 2e300: the first-step heuristic's 0 / 0 once gave a NaN step that was rejected forever
    (the run never ended); now the row starts at scipy's 1e-6 and follows p = 2 + 1e300 t^2."""
    system = DoubleIntegrator(u_max=1e308, x_max=(1e308, 1e308))
    huge = CallablePolicy(lambda t, x: torch.where(x[:, :1] > 1.5, torch.full_like(x[:, :1], 2e300), -x[:, :1]),
                          n_u=1)
    x0 = torch.tensor([[2.0, 0.0], [1.0, 0.0]], dtype=F64)
    res = simulate(system, huge, x0, 1.0, check_box=False)
    assert res.event == ["horizon", "horizon"]
    # DOPRI5 is exact on the quadratic (zero error, tenfold growth): 1e-6, 1e-5, ..., 0.1, then the rest
    assert int(res.n_steps[0]) == 7 and int(res.n_rejected[0]) == 0
    np.testing.assert_allclose(res.x_final[0].numpy(), [1e300, 2e300], rtol=1e-12)
    assert float(res.x_final[1, 0]) == pytest.approx(math.cos(1.0), abs=1e-8)  # u = -p: p(t) = cos t
    unbounded = CallablePolicy(lambda t, x: torch.where(x[:, :1] > 1.5, x[:, :1] * 1e300, -x[:, :1]), n_u=1)
    with pytest.raises(NonFiniteError, match=r"u: 1 non-finite value\(s\)"):
        simulate(system, unbounded, x0, 1.0, check_box=False)


def test_a_row_whose_state_overflows_ends_alone_and_the_others_are_unaffected():
    system = DoubleIntegrator(u_max=1.7e308, x_max=(1.7e308, 1.7e308))
    policy = CallablePolicy(lambda t, x: torch.where(x[:, :1] > 1.5, torch.full_like(x[:, :1], 1.7e308),
                                                     -x[:, :1]), n_u=1)
    x0 = torch.tensor([[2.0, 0.0], [1.0, 0.0]], dtype=F64)
    # first steps of 0.5 overflow row 0's stage states (NaN derivatives for it alone); no step small
    # enough for its error control exists, so it ends where it started
    res = simulate(system, policy, x0, 2.0, check_box=False, first_step=0.5)
    assert res.event == ["step_size_underflow", "horizon"]
    assert float(res.event_time[0]) == 0.0 and int(res.n_steps[0]) == 0 and int(res.n_rejected[0]) > 100
    assert torch.equal(res.x_final[0], x0[0])
    alone = simulate(system, policy, x0[1:], 2.0, check_box=False, first_step=0.5)
    assert torch.equal(res.x_final[1], alone.x_final[0]) and int(res.n_steps[1]) == int(alone.n_steps[0])
    assert float(res.x_final[1, 0]) == pytest.approx(math.cos(2.0), abs=1e-8)
    table = numpy_result(res)
    assert table["event"].tolist() == res.event and table["n_steps"].dtype == np.int64
    np.testing.assert_array_equal(table["event_time"], res.event_time.numpy())
    assert res.batch_size == 2 and res.events_equal("horizon").tolist() == [False, True]


def test_simulator_settings_errors_name_the_setting():
    system = DoubleIntegrator()
    policy = ConstantControl([0.0])
    x0 = torch.zeros(1, 2, dtype=F64)
    run = functools.partial(simulate, max_steps=3)  # a setting let through ends fast, without the error
    with pytest.raises(ConfigError, match=r"rtol and atol must be positive, got rtol=0.0, atol=1e-09"):
        run(system, policy, x0, 1.0, rtol=0.0)
    for tol in ({"atol": 0.0}, {"atol": -1e-9}, {"rtol": -1e-8}):
        with pytest.raises(ConfigError, match=r"rtol and atol must be positive, got"):
            run(system, policy, x0, 1.0, **tol)
    for step_size in (0.0, -0.1):
        with pytest.raises(ConfigError, match=rf"step_size must be positive, got {step_size}"):
            run(system, policy, x0, 1.0, method="rk4", step_size=step_size)
    for first_step in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ConfigError, match=r"first_step must be positive and finite \(or None\), got"):
            run(system, policy, x0, 1.0, first_step=first_step)
    with pytest.raises(ConfigError, match=r"max_step must be positive, got 0.0"):
        run(system, policy, x0, 1.0, max_step=0.0)
    with pytest.raises(ConfigError, match=r"^t_final must be non-negative$"):
        run(system, policy, x0, -1.0)
    with pytest.raises(ShapeError, match=r"t_eval: expected shape \(K,\) or \(1, K\), got \(2, 3\)"):
        run(system, policy, x0, 1.0, t_eval=torch.zeros(2, 3))
    with pytest.raises(ConfigError, match=r"^t_eval must be non-negative and sorted"):
        run(system, policy, x0, 1.0, t_eval=[-0.1, 0.5])
