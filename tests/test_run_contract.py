"""One run directory as the contract between stages: a system of the user's own module goes
through test set (worker processes) -> fit -> evaluate (system read from run.json) -> load_policy,
from the command line and from Python alike; overrides that contradict the run are refused."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import torchtraj
from approximators import ExactGP
from torchtraj import experiment
from torchtraj.cli import TorchTrajCLI
from torchtraj.errors import ConfigError, ShapeError, StoreError
from torchtraj.learning import HermiteSimpson, LearningLoop, RunDirectory
from torchtraj.simulation import SwitchedPolicy, simulate
from torchtraj.strategies import AdjointStrategy, HaltonStrategy

ROOT = Path(__file__).resolve().parents[1]

OWN_SYSTEM = textwrap.dedent('''
    """A system that torchtraj does not know: a damped point mass."""
    from torchtraj.box import Box
    from torchtraj.problem import PointToPointProblem
    from torchtraj.systems import ControlSystem


    class DampedMass(ControlSystem):
        state_names = ("p", "v")
        control_names = ("f",)
        position_indices, velocity_indices = (0,), (1,)

        def __init__(self, damping: float = 0.5, u_max: float = 1.0):
            self.damping, self.u_max = float(damping), float(u_max)
            self.state_box = Box.symmetric([5.0, 3.0])
            self.control_box = Box.symmetric([self.u_max])

        def config(self):
            return {"damping": self.damping, "u_max": self.u_max}

        def rhs(self, x, u, ops):
            return [x[1], u[0] - self.damping * x[1]]

        def point_to_point(self):
            return PointToPointProblem(x_start=[1.0, 0.0], x_goal=[0.0, 0.0], state_box=self.state_box,
                                       control_box=self.control_box, final_time_bounds=(0.1, 10.0),
                                       time_weight=1.0, R=0.1, name="damped_mass")
''')


@pytest.fixture
def own_system(tmp_path, monkeypatch):
    """``own_systems.DampedMass`` in a module outside the package, importable here and in workers."""
    folder = tmp_path / "user_code"
    folder.mkdir()
    (folder / "own_systems.py").write_text(OWN_SYSTEM)
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("PYTHONPATH", f"{folder}:{ROOT}")
    return "own_systems.DampedMass"


def _cli(*args):
    return TorchTrajCLI(args=list(map(str, args)))


def test_own_system_through_testset_fit_evaluate_and_load_policy(tmp_path, own_system):
    testset = tmp_path / "testset"
    # the test set through the command line, solved in two worker processes that import the user's module
    # (for the system the policy learns: a test set of another damping is refused by the evaluation)
    _cli("testset", "--name", "previous_work", "--n_total", 4, "--out", testset, "--system", own_system,
         "--system.init_args.damping", 0.3, "--intervals", 15, "--executor", "process", "--workers", 2,
         "--progress", "false")
    manifest = json.loads((testset / "manifest.json").read_text())
    assert manifest["provenance"]["solver"]["system"] == own_system
    assert len(manifest["entries"]) == 4

    run = tmp_path / "run"
    _cli("fit", "--config", ROOT / "configs" / "double_integrator_gp.yaml", "--system", own_system,
         "--system.init_args.damping", 0.3, "--run.run_dir", run, "--run.progress", "false",
         "--run.logger", "none", "--budget", 2, "--model.init_args.max_iter", 30)
    info = RunDirectory(run).read_info()
    assert info.system == {"class_path": own_system, "init_args": {"damping": 0.3, "u_max": 1.0}}
    assert info.solver["class_path"] == "torchtraj.learning.settings.HermiteSimpson"
    assert info.approximator["class_path"] == "approximators.gp.ExactGP"
    assert [s["class_path"].rsplit(".", 1)[1] for s in info.strategies] == [
        "AdjointStrategy", "SensitivityStrategy", "SimulationStrategy", "HaltonStrategy"]
    assert {"torch", "casadi", "torchtraj"} <= set(info.versions) and info.fingerprint

    # evaluate: no system given, it comes from run.json (with the hand-over designed for it)
    out = tmp_path / "evaluation"
    _cli("evaluate", "--policy", run, "--testset", testset, "--out_dir", out, "--handover", "true",
         "--n_plot", 1, "--progress", "false", "--rtol", 1e-6, "--atol", 1e-7, "--n_grid", 101)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["system"] == info.system
    assert summary["settings"]["n_cases"] == 4
    # scaled to the system: 3 % of the position half-width 5, c_out four times that; the position declared
    used = summary["settings"]["handover_settings"]
    assert used["c_in"] == pytest.approx(0.15) and used["c_out"] == pytest.approx(0.6) and used["joint_indices"] == [0]

    policy = torchtraj.load_policy(run)
    assert type(policy.system).__name__ == "DampedMass" and policy.system.damping == 0.3
    closed = policy.closed_loop(handover=True, c_in=0.2, c_out=1.0, exit_distance="joints", on_exit="switch_back")
    assert isinstance(closed, SwitchedPolicy)
    assert (closed.c_in, closed.c_out, closed.exit_distance, closed.on_exit) == (0.2, 1.0, "joints", "switch_back")
    res = simulate(policy.system, closed, torch.tensor([[0.9, 0.1]], dtype=torch.float64), 10.0)
    assert bool(torch.isfinite(res.x_final).all())

    # an override that contradicts the run is refused, naming both systems
    with pytest.raises(ConfigError, match="contradicts"):
        experiment.evaluate_run(run, testset, tmp_path / "bad", system="pendulum", progress=False)
    with pytest.raises(ConfigError, match="contradicts"):
        torchtraj.load_policy(run, system="double_integrator")
    # other constructor arguments of the same system are an explicit, allowed override
    assert torchtraj.load_policy(run, system={"class_path": own_system, "init_args": {"damping": 0.1}}) \
        .system.damping == 0.1


def test_a_run_started_from_python_loads_and_evaluates_with_its_own_problem(tmp_path, own_system):
    testset = tmp_path / "testset"
    store = experiment.make_testset(own_system, testset, "previous_work", n_total=3,
                                    solver=HermiteSimpson(intervals=15), executor="serial", progress=False)
    assert len(store.keys()) == 3
    system = torchtraj.systems.make_system(own_system, damping=0.2)
    problem = system.point_to_point()
    goal = {"x_goal": [0.5, 0.0]}
    run = tmp_path / "python_run"
    loop = LearningLoop(system, ExactGP(max_iter=30, warm_max_iter=10), [AdjointStrategy(), HaltonStrategy()], run,
                        problem=torchtraj.PointToPointProblem.from_dict(goal, base=problem),
                        solver=HermiteSimpson(intervals=15), budget=2, progress=False, logger="none",
                        handover={"c_in": 0.1, "c_out": 0.5})
    loop.run()
    policy = torchtraj.load_policy(run)
    assert type(policy.system).__name__ == "DampedMass" and policy.system.damping == 0.2
    assert np.allclose(policy.problem.x_goal, [0.5, 0.0])  # the run's problem, not the system's default
    assert (policy.handover.c_in, policy.handover.c_out) == (0.1, 0.5)
    closed = policy.closed_loop(handover=True)
    assert np.allclose(closed.pi.x_goal.numpy(), [0.5, 0.0]) and (closed.c_in, closed.c_out) == (0.1, 0.5)

    # the test set was solved towards the system's default goal: evaluating the run (goal 0.5) on it is
    # refused, naming both (torchtraj.evaluation.match), before anything is written
    with pytest.raises(ConfigError, match="another goal") as info:
        experiment.evaluate_run(run, testset, tmp_path / "eval", handover=True, c_out=0.8, n_plot=0,
                                progress=False, n_grid=101, rtol=1e-6, atol=1e-7)
    assert "goal [0.5, 0]" in str(info.value) and "goal [0, 0]" in str(info.value)
    assert not (tmp_path / "eval").exists()
    # the problem may be overridden explicitly, its dimensions may not
    assert np.allclose(torchtraj.load_policy(run, problem={"x_goal": [0.0, 0.0]}).problem.x_goal, [0.0, 0.0])
    with pytest.raises(ShapeError, match="x_goal"):
        torchtraj.load_policy(run, problem={"x_goal": [0.0, 0.0, 0.0]})


def test_run_json_of_torchtraj_0_1_0_still_loads():
    """The paper study's runs were written before run.json named systems by class path."""
    run = ROOT / "results" / "paper" / "full__gp__seed0" / "run"
    if not (run / "run.json").is_file():
        pytest.skip("results/paper is not part of this checkout")
    info = RunDirectory(run).read_info()
    assert info.format == 1 and info.system["class_path"] == "manutec_r3"
    policy = torchtraj.load_policy(run)
    assert type(policy.system).__name__ == "ManutecR3"
    paper = ROOT / "configs" / "handover" / "manutec_r3_paper.yaml"
    closed = policy.closed_loop(handover=True, **yaml.safe_load(paper.read_text()))
    assert closed.c_in == 0.15 and closed.pi.design.slowest_pole == pytest.approx(-0.3535, abs=5e-3)
    u = policy(torch.as_tensor(policy.problem.x_start[None]))
    assert u.shape == (1, 3) and bool(torch.isfinite(u).all())


def test_a_directory_without_run_json_is_not_a_run(tmp_path):
    with pytest.raises(StoreError, match="no run.json"):
        torchtraj.load_policy(tmp_path)
    (tmp_path / "run.json").write_text("[1, 2]")
    with pytest.raises(StoreError, match="not a run record"):
        torchtraj.load_policy(tmp_path)
