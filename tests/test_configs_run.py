"""Every shipped config runs end to end at a tiny size: the budget and the test-set size are
overridden, nothing else.  The double-integrator and pendulum configs and one Manutec r3 chain
(quickstart: test set, fit, evaluation) run by default; the other Manutec r3 configs are ``slow``.

``COVERED`` maps every file under configs/ to the test that runs it, and a test checks that
no shipped config is left out.
"""

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

from approximators import Approximator
from torchtraj.cli import main
from torchtraj.ocp.store import TrajectoryStore

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
QUIET = ["--run.progress", "false", "--run.logger", "none"]
MANUTEC_FITS = ["manutec_r3.yaml", "manutec_r3_gp.yaml", "manutec_r3_mc_dropout.yaml", "manutec_r3_ensemble.yaml",
                "manutec_r3_gp_incremental.yaml", "manutec_r3_0_1_0.yaml", "manutec_r3_fast_0_1_0.yaml"]
#: the five-seed studies of the held-out protocol, each run cut to a tiny size on tiny test sets
SEEDED_STUDIES = ["heldout.yaml", "levers30.yaml", "ablations30.yaml", "levers30r.yaml"]
SCENARIOS = sorted(p.relative_to(CONFIGS / "scenarios").as_posix() for p in (CONFIGS / "scenarios").rglob("*.yaml"))

COVERED = {
    "double_integrator_gp.yaml": "test_cli_subcommands.py::test_fit_and_evaluate_subcommands",
    "double_integrator_mc_dropout.yaml": "test_cli_subcommands.py::test_study_with_two_seeds_...",
    "testsets/double_integrator_tiny.yaml": "test_cli_subcommands.py::testset",
    "study/tiny.yaml": "test_study.py::test_tiny_grid_runs_side_by_side_resumes_and_reports",
    "study/tiny_report.yaml": "test_study.py::test_tiny_grid_runs_side_by_side_resumes_and_reports",
    "pendulum_gp.yaml": "test_fit_runs_pendulum",
    "manutec_r3_fast.yaml": "test_quickstart_chain",
    "testsets/quickstart.yaml": "test_quickstart_chain",
    "evaluate/quickstart.yaml": "test_quickstart_chain",
    "evaluate/quickstart_handover.yaml": "test_quickstart_chain",
    "robustness/double_integrator_tiny.yaml": "test_robustness.py::test_robustness_subcommand_runs_the_tiny_config",
    **{name: f"test_manutec_fit_runs[{name}] (slow)" for name in MANUTEC_FITS},
    **{f"scenarios/{name}": f"test_scenario_runs[{name}] (slow)" for name in SCENARIOS},
    "testsets/distance_groups.yaml": "test_manutec_testsets_run (slow)",
    "testsets/previous_work.yaml": "test_manutec_testsets_run (slow)",
    "testsets/distance_groups_report.yaml": "test_manutec_testsets_run (slow)",
    "testsets/previous_work_report.yaml": "test_manutec_testsets_run (slow)",
    "study/paper.yaml": "test_paper_study_and_report_run (slow)",
    "study/paper_report.yaml": "test_paper_study_and_report_run (slow)",
    "study/learning_curves.yaml": "test_learning_curve_study_and_report_run (slow)",
    "study/learning_curves_report.yaml": "test_learning_curve_study_and_report_run (slow)",
    **{f"study/{name}": f"test_seeded_study_runs[{name}] (slow)" for name in SEEDED_STUDIES},
    "handover/manutec_r3_paper.yaml": "test_manutec_fit_runs (slow; every Manutec fit config names it)",
    "handover/manutec_r3_fast_integral.yaml": "test_lqr.py::test_the_fast_integral_handover_reaches_...",
}


def test_every_shipped_config_is_run_by_a_test():
    shipped = {p.relative_to(CONFIGS).as_posix() for p in CONFIGS.rglob("*.yaml")}
    assert shipped == set(COVERED), (sorted(shipped - set(COVERED)), sorted(set(COVERED) - shipped))


def fit(run_dir, *configs, budget=2):
    args = ["fit"]
    for config in configs:
        args += ["--config", str(config)]
    main([*args, "--run.run_dir", str(run_dir), "--budget", str(budget), *QUIET])
    return pd.read_csv(Path(run_dir) / "log.csv")


