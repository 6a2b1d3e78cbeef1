"""A 2 x 2 grid of tiny scenarios through the process executor, resumed, and its report."""

import csv
import json
from pathlib import Path

import yaml

from torchtraj.cli import TorchTrajCLI
from torchtraj.ocp.testsets import generate_testset
from torchtraj.study import run_study, write_report

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_tiny_grid_runs_side_by_side_resumes_and_reports(tmp_path):
    testset = tmp_path / "testset"
    generate_testset(name="distance_groups", out=testset, n_per_group=1, system="double_integrator",
                     intervals=20, executor="serial", progress=False)
    study_cfg = yaml.safe_load((CONFIGS / "study" / "tiny.yaml").read_text())
    study_cfg.update(out=tmp_path / "study")
    study_cfg["evaluations"]["distance_groups"]["testset"] = str(testset)
    study_cfg["base_configs"] = {k: str(CONFIGS.parent / v) for k, v in study_cfg["base_configs"].items()}
    study_cfg["scenarios"] = {k: str(CONFIGS.parent / v) for k, v in study_cfg["scenarios"].items()}

    records = run_study(**study_cfg)
    names = sorted(r["name"] for r in records)
    assert names == ["full__gp__seed0", "full__mc_dropout__seed0", "noSim__gp__seed0", "noSim__mc_dropout__seed0"]
    assert all("error" not in r for r in records)
    for name in names:
        run_log = (tmp_path / "study" / name / "run" / "log.csv").read_text().splitlines()
        assert len(run_log) == 1 + 2  # header + the budget of 2
        summary = json.loads((tmp_path / "study" / name / "distance_groups" / "summary.json").read_text())
        assert summary["overall"]["n"] == 6
    cfg = yaml.safe_load((tmp_path / "study" / "full__gp__seed0" / "run" / "config.yaml").read_text())
    assert [s["class_path"].rsplit(".", 1)[1] for s in cfg["strategies"]] == [
        "AdjointStrategy", "SensitivityStrategy", "SimulationStrategy", "HaltonStrategy"]
    no_sim = yaml.safe_load((tmp_path / "study" / "noSim__gp__seed0" / "run" / "config.yaml").read_text())
    assert "SimulationStrategy" not in str(no_sim["strategies"])

    # a second run finds everything done: same records, nothing re-solved
    mtime = (tmp_path / "study" / "full__gp__seed0" / "run" / "checkpoint.pt").stat().st_mtime
    again = run_study(**{**study_cfg, "executor": "serial"})
    assert sorted(r["name"] for r in again) == names
    assert (tmp_path / "study" / "full__gp__seed0" / "run" / "checkpoint.pt").stat().st_mtime == mtime

    report_cfg = yaml.safe_load((CONFIGS / "study" / "tiny_report.yaml").read_text())
    report_cfg["study"] = tmp_path / "study"
    report = write_report(**report_cfg)
    text = report.read_text()
    assert "| full | gp | 1 |" in text and "| noSim | mc_dropout | 1 |" in text
    assert (tmp_path / "study" / "fig2_scenarios.png").stat().st_size > 10_000
    assert (tmp_path / "study" / "fig3_approximators.png").stat().st_size > 10_000


def test_study_and_report_configs_parse():
    for name in ("tiny.yaml", "paper.yaml", "learning_curves.yaml"):
        TorchTrajCLI(args=["study", "--config", str(CONFIGS / "study" / name)], instantiate_only=True)
    for name in ("tiny_report.yaml", "paper_report.yaml", "learning_curves_report.yaml"):
        TorchTrajCLI(args=["report", "--config", str(CONFIGS / "study" / name)], instantiate_only=True)


def test_learning_curve_study_evaluates_each_budget_from_the_saved_approximators(tmp_path):
    """Budgets [1, 2] with two seeds of a seed-dependent strategy: one run per cell up to 2
    trajectories, an evaluation per budget from the per-attempt approximator, a curves figure."""
    from torchtraj.evaluation import evaluate
    from torchtraj.policy import attempt_for_budget
    from torchtraj.study.curves import curve_table

    testset = tmp_path / "testset"
    generate_testset(name="distance_groups", out=testset, n_per_group=1, system="double_integrator",
                     intervals=20, executor="serial", progress=False)
    overlay = tmp_path / "uniform.yaml"
    overlay.write_text("strategies:\n  - class_path: torchtraj.strategies.UniformBallStrategy\n"
                       "    init_args: {radius: 0.5}\n")
    records = run_study(out=tmp_path / "study", base_configs={"gp": str(CONFIGS / "double_integrator_gp.yaml")},
                        scenarios={"uniform": str(overlay)},
                        grid=[{"scenarios": ["uniform"], "approximators": ["gp"], "seeds": [0, 1]}],
                        evaluations={"dg": {"testset": str(testset), "system": "double_integrator", "n_plot": 0}},
                        budgets=[2, 1], executor="serial")
    assert sorted(r["name"] for r in records) == ["uniform__gp__seed0", "uniform__gp__seed1"]
    study = tmp_path / "study"
    starts = []
    for seed in (0, 1):
        run = study / f"uniform__gp__seed{seed}" / "run"
        assert len((run / "log.csv").read_text().splitlines()) == 1 + 2  # one run, to the largest budget
        with open(run / "log.csv", newline="") as fh:
            starts.append([row["x_start"] for row in csv.DictReader(fh)])
        for budget in (1, 2):
            summary = json.loads((study / f"uniform__gp__seed{seed}" / "dg" / f"budget_{budget:03d}"
                                  / "summary.json").read_text())
            assert summary["settings"]["budget"] == budget
            # the same numbers as evaluating that attempt's approximator directly
            direct = evaluate(str(run), str(testset), out_dir=tmp_path / f"direct{seed}{budget}",
                              system="double_integrator", attempt=attempt_for_budget(run, budget),
                              n_plot=0, progress=False)
            assert direct["overall"] == summary["overall"]
    assert starts[0][1] != starts[1][1]  # the run seed reached the uniform-ball strategy
    table = curve_table(study, "dg", json.loads((study / "cells.json").read_text()))
    assert sorted(zip(table["seed"], table["budget"])) == [(0, 1), (0, 2), (1, 1), (1, 2)]
    assert table["n"].eq(6).all()
    report = write_report(study, figures=[{"kind": "curves", "name": "curve", "evaluation": "dg"}])
    assert "| gp | uniform |" in report.read_text()
    assert (study / "curve.png").is_file() and (study / "curve.pdf").is_file()
