"""Policies under a real controller's conditions: the sampled-data closed loop (zero-order hold, delay,
measurement noise, input disturbances), plants that differ from the model, and robustness sweeps.

The numbers checked here are closed forms: the exact discretisation of the double integrator, the
delay margin of a sampled integrator (Levin & May), the steady state of a PI loop under a constant
disturbance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import torch

from tests.figures import drawn_figures  # noqa: F401 (fixture)
from torchtraj.box import Box
from torchtraj.errors import ConfigError, NonFiniteError, ShapeError
from torchtraj.problem import PointToPointProblem
from torchtraj.simulation import Handover, LinearFeedback, simulate
from torchtraj.simulation.lqr import design_lqr_pi
from torchtraj.simulation.sampled import Disturbance, simulate_sampled
from torchtraj.systems import DoubleIntegrator, ManutecR3, Pendulum, as_system, system_spec
from torchtraj.systems.perturbed import Friction, InputGain

F64 = {"dtype": torch.float64}
K_DI = np.array([[1.0, 2.0]])  # u = -(p + 2 v): a double pole at -1


def free_double_integrator() -> DoubleIntegrator:
    return DoubleIntegrator(u_max=1e9, x_max=(1e9, 1e9))


def linear(K=K_DI, box=None) -> LinearFeedback:
    return LinearFeedback(K, [0.0] * np.shape(K)[1], [0.0] * np.shape(K)[0], box)


def exact_discretisation(A, B, h):
    """``(Phi, Gamma)`` of ``x_{k+1} = Phi x_k + Gamma u_k`` (zero-order hold), by one matrix exponential."""
    n, m = B.shape
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    return M[:n, :n], M[:n, n:]


class Integrator(DoubleIntegrator):
    """``xdot = u``: the first-order plant of the delay-margin test."""

    state_names, state_units, control_names = ("x",), ("m",), ("u",)
    position_indices = velocity_indices = None

    def __init__(self):
        self.state_box, self.control_box = Box.symmetric([1e6]), Box.symmetric([1e9])

    def config(self):
        return {}

    def rhs(self, x, u, ops):
        return [u[0] + 0 * x[0]]

    def point_to_point(self):
        return PointToPointProblem(x_start=[1.0], x_goal=[0.0], state_box=self.state_box,
                                   control_box=self.control_box, final_time_bounds=(0.1, 1.0))


# ---------------------------------------------------------------------------------------------- sampled data
@pytest.mark.parametrize("delay", [0, 2])
def test_sampled_loop_equals_the_exact_discretisation(delay):
    h, n = 0.1, 60
    x0 = torch.tensor([[1.0, 0.0], [0.3, -0.5]], **F64)
    res = simulate_sampled(free_double_integrator(), linear(), x0, n * h, sample_time=h, delay=delay, max_step=h,
                           check_box=False)
    Phi, Gamma = exact_discretisation(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), h)
    xs, us = [x0.numpy()], []
    for k in range(n):
        u_cmd = -xs[max(k - delay, 0)] @ K_DI.T  # before the first delayed command: the first command
        us.append(u_cmd)
        xs.append(xs[-1] @ Phi.T + u_cmd @ Gamma.T)
    expected = np.stack(xs, 1)
    assert res.event == ["horizon", "horizon"] and res.n_samples.tolist() == [n, n]
    assert np.abs(res.x.numpy() - expected).max() < 1e-10
    assert np.abs(res.x_final.numpy() - expected[:, -1]).max() < 1e-10
    assert np.abs(res.u[:, :n].numpy() - np.stack(us, 1)).max() < 1e-10
    assert torch.allclose(res.t[0], torch.arange(n + 1, **F64) * h)
    assert res.settings["sample_time"] == h and res.settings["delay"] == delay


def test_sampled_loop_converges_to_the_continuous_one_as_h_goes_to_zero():
    system, policy = DoubleIntegrator(), linear(box=DoubleIntegrator().control_box)  # saturates at first
    x0 = torch.tensor([[2.0, 1.0], [-1.0, 0.5]], **F64)
    grid = torch.linspace(0.0, 2.0, 5, **F64)
    cont = simulate(system, policy, x0, 2.0, grid, rtol=1e-11, atol=1e-12, max_step=0.01).x
    errors = []
    for h in (0.1, 0.01, 0.001):
        res = simulate_sampled(system, policy, x0, 2.0, sample_time=h, record_every=round(0.5 / h))
        errors.append(float((res.x - cont).abs().max()))
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] / errors[1] > 5 and errors[1] / errors[2] > 5  # first order in h (the hold lags h / 2)
    assert errors[2] < 5e-3


def test_delay_sweep_finds_the_analytic_delay_margin():
    """``xdot = -k x(t - D h)`` sampled at ``h``: ``x_{k+1} = x_k - a x_{k-D}`` with ``a = k h`` is stable
    iff ``a < 2 sin(pi / (2 (2 D + 1)))`` (Levin & May 1976).  For ``k = 1``, ``h = 0.1`` the first unstable
    delay is ``D = 16`` samples (the continuous-time margin ``k tau < pi / 2`` gives 15.7 samples)."""
    k_gain, h = 1.0, 0.1
    delays = torch.arange(10, 21)
    analytic = next(d for d in range(100) if k_gain * h >= 2 * math.sin(math.pi / (2 * (2 * d + 1))))
    assert analytic == 16 and abs(analytic - math.pi / 2 / (k_gain * h)) < 1
    x0 = torch.ones(len(delays), 1, **F64)
    res = simulate_sampled(Integrator(), linear([[k_gain]]), x0, 200.0, sample_time=h, delay=delays, max_step=h,
                           record_every=None)
    grows = res.x_final[:, 0].abs() > 1.0
    found = int(delays[grows.nonzero()[0, 0]])
    assert not grows[delays < found].any() and grows[delays >= found].all()
    assert abs(found - analytic) <= 1
    assert res.settings["delay"] == delays.tolist()


def test_delay_in_seconds_is_a_whole_number_of_samples():
    x0 = torch.tensor([[1.0, 0.0]], **F64)
    a = simulate_sampled(free_double_integrator(), linear(), x0, 1.0, sample_time=0.05, delay_time=0.15, max_step=0.05)
    b = simulate_sampled(free_double_integrator(), linear(), x0, 1.0, sample_time=0.05, delay=3, max_step=0.05)
    assert torch.equal(a.x, b.x)
    with pytest.raises(ConfigError, match="whole number of samples"):
        simulate_sampled(free_double_integrator(), linear(), x0, 1.0, sample_time=0.05, delay_time=0.12)


def test_measurement_and_disturbance_noise_are_reproducible_under_the_seed():
    system, policy = DoubleIntegrator(), linear(box=DoubleIntegrator().control_box)
    x0 = torch.tensor([[1.0, 0.0], [0.5, 0.2], [0.5, 0.2]], **F64)
    noisy = {"sample_time": 0.01, "noise_std": [1e-2, 2e-2], "record_every": 10}

    def run(seed, dseed=0, **kw):
        dist = Disturbance(noise_std=0.05, noise_bandwidth=5.0, seed=dseed)
        return simulate_sampled(system, policy, x0, 2.0, noise_seed=seed, disturbance=dist, **{**noisy, **kw})

    a, b, c, d = run(3), run(3), run(4), run(3, dseed=1)
    assert torch.equal(a.x, b.x) and a.event == b.event
    assert not torch.allclose(a.x, c.x) and not torch.allclose(a.x, d.x)
    clean = simulate_sampled(system, policy, x0, 2.0, sample_time=0.01, record_every=10)
    assert (a.x - clean.x).abs().max() > 1e-4  # the noise acts
    assert not torch.equal(a.x[1], a.x[2])  # rows draw their own noise
    assert a.settings["noise_seed"] == 3 and a.settings["noise_std"] == [1e-2, 2e-2]
    assert a.settings["disturbance"]["seed"] == 0 and a.settings["disturbance"]["noise_bandwidth"] == 5.0
    # per-row noise levels: a row without noise is the clean rollout
    rows = simulate_sampled(system, policy, x0, 2.0, sample_time=0.01, record_every=10, noise_std=[[0.0], [0.1], [0.0]])
    assert torch.equal(rows.x[0], clean.x[0]) and torch.equal(rows.x[2], clean.x[2])
    assert not torch.equal(rows.x[1], clean.x[1])


def test_a_step_disturbance_acts_from_its_time_on():
    system, policy = free_double_integrator(), linear()
    x0 = torch.zeros(1, 2, **F64)
    res = simulate_sampled(system, policy, x0, 2.0, sample_time=0.1, max_step=0.1,
                           disturbance={"step": 0.5, "step_time": 1.0})
    assert float(res.x[0, :11].abs().max()) == 0.0 and float(res.x[0, -1, 0]) > 0.1


def test_pi_handover_rejects_a_constant_torque_disturbance_and_proportional_feedback_does_not():
    arm = ManutecR3()
    pi = design_lqr_pi(arm)
    K = pi.design.K
    switched = Handover().build(arm, LinearFeedback(K, arm.x_goal, arm.u_goal, arm.control_box))
    proportional = LinearFeedback(K, arm.x_goal, arm.u_goal, arm.control_box)
    d = torch.tensor([0.2, -0.3, 0.25], **F64)  # volts: the joint torques GEAR * d
    x0 = torch.tensor(arm.x_goal, **F64).unsqueeze(0)
    common = {"sample_time": 0.02, "max_step": 0.02, "disturbance": Disturbance(constant=d.tolist()),
              "goal": arm.x_goal, "stop_at_goal": False, "record_every": None}
    with_pi = simulate_sampled(arm, switched, x0, 25.0, **common)
    without = simulate_sampled(arm, proportional, x0, 25.0, **common)
    assert with_pi.event == without.event == ["horizon"]
    assert int(with_pi.mode_final[0]) == 1  # the PI controller all along
    # the integral state converges to the value whose action cancels the disturbance: K_i z = d
    cancel = with_pi.aux_final[0] @ torch.as_tensor(pi.design.K_i, **F64).T
    assert torch.allclose(cancel, d, atol=1e-5)
    assert float((with_pi.x_final[0] - x0[0]).norm()) < 1e-5
    # the proportional law settles at the offset where its action balances d: (A - B K) dx = -B d
    A, B = pi.design.A, pi.design.B
    offset = np.linalg.solve(A - B @ K, -B @ d.numpy())
    assert np.linalg.norm(offset) > 1e-2
    assert np.allclose(without.x_final[0].numpy() - arm.x_goal, offset, atol=0.1 * np.linalg.norm(offset))  # nonlinear


def test_no_perturbation_and_a_fine_rate_converge_to_the_continuous_handover():
    system = DoubleIntegrator()
    handover = Handover(Q_x=[10.0, 1.0], Q_u=1.0, Q_i=10.0, c_in=0.3, c_out=2.0)
    policy = handover.build(system, linear(box=system.control_box))
    x0 = torch.tensor([[1.0, 0.0], [-0.8, 0.6]], **F64)
    goal = [0.0, 0.0]
    cont = simulate(system, policy, x0, 9.0, goal=goal, reach_tol=1e-3, rtol=1e-10, atol=1e-12)
    assert cont.event == ["reached_goal", "reached_goal"]
    errors = []
    for h in (0.05, 0.01):
        res = simulate_sampled(system, policy, x0, 9.0, sample_time=h, goal=goal, reach_tol=1e-3, record_every=None)
        assert res.event == cont.event
        assert torch.allclose(res.switch_time, cont.switch_time, atol=2 * h)
        errors.append(float((res.event_time - cont.event_time).abs().max()))
    assert errors[1] < errors[0] / 2.5 and errors[1] < 0.05  # first order in h


# ---------------------------------------------------------------------------------------------- bad input
class Untouchable(DoubleIntegrator):
    def _torch_dynamics(self, x, u):
        raise AssertionError("simulated although the settings were bad")


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"sample_time": -0.01}, ConfigError, "positive"),
    ({"sample_time": 0.0}, ConfigError, "positive"),
    ({"sample_time": math.nan}, NonFiniteError, "finite"),
    ({"delay": 1.5}, ConfigError, "whole number"),
    ({"delay": -1}, ConfigError, "non-negative"),
    ({"delay_time": 0.015}, ConfigError, "whole number"),
    ({"noise_std": math.nan}, NonFiniteError, "noise_std"),
    ({"noise_std": [1e-3, math.inf]}, NonFiniteError, "noise_std"),
    ({"noise_std": -1e-3}, ConfigError, "non-negative"),
    ({"noise_std": [1e-3, 1e-3, 1e-3]}, ShapeError, "noise_std"),
    ({"disturbance": {"constant": math.inf}}, NonFiniteError, "constant"),
    ({"disturbance": {"noise_std": math.nan}}, NonFiniteError, "noise_std"),
    ({"disturbance": {"amplitude": 1.0}}, ConfigError, "unknown disturbance"),
    ({"max_step": 0.0}, ConfigError, "max_step"),
    ({"model": Pendulum()}, None, None),  # same dimensions: fine
    ({"model": ManutecR3()}, ShapeError, "dimensions"),
])
def test_bad_settings_raise_before_any_simulation(kwargs, error, match):
    x0 = torch.tensor([[1.0, 0.0]], **F64)
    settings = {"sample_time": 0.01, **kwargs}
    if error is None:
        with pytest.raises(AssertionError, match="simulated"):
            simulate_sampled(Untouchable(), linear(), x0, 1.0, **settings)
        return
    with pytest.raises(error, match=match):
        simulate_sampled(Untouchable(), linear(), x0, 1.0, **settings)


def test_a_plant_with_other_dimensions_is_refused():
    x0 = torch.tensor([[1.0, 0.0]], **F64)
    with pytest.raises(ShapeError, match="controls"):
        simulate_sampled(Untouchable(), linear(np.ones((2, 2))), x0, 1.0, sample_time=0.01)
    with pytest.raises(ShapeError, match="x0"):
        simulate_sampled(ManutecR3(), linear(np.ones((3, 6))), x0, 1.0, sample_time=0.01)


# ---------------------------------------------------------------------------------------------- plants
def test_plant_perturbations_of_the_manutec_r3():
    g = torch.Generator().manual_seed(0)
    x = 0.5 * torch.randn(5, 6, generator=g, **F64)
    u = torch.randn(5, 3, generator=g, **F64)
    nominal = ManutecR3()
    # without a load, scaling every link mass and inertia by s is the same as dividing the torques by s
    scaled = ManutecR3(link_scale=1.3)
    assert torch.allclose(scaled.dynamics(x, u), nominal.dynamics(x, u / 1.3), rtol=1e-12, atol=1e-12)
    assert torch.allclose(InputGain(nominal, 1 / 1.3).dynamics(x, u), scaled.dynamics(x, u), rtol=1e-12, atol=1e-12)
    assert torch.equal(ManutecR3(link_scale=1.0).dynamics(x, u), nominal.dynamics(x, u))
    assert ManutecR3().config() == {"load_mass": 0.0}  # the nominal arm's records stay as they were
    assert as_system(system_spec(scaled)).config() == {"load_mass": 0.0, "link_scale": 1.3}
    with pytest.raises(ValueError, match="link_scale"):
        ManutecR3(link_scale=0.0)
    # friction: u - (b v + c tanh(v / w)) on each joint, in torch (fused) and CasADi alike
    rough = Friction(ManutecR3(load_mass=2.0), viscous=[0.1, 0.2, 0.3], coulomb=0.05, width=0.02)
    v = x[:, 3:]
    tau = torch.tensor([0.1, 0.2, 0.3], **F64) * v + 0.05 * torch.tanh(v / 0.02)
    assert torch.allclose(rough.dynamics(x, u), ManutecR3(load_mass=2.0).dynamics(x, u - tau), rtol=1e-12, atol=1e-12)
    casadi = np.asarray(rough.casadi_dynamics()(x[0].numpy(), u[0].numpy())).ravel()
    assert np.allclose(casadi, rough.dynamics(x[0], u[0]).numpy(), rtol=1e-12, atol=1e-12)
    assert torch.equal(Friction(nominal).dynamics(x, u), nominal.dynamics(x, u))
    rebuilt = as_system(system_spec(rough))
    assert isinstance(rebuilt, Friction) and rebuilt.config() == rough.config()
    assert np.allclose(rebuilt.holding_control(rough.x_goal), ManutecR3(load_mass=2.0).holding_control(rough.x_goal))
    assert rough.point_to_point().name == nominal.point_to_point().name
    with pytest.raises(ConfigError, match="viscous"):
        Friction(nominal, viscous=[1.0, 2.0])
    with pytest.raises(ConfigError, match="one velocity per control"):
        Friction(Integrator())


# ---------------------------------------------------------------------------------------------- sweeps
def test_nominal_conditions_are_todays_evaluation_bit_for_bit():
    import pandas as pd

    from tests.test_glue_evaluation_run import CASES, reference
    from torchtraj.evaluation import ReferenceCase, evaluate_cases
    from torchtraj.evaluation.robustness import evaluate_conditions

    system = DoubleIntegrator()
    cases = [ReferenceCase(k, reference(x0), g, d) for k, x0, g, d in CASES]
    policy = linear(box=system.control_box)
    today, _ = evaluate_cases(policy, cases, system, progress=False)
    pd.testing.assert_frame_equal(evaluate_conditions(policy, cases, system, system.point_to_point()), today)
    # the plant equal to the model (a friction-free Friction wrapper): the same numbers
    same = evaluate_conditions(policy, cases, system, system.point_to_point(), plant=Friction(system))
    pd.testing.assert_frame_equal(same, today)
    with pytest.raises(ConfigError, match="sample_time"):
        evaluate_conditions(policy, cases, system, system.point_to_point(), noise_std=1e-3)
    with pytest.raises(ShapeError, match="dimensions"):
        evaluate_conditions(policy, cases, system, system.point_to_point(), plant=ManutecR3())
    # at a fine rate, the sampled evaluation decides as the continuous one
    fine = evaluate_conditions(policy, cases, system, system.point_to_point(), sample_time=4e-3, max_step=4e-3)
    assert list(fine["event"]) == list(today["event"]) and list(fine["success"]) == list(today["success"])
    assert np.allclose(fine["final_distance"], today["final_distance"], rtol=0.05)
    assert list(fine["left_component"]) == list(today["left_component"])


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """Two tiny double-integrator GP runs (the same run, copied under another name) and a 6-start test set."""
    import shutil

    from approximators import ExactGP
    from torchtraj import experiment
    from torchtraj.learning import HermiteSimpson, LearningLoop
    from torchtraj.strategies import HaltonStrategy

    root = tmp_path_factory.mktemp("robustness")
    solver = HermiteSimpson(intervals=8)
    experiment.make_testset(DoubleIntegrator(), root / "testset", n_per_group=1, executor="serial", progress=False,
                            solver=solver)
    LearningLoop(DoubleIntegrator(), ExactGP(max_iter=5, warm_max_iter=3), HaltonStrategy(mu=0.3), root / "gp_a",
                 solver=solver, budget=2, points_per_trajectory=8, progress=False, logger=None).run()
    shutil.copytree(root / "gp_a", root / "gp_b")
    return [root / "gp_a", root / "gp_b"], root / "testset"


def test_robustness_subcommand_runs_the_tiny_config(tiny_runs, tmp_path, capsys):
    import json
    from pathlib import Path

    import pandas as pd

    from torchtraj.cli import main
    from torchtraj.evaluation.robustness import margin

    runs, testset = tiny_runs
    config = Path(__file__).resolve().parents[1] / "configs" / "robustness" / "double_integrator_tiny.yaml"
    out = tmp_path / "sweep"
    main(["robustness", "--config", str(config), "--policies", json.dumps([str(r) for r in runs]),
          "--testset", str(testset), "--out_dir", str(out), "--limit", "3"])
    assert "margin" in capsys.readouterr().out
    table = pd.read_csv(out / "robustness.csv")
    assert list(table["policy"]) == ["gp_a"] * 3 + ["gp_b"] * 3
    assert list(table["magnitude"]) == [0.0, 0.01, 0.1] * 2 and list(table["nominal"]) == [True, False, False] * 2
    assert (table["n"] == 3).all()
    # the copy is the same policy on the same starts with the same noise: the same rows
    a, b = table[table["policy"] == "gp_a"].reset_index(drop=True), table[table["policy"] == "gp_b"]
    assert np.allclose(a["reached_rate"], b["reached_rate"].to_numpy())
    per = pd.read_csv(out / "per_trajectory.csv")
    assert len(per) == 18 and set(per["magnitude"]) == {0.0, 0.01, 0.1}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["perturbation"] == "noise" and summary["metric"] == "reached_rate"
    for label in ("gp_a", "gp_b"):
        part = table[table["policy"] == label]
        assert summary["margins"][label] == margin(part["magnitude"], part["reached_rate"], 0.0, 0.95)
    settings = summary["settings"]
    assert settings["sample_time"] == 0.05 and settings["noise_seed"] == 0 and settings["n_cases"] == 3
    assert settings["policies"] == {"gp_a": str(runs[0]), "gp_b": str(runs[1])}
    assert settings["models"]["gp_a"]["class_path"] == "torchtraj.systems.DoubleIntegrator"
    assert (out / "robustness.png").is_file() and (out / "robustness.pdf").is_file()


def test_plant_sweep_is_continuous_and_its_nominal_point_is_the_evaluation(tiny_runs, tmp_path, drawn_figures):  # noqa: F811
    import json

    import pandas as pd

    from torchtraj.evaluation import evaluate_cases, load_testset, resolve_policy
    from torchtraj.evaluation.robustness import robustness

    runs, testset = tiny_runs
    plant = {"class_path": "torchtraj.systems.perturbed.Friction", "init_args": {"system": "double_integrator"}}
    summary = robustness({"gp": str(runs[0])}, testset, "plant", [0.5, 2.0], tmp_path / "p", parameter="viscous",
                         plant=plant, handover=False, limit=2, rtol=1e-5, atol=1e-6)
    assert summary["nominal"] == 0.0 and summary["settings"]["magnitudes"] == [0.0, 0.5, 2.0]
    per = pd.read_csv(tmp_path / "p" / "per_trajectory.csv")
    today, _ = evaluate_cases(resolve_policy(str(runs[0])), load_testset(testset)[:2], DoubleIntegrator(),
                              rtol=1e-5, atol=1e-6, progress=False)
    nominal = per[per["magnitude"] == 0.0].reset_index(drop=True)
    assert np.array_equal(nominal["final_distance"].to_numpy(), today["final_distance"].to_numpy())
    assert not np.array_equal(per[per["magnitude"] == 2.0]["final_distance"].to_numpy(),
                              today["final_distance"].to_numpy())
    figure = drawn_figures["robustness.png"]
    assert [line.get_gid() for line in figure.axes[0].get_lines()].count("nominal") == 1
    assert json.loads((tmp_path / "p" / "summary.json").read_text())["settings"]["plant"]["init_args"]["system"] \
        == {"class_path": "torchtraj.systems.DoubleIntegrator", "init_args": {"u_max": 1.0, "x_max": [5.0, 3.0]}}
    with pytest.raises(ConfigError, match="parameter"):
        robustness([str(runs[0])], testset, "plant", [1.0], tmp_path / "q")
    with pytest.raises(ConfigError, match="sample_time"):
        robustness([str(runs[0])], testset, "delay", [1, 2], tmp_path / "q")
    with pytest.raises(ConfigError, match="whole number"):
        robustness([str(runs[0])], testset, "delay", [0.5], tmp_path / "q", sample_time=0.1)
    assert not (tmp_path / "q").exists()


@pytest.mark.parametrize(("perturbation", "magnitudes"), [("disturbance", [0.3]), ("delay", [2]),
                                                         ("sample_time", [0.1])])
def test_batched_sweeps_keep_their_nominal_point(tiny_runs, tmp_path, drawn_figures, perturbation, magnitudes):  # noqa: F811
    import pandas as pd

    from torchtraj.evaluation import load_testset, resolve_policy
    from torchtraj.evaluation.robustness import evaluate_sampled_cases, robustness

    runs, testset = tiny_runs
    summary = robustness([str(runs[0])], testset, perturbation, magnitudes, tmp_path / "s", sample_time=0.05,
                         max_step=0.05, handover=True, handover_horizon=3.0, disturbance={"constant": 0.0},
                         limit=2)
    nominal = 0.05 if perturbation == "sample_time" else 0.0
    assert summary["nominal"] == nominal and summary["settings"]["magnitudes"] == sorted([nominal, *magnitudes])
    per = pd.read_csv(tmp_path / "s" / "per_trajectory.csv")
    system = DoubleIntegrator()
    alone = evaluate_sampled_cases(resolve_policy(str(runs[0]), handover=True), load_testset(testset)[:2], system,
                                   system.point_to_point(), sample_time=0.05, max_step=0.05, handover=True,
                                   handover_horizon=3.0)
    at_nominal = per[per["magnitude"] == nominal].reset_index(drop=True)
    assert np.array_equal(at_nominal["final_distance"].to_numpy(), alone["final_distance"].to_numpy())
    assert list(at_nominal["event"]) == list(alone["event"])
    perturbed = per[per["magnitude"] != nominal]["final_distance"].to_numpy()
    assert not np.array_equal(perturbed, alone["final_distance"].to_numpy())


# ---------------------------------------------------------------------------------------------- evaluate's plant
def test_evaluate_on_a_plant_keeps_the_model_and_without_one_is_todays_evaluation(tiny_runs, tmp_path, monkeypatch,
                                                                                 drawn_figures):  # noqa: F811
    import json

    import pandas as pd

    from torchtraj.cli import main
    from torchtraj.evaluation import evaluate

    runs, testset = tiny_runs
    kw = {"handover": True, "handover_horizon": 3.0, "limit": 3, "n_grid": 51, "n_plot": 0, "rtol": 1e-6,
          "atol": 1e-7, "progress": False}

    def table(name):
        return (tmp_path / name / "per_trajectory.csv").read_text()

    today = evaluate(str(runs[0]), testset, tmp_path / "today", **kw)
    assert today["settings"]["plant"] is None
    model = DoubleIntegrator()
    for name, plant in (("instance", DoubleIntegrator()), ("spec", system_spec(model)), ("alias", "double_integrator"),
                        ("frictionless", Friction(model))):  # the plant equal to the model: the same bits
        summary = evaluate(str(runs[0]), testset, tmp_path / name, plant=plant, **kw)
        assert table(name) == table("today"), name
        assert summary["settings"]["plant"] == json.loads(json.dumps(system_spec(as_system(plant)))), name
        assert summary["settings"]["system"] == today["settings"]["system"]
        assert summary["settings"]["handover_settings"] == today["settings"]["handover_settings"]
    # another plant: the same policy and hand-over (designed on the model) fly differently
    for name, plant in (("friction", {"class_path": "torchtraj.systems.perturbed.Friction",
                                      "init_args": {"system": "double_integrator", "viscous": 1.0}}),
                        ("weak", InputGain(model, gain=0.5))):
        summary = evaluate(str(runs[0]), testset, tmp_path / name, plant=plant, **kw)
        assert table(name) != table("today"), name
        assert summary["settings"]["system"] == today["settings"]["system"]
        assert summary["settings"]["handover_settings"] == today["settings"]["handover_settings"]
    assert not np.array_equal(pd.read_csv(tmp_path / "friction" / "per_trajectory.csv")["final_distance"],
                              pd.read_csv(tmp_path / "today" / "per_trajectory.csv")["final_distance"])
    # from the command line: the same plant by class_path/init_args gives the same table
    main(["evaluate", "--policy", str(runs[0]), "--testset", str(testset), "--out_dir", str(tmp_path / "cli"),
          "--handover", "true", "--handover_horizon", "3.0", "--limit", "3", "--n_grid", "51", "--n_plot", "0",
          "--rtol", "1e-6", "--atol", "1e-7", "--progress", "false", "--plant",
          json.dumps({"class_path": "torchtraj.systems.perturbed.Friction",
                      "init_args": {"system": "double_integrator", "viscous": 1.0}})])
    assert table("cli") == table("friction")
    assert json.loads((tmp_path / "cli" / "summary.json").read_text())["settings"]["plant"]["init_args"]["viscous"] \
        == [1.0]
    # other dimensions: refused naming both, before any simulation and before the output folder
    import torchtraj.evaluation.run as run

    monkeypatch.setattr(run, "evaluate_cases", lambda *a, **k: pytest.fail("simulated"))
    with pytest.raises(ShapeError, match=r"plant ManutecR3 has 6 states and 3 controls.*model DoubleIntegrator"):
        evaluate(str(runs[0]), testset, tmp_path / "wrong", plant="manutec_r3", **kw)
    with pytest.raises(ShapeError, match="has 1 states and 1 controls"):  # the same controls, fewer states
        evaluate(str(runs[0]), testset, tmp_path / "wrong", plant=Integrator(), **kw)
    assert not (tmp_path / "wrong").exists()


def test_a_sweep_takes_hand_over_settings_and_a_budget_for_every_policy(tiny_runs, tmp_path):
    # the hand-over design as a lever (settings over each run's) and the policy after 1 of 2 trajectories
    import json

    import pandas as pd

    from torchtraj.evaluation.robustness import robustness

    runs, testset = tiny_runs
    common = {"policies": {"a": str(runs[0])}, "testset": testset, "perturbation": "noise", "magnitudes": [0.0],
              "sample_time": 0.05, "handover_horizon": 5.0, "limit": 3}
    robustness(**common, out_dir=tmp_path / "run")
    robustness(**common, out_dir=tmp_path / "changed", budget=1, handover_settings={"c_in": 0.05, "Q_i": 50.0})
    run, changed = (json.loads((tmp_path / k / "summary.json").read_text())["settings"] for k in ("run", "changed"))
    assert run["budget"] is None and changed["budget"] == 1
    assert changed["handover_settings"]["a"]["c_in"] == 0.05 and changed["handover_settings"]["a"]["Q_i"] == 50.0
    assert run["handover_settings"]["a"]["c_in"] != 0.05
    # another policy and another hand-over fly differently
    per = {k: pd.read_csv(tmp_path / k / "per_trajectory.csv") for k in ("run", "changed")}
    assert not np.allclose(per["run"]["final_distance"], per["changed"]["final_distance"])
