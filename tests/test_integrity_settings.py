"""Bad settings are refused before the run directory is touched; a refused run changes nothing
on disk; a run without a single successful trajectory fails (issue 14, item 4)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import torchtraj
from approximators import ExactGP
from torchtraj.cli import main
from torchtraj.errors import ConfigError, NoSuccessError, OutOfBoundsError, ShapeError
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.ocp.testsets import generate_testset
from torchtraj.problem import PointToPointProblem
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator, ManutecR3

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
FAST = ["--run.progress", "false", "--run.logger", "none", "--solver.init_args.intervals", "10",
        "--strategies", '[{"class_path": "torchtraj.strategies.HaltonStrategy"}]']


def fit(run_dir, *extra, config="double_integrator_gp.yaml"):
    main(["fit", "--config", str(CONFIGS / config), "--run.run_dir", str(run_dir), *FAST, "--budget", "1",
          *extra])


def snapshot(root: Path) -> dict:
    """Every path under ``root`` with the bytes of its files (None for folders)."""
    if not root.exists():
        return {}
    return {p.relative_to(root).as_posix(): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    run = tmp_path_factory.mktemp("cli") / "run"
    fit(run)
    return run


@pytest.mark.parametrize("extra, error, match", [
    (["--budget", "-1"], ConfigError, "budget"),
    (["--max_failures", "-3"], ConfigError, "max_failures"),
    (["--points_per_trajectory", "30"], ConfigError, "other settings"),
    (["--system", "torchtraj.systems.Pendulum"], ConfigError, "other settings"),
    (["--problem", '{"x_start": [7.0, 0.0]}'], OutOfBoundsError, "outside the state box"),
])
def test_a_refused_fit_changes_nothing_on_disk(finished, extra, error, match):
    before = snapshot(finished)
    with pytest.raises(error, match=match):
        fit(finished, *extra)
    assert snapshot(finished) == before
    assert isinstance(torchtraj.load_policy(finished).system, DoubleIntegrator)


@pytest.mark.parametrize("problem, error, match", [
    ('{"x_start": [7.0, 0.0]}', OutOfBoundsError, r"x_start \[7.0, 0.0\] lies outside the state box"),
    ('{"x_start": [NaN, 0.0]}', ConfigError, "x_start must be finite"),
    ('{"x_goal": [9.0, 0.0]}', OutOfBoundsError, "x_goal"),
])
def test_bad_starts_are_refused_before_the_run_directory_exists(tmp_path, problem, error, match):
    with pytest.raises(error, match=match):
        fit(tmp_path / "new", "--problem", problem)
    assert not (tmp_path / "new").exists()


def test_a_box_of_the_wrong_size_is_reported_as_the_boxs_error(tmp_path):
    base = ManutecR3().point_to_point()
    box3 = {"state_box": {"lower": [-1.0] * 3, "upper": [1.0] * 3}}
    with pytest.raises(ShapeError, match=r"problem\.state_box has 3 dimension\(s\) but the system's has 6"):
        PointToPointProblem.from_dict(box3, base=base)
    problem = PointToPointProblem.from_dict({"x_start": [0.5, 0.0, 0.0], "x_goal": [0.0] * 3, **box3,
                                             "control_box": {"lower": [-1.0], "upper": [1.0]}})
    with pytest.raises(ShapeError, match=r"state_box has 3 dimension\(s\) but double_integrator has n_x=2"):
        LearningLoop(DoubleIntegrator(), ExactGP(), [HaltonStrategy()], tmp_path / "run", problem=problem)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("kwargs, match", [({"n_per_group": -2}, "n_per_group"), ({"seed": -1}, "seed"),
                                           ({"intervals": 0}, "intervals")])
def test_bad_testset_settings_are_refused_before_the_output_exists(tmp_path, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        generate_testset(out=tmp_path / "set", system="double_integrator", executor="serial", progress=False,
                         **kwargs)
    assert not (tmp_path / "set").exists()


def test_a_run_without_a_successful_trajectory_raises_after_saving_it(tmp_path):
    # (4.9, 3.0) cannot stop inside |p| <= 5 with |a| <= 1: the OCP is infeasible
    problem = DoubleIntegrator().point_to_point().replace(x_start=[4.9, 3.0])
    loop = LearningLoop(DoubleIntegrator(), ExactGP(max_iter=20), [HaltonStrategy()], tmp_path / "run",
                        problem=problem, solver=HermiteSimpson(intervals=10), budget=1, max_failures=0,
                        progress=False, logger="none")
    with pytest.raises(NoSuccessError, match="no successful trajectory in 1 attempt") as info:
        loop.run()
    assert info.value.result.successes == 0 and info.value.result.attempts == 1
    store = TrajectoryStore(tmp_path / "run" / "trajectories")
    assert store.keys() == ["attempt_0000"] and not store.read("attempt_0000").success
    assert (tmp_path / "run" / "checkpoint.pt").is_file() and (tmp_path / "run" / "log.csv").is_file()


def test_the_cli_exits_non_zero_without_a_successful_trajectory(tmp_path):
    cmd = [sys.executable, "-m", "torchtraj.cli", "fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"),
           "--run.run_dir", str(tmp_path / "run"), *FAST, "--budget", "1", "--max_failures", "0",
           "--problem", '{"x_start": [4.9, 3.0]}']
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode != 0 and "NoSuccessError" in proc.stderr
    assert (tmp_path / "run" / "trajectories" / "attempt_0000.npz").is_file()