def check_run(run_dir, log, budget=2):
    assert int(log["success"].sum()) == budget and log["strategy"].iloc[0] == "initial"
    approx = Approximator.load(Path(run_dir) / "approximator.pt")
    assert approx.is_fitted and approx.n_train == int(log["n_train"].iloc[-1]) > 0
    resolved = yaml.safe_load((Path(run_dir) / "config.yaml").read_text())
    assert resolved["budget"] == budget
    return resolved


def test_fit_runs_pendulum(tmp_path):
    log = fit(tmp_path / "run", CONFIGS / "pendulum_gp.yaml")
    resolved = check_run(tmp_path / "run", log)
    assert resolved["system"]["class_path"] == "torchtraj.systems.Pendulum"


def test_quickstart_chain(tmp_path):
    """The README's quick start (the fast configuration into runs/quickstart) on the Manutec r3 at
    budget 2 and one test trajectory per group."""
    testset = tmp_path / "testset"
    main(["testset", "--config", str(CONFIGS / "testsets" / "quickstart.yaml"), "--out", str(testset),
          "--n_per_group", "1", "--progress", "false"])
    store = TrajectoryStore(testset)
    assert len(store.keys()) == 6
    run = tmp_path / "run"
    log = fit(run, CONFIGS / "manutec_r3_fast.yaml")
    resolved = check_run(run, log)
    assert resolved["system"]["class_path"] == "torchtraj.systems.ManutecR3"
    # the fast settings: incremental GP, the paper's four strategies (seeded Halton)
    assert resolved["model"]["class_path"] == "approximators.ExactGP"
    assert resolved["model"]["init_args"]["refit_every"] == 5
    assert [s["class_path"].rsplit(".", 1)[1] for s in resolved["strategies"]] == [
        "AdjointStrategy", "SensitivityStrategy", "SimulationStrategy", "HaltonStrategy"]
    assert resolved["strategies"][3]["init_args"]["scramble"] is True
    assert Approximator.load(run / "approximator.pt").refit_every == 5
    out = tmp_path / "evaluation"
    main(["evaluate", "--config", str(CONFIGS / "evaluate" / "quickstart.yaml"), "--policy", str(run),
          "--testset", str(testset), "--out_dir", str(out), "--limit", "2", "--n_plot", "1", "--progress", "false"])
    table = pd.read_csv(out / "per_trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert len(table) == 2 and summary["settings"]["handover"] is False and summary["settings"]["n_cases"] == 2
    assert set(table["event"]) <= {"horizon", "reached_goal", "left_box", "step_size_underflow", "max_steps"}
    # the closest approach is never farther than the start (a policy of budget 2 may not get closer)
    from torchtraj.systems import ManutecR3

    goal = ManutecR3().point_to_point().x_goal
    for row in table.itertuples():
        start = store.read(row.key).x_start
        assert 0 <= row.end_time <= row.event_time
        assert 0 < row.final_distance <= float(((start - goal) ** 2).sum() ** 0.5) + 1e-12
    assert (out / "tip_path_cartesian.png").is_file()
    # the same policy with the run's LQR-PI hand-over near the goal (configs/evaluate/quickstart_handover.yaml)
    out = tmp_path / "evaluation_handover"
    main(["evaluate", "--config", str(CONFIGS / "evaluate" / "quickstart_handover.yaml"), "--policy", str(run),
          "--testset", str(testset), "--out_dir", str(out), "--limit", "2", "--n_plot", "0", "--progress", "false"])
    table = pd.read_csv(out / "per_trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert len(table) == 2 and summary["settings"]["handover"] is True and summary["settings"]["n_cases"] == 2


def test_recommended_config_is_the_fast_one_with_100_trajectories():
    """RESULTS.md's recommendation: manutec_r3.yaml is manutec_r3_fast.yaml (run by the quick-start
    chain above) with budget 100 and its own run directory, nothing else (its run is slow)."""
    recommended = yaml.safe_load((CONFIGS / "manutec_r3.yaml").read_text())
    fast = yaml.safe_load((CONFIGS / "manutec_r3_fast.yaml").read_text())
    assert recommended.pop("budget") == 100 and fast.pop("budget") == 30
    assert recommended.pop("run") == {"run_dir": "runs/manutec_r3"}
    assert fast.pop("run") == {"run_dir": "runs/manutec_r3_fast"}
    assert recommended == fast


def test_0_1_0_recommended_config_is_its_fast_one_with_100_trajectories():
    """torchtraj 0.1.0's configurations, kept for the lever study: the same relation as above."""
    recommended = yaml.safe_load((CONFIGS / "manutec_r3_0_1_0.yaml").read_text())
    fast = yaml.safe_load((CONFIGS / "manutec_r3_fast_0_1_0.yaml").read_text())
    assert recommended.pop("budget") == 100 and fast.pop("budget") == 30
    assert recommended.pop("run") == {"run_dir": "runs/manutec_r3_0_1_0"}
    assert fast.pop("run") == {"run_dir": "runs/manutec_r3_fast_0_1_0"}
    assert recommended == fast


@pytest.mark.slow
@pytest.mark.parametrize("name", MANUTEC_FITS)
def test_manutec_fit_runs(tmp_path, name):
    check_run(tmp_path / "run", fit(tmp_path / "run", CONFIGS / name))


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_runs(tmp_path, name):
    overlay = yaml.safe_load((CONFIGS / "scenarios" / name).read_text())
    log = fit(tmp_path / "run", CONFIGS / "manutec_r3_gp.yaml", CONFIGS / "scenarios" / name)
    resolved = check_run(tmp_path / "run", log)
    assert [s["class_path"] for s in resolved["strategies"]] == [s["class_path"] for s in overlay["strategies"]]
    # the second start came from the scenario's first strategy that had a candidate
    names = {s["class_path"].rsplit(".", 1)[1] for s in overlay["strategies"]}
    assert log["strategy"].iloc[1] in {n.replace("Strategy", "").lower() for n in names} | {"goal_ball"}


def tiny_testsets(tmp_path, report: bool = False) -> dict[str, Path]:
    """The Manutec r3 test-set configs at tiny size (1 start per distance group, 2 previous-work
    starts): the two selection sets and, with ``report``, the two report sets; name -> directory."""
    names = ["distance_groups", "previous_work"]
    names += [f"{name}_report" for name in names] if report else []
    sets = {}
    for name in names:
        sets[name] = tmp_path / name
        size = ["--n_per_group", "1"] if name.startswith("distance_groups") else ["--n_total", "2"]
        main(["testset", "--config", str(CONFIGS / "testsets" / f"{name}.yaml"), "--out", str(sets[name]), *size,
              "--progress", "false"])
    return sets


def on_tiny_testsets(evaluations: dict, sets: dict[str, Path]) -> dict:
    """A study's evaluations pointed at the tiny test sets of the same names."""
    return {name: {**spec, "testset": str(sets[Path(spec["testset"]).name])} for name, spec in evaluations.items()}


def _starts(path) -> set[tuple]:
    store = TrajectoryStore(path)
    return {tuple(float(v) for v in store.read(key).x_start) for key in store.keys()}


@pytest.mark.slow
def test_manutec_testsets_run(tmp_path):
    sets = tiny_testsets(tmp_path, report=True)
    for name, size in (("distance_groups", 6), ("previous_work", 2), ("distance_groups_report", 6),
                       ("previous_work_report", 2)):
        assert len(TrajectoryStore(sets[name]).keys()) == size, name
    # the report sets are drawn with seeds of their own: no start in common with the selection sets
    for name in ("distance_groups", "previous_work"):
        assert not _starts(sets[name]) & _starts(sets[f"{name}_report"]), name


@pytest.mark.slow
def test_paper_study_and_report_run(tmp_path):
    """configs/study/paper.yaml at budget 2 on tiny test sets (one seed in the approximator block),
    then configs/study/paper_report.yaml on it."""
    sets = tiny_testsets(tmp_path)
    paper = yaml.safe_load((CONFIGS / "study" / "paper.yaml").read_text())
    evaluations = on_tiny_testsets(paper["evaluations"], sets)
    grid = [dict(block, seeds=[0]) for block in paper["grid"]]
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(yaml.safe_dump({
        "out": str(tmp_path / "paper"), "evaluations": evaluations, "grid": grid, "fit_overrides": ["--budget", "2"],
        "base_configs": {k: str(ROOT / v) for k, v in paper["base_configs"].items()},
        "scenarios": {k: str(ROOT / v) for k, v in paper["scenarios"].items()}}))
    main(["study", "--config", str(CONFIGS / "study" / "paper.yaml"), "--config", str(overlay)])
    records = json.loads((tmp_path / "paper" / "cells.json").read_text())
    assert len(records) == 12 and all("error" not in r for r in records)
    main(["report", "--config", str(CONFIGS / "study" / "paper_report.yaml"), "--study", str(tmp_path / "paper")])
    text = (tmp_path / "paper" / "report.md").read_text()
    for name in ("fig2_scenarios", "fig2_scenarios_adjoint_components", "fig3_previous_gp_lqr", "fig2_approximators"):
        assert f"## {name}" in text and (tmp_path / "paper" / f"{name}.png").is_file()


@pytest.mark.slow
def test_learning_curve_study_and_report_run(tmp_path):
    """configs/study/learning_curves.yaml cut to two GP cells (a paper strategy mix and a random
    baseline) at budgets [1, 2] on tiny test sets, then its report: both curve figures."""
    sets = tiny_testsets(tmp_path)
    study = yaml.safe_load((CONFIGS / "study" / "learning_curves.yaml").read_text())
    evaluations = on_tiny_testsets(study["evaluations"], sets)
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(yaml.safe_dump({
        "out": str(tmp_path / "curves"), "evaluations": evaluations, "budgets": [1, 2],
        "grid": [{"scenarios": ["full_dagger", "uniform_ball"], "approximators": ["gp"], "seeds": [0]}],
        "base_configs": {k: str(ROOT / v) for k, v in study["base_configs"].items()},
        "scenarios": {k: str(ROOT / v) for k, v in study["scenarios"].items()}}))
    main(["study", "--config", str(CONFIGS / "study" / "learning_curves.yaml"), "--config", str(overlay)])
    records = json.loads((tmp_path / "curves" / "cells.json").read_text())
    assert len(records) == 2 and all("error" not in r for r in records)
    for record in records:
        for budget in (1, 2):
            assert (tmp_path / "curves" / record["name"] / "distance_groups" / f"budget_{budget:03d}"
                    / "summary.json").is_file()
    main(["report", "--config", str(CONFIGS / "study" / "learning_curves_report.yaml"),
          "--study", str(tmp_path / "curves")])
    text = (tmp_path / "curves" / "report.md").read_text()
    for name in ("learning_curves_success", "learning_curves_reached"):
        assert f"## {name}" in text and (tmp_path / "curves" / f"{name}.pdf").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("name", SEEDED_STUDIES)
def test_seeded_study_runs(tmp_path, name):
    """configs/study/NAME cut to the first scenario and approximator of every block with seed 0, at
    budget 2 (budgets [1, 2] in a learning-curve study), on tiny test sets (the report sets included)."""
    sets = tiny_testsets(tmp_path, report=True)
    study = yaml.safe_load((CONFIGS / "study" / name).read_text())
    grid = [dict(block, scenarios=block["scenarios"][:1], approximators=block["approximators"][:1], seeds=[0])
            for block in study["grid"]]
    size = {"budgets": [1, 2]} if study.get("budgets") else {"fit_overrides": ["--budget", "2"]}
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(yaml.safe_dump({
        "out": str(tmp_path / "study"), "evaluations": on_tiny_testsets(study["evaluations"], sets), "grid": grid,
        **size,
        "base_configs": {k: str(ROOT / v) for k, v in study["base_configs"].items()},
        "scenarios": {k: str(ROOT / v) for k, v in study["scenarios"].items()}}))
    main(["study", "--config", str(CONFIGS / "study" / name), "--config", str(overlay)])
    records = json.loads((tmp_path / "study" / "cells.json").read_text())
    assert len(records) == len(grid) and all("error" not in r for r in records)
    from torchtraj.study.sweep import evaluation_dir

    for record in records:
        for evaluation in study["evaluations"]:
            for budget in size.get("budgets", [None]):
                out = evaluation_dir(tmp_path / "study" / record["name"], evaluation, budget)
                assert (out / "summary.json").is_file(), (record["name"], evaluation, budget)
