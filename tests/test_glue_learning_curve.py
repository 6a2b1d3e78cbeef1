"""``learning_curve`` on a tiny run: each budget is ``evaluate`` of the run's approximator after that
many trajectories, the table is read from those evaluations, and what is there already is reused."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest
import torch

from approximators import ExactGP
from tests.figures import drawn_figures  # noqa: F401 (fixture)
from torchtraj import experiment
from torchtraj.errors import ConfigError
from torchtraj.evaluation import evaluate, learning_curve
from torchtraj.evaluation.layout import budget_dir_name
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator

FAST = {"limit": 2, "n_grid": 11, "nmse_points": 5, "rtol": 1e-5, "atol": 1e-6, "n_plot": 0}


@pytest.fixture(scope="module")
def run_and_testset(tmp_path_factory):
    root = tmp_path_factory.mktemp("curve")
    solver = HermiteSimpson(intervals=8)
    experiment.make_testset(DoubleIntegrator(), root / "testset", n_per_group=1, executor="serial", progress=False,
                            solver=solver)
    LearningLoop(DoubleIntegrator(), ExactGP(max_iter=5, warm_max_iter=3), HaltonStrategy(mu=0.3), root / "tiny",
                 solver=solver, budget=2, points_per_trajectory=8, progress=False, logger=None).run()
    return root / "tiny", root / "testset"


def test_each_budget_is_the_evaluation_of_the_approximator_after_it(tmp_path, run_and_testset, drawn_figures):  # noqa: F811
    run, testset = run_and_testset
    wide = {**FAST, "reach_tol": 0.5}  # a wide goal ball, so that some rows reach it
    table, path = learning_curve(run, testset, [2, 1, 2], tmp_path / "c", metric="reached", **wide)
    assert path == tmp_path / "c" / "learning_curve.png"
    assert list(table.columns) == ["scenario", "approximator", "seed", "budget", "n", "success", "reached",
                                   "median_final_distance"]
    assert list(table["budget"]) == [1, 2] and set(table["scenario"]) == {"tiny"}
    assert set(table["approximator"]) == {"ExactGP"} and set(table["seed"]) == {0}
    for k, row in table.set_index("budget").iterrows():
        evaluate(str(run), testset, tmp_path / f"direct_{k}", budget=k, progress=False, **wide)
        direct = pd.read_csv(tmp_path / f"direct_{k}" / "per_trajectory.csv")
        assert row["n"] == len(direct) == 2
        assert row["success"] == 100.0 * direct["success"].mean()
        assert row["reached"] == 100.0 * direct["reached"].mean()
        assert row["median_final_distance"] == direct["final_distance"].median()
        written = json.loads((tmp_path / "c" / budget_dir_name(k) / "summary.json").read_text())["settings"]
        assert (written["budget"], written["label"], written["n_grid"], written["handover"]) == \
            (k, f"tiny, {k} trajectories", 11, False)
    assert table["reached"].max() > 0
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "c" / "learning_curve.csv"), table)
    figure = drawn_figures["learning_curve.png"]
    assert figure.axes[0].get_ylabel() == "reached 1e-3 [% of test starts]"  # the metric asked for
    assert figure.get_suptitle() == "tiny: closed-loop reached on 2 test starts"
    assert [list(line.get_xdata()) for line in figure.axes[0].get_lines()] == [[1, 2]]


def test_evaluations_are_reused_for_the_same_test_set_only(tmp_path, run_and_testset, drawn_figures):  # noqa: F811
    run, testset = run_and_testset
    out = tmp_path / "c"
    first, _ = learning_curve(run, testset, [1], out, label="mine", handover=True, **FAST)
    summary = out / "budget_001" / "summary.json"
    settings = json.loads(summary.read_text())["settings"]
    assert settings["handover"] is True and settings["label"] == "mine, 1 trajectories"
    assert list(first["scenario"]) == ["mine"]
    stamp = summary.stat().st_mtime_ns
    again, _ = learning_curve(run, testset, [1], out, label="mine", handover=True, **FAST)
    assert summary.stat().st_mtime_ns == stamp and again.equals(first)
    moved = tmp_path / "copy"
    shutil.copytree(testset, moved)  # another test set: evaluated again
    learning_curve(run, moved, [1], out, label="mine", **FAST)
    assert summary.stat().st_mtime_ns != stamp
    assert json.loads(summary.read_text())["settings"]["testset"] == str(moved)


def test_an_unpadded_budget_folder_of_an_earlier_version_is_reused(tmp_path, run_and_testset, drawn_figures):  # noqa: F811
    run, testset = run_and_testset
    out = tmp_path / "c"
    first, _ = learning_curve(run, testset, [1], out, **FAST)
    (out / "budget_001").rename(out / "budget_1")  # the layout `torchtraj curve` wrote before
    stamp = (out / "budget_1" / "summary.json").stat().st_mtime_ns
    again, _ = learning_curve(run, testset, [1, 2], out, **FAST)
    assert again.iloc[:1].equals(first) and (out / "budget_1" / "summary.json").stat().st_mtime_ns == stamp
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["budget_002", "budget_1"]


def test_default_output_folder_and_bad_budgets(run_and_testset, drawn_figures):  # noqa: F811
    run, testset = run_and_testset
    table, path = learning_curve(run, testset, [1], **FAST)
    assert path == run / "learning_curve" / "learning_curve.png" and list(table["budget"]) == [1]
    assert (run / "learning_curve" / "budget_001" / "per_trajectory.csv").is_file()
    with pytest.raises(ConfigError, match="at least one budget"):
        learning_curve(run, testset, [])
    with pytest.raises(ConfigError, match="never reached"):
        learning_curve(run, testset, [3])


def test_a_run_directory_resolves_with_its_own_settings_and_overrides(run_and_testset, tmp_path):
    from torchtraj.evaluation.resolve import resolve
    from torchtraj.policy import TrainedPolicy, load_policy
    from torchtraj.simulation import LearnedPolicy, SwitchedPolicy

    run, _ = run_and_testset
    resolved = resolve(str(run))
    assert resolved.source == str(run) and isinstance(resolved.closed_loop, LearnedPolicy)
    assert isinstance(resolved.system, DoubleIntegrator) and resolved.handover is None
    x = torch.tensor([[0.5, -0.2], [1.0, 0.3]], dtype=torch.float64)
    final = load_policy(run)
    assert isinstance(final, TrainedPolicy)
    assert torch.equal(resolved.closed_loop.approximator.predict_mean(x), final.approximator.predict_mean(x))
    first = resolve(run, budget=1).closed_loop.approximator.predict_mean(x)
    assert torch.equal(first, load_policy(run, budget=1).approximator.predict_mean(x))
    assert not torch.equal(first, final.approximator.predict_mean(x))  # an earlier approximator
    by_attempt = resolve(run, attempt=0).closed_loop.approximator.predict_mean(x)
    assert torch.equal(by_attempt, load_policy(run, 0).approximator.predict_mean(x))
    moved = resolve(run, DoubleIntegrator(u_max=2.0), {"x_goal": [0.2, 0.0]}, handover=True,
                    handover_settings={"c_in": 0.1}, c_out=0.3)
    assert moved.system.u_max == 2.0 and moved.problem.x_goal.tolist() == [0.2, 0.0]
    assert isinstance(moved.closed_loop, SwitchedPolicy) and moved.closed_loop.pi.x_goal.tolist() == [0.2, 0.0]
    assert (moved.closed_loop.c_in, moved.closed_loop.c_out) == (0.1, 0.3) and moved.handover.c_in == 0.1
    with pytest.raises(ConfigError, match="contradicts"):
        resolve(run, "pendulum")
