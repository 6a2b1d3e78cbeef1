"""A 2 x 2 grid of tiny scenarios through the process executor, resumed, and its report."""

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
    for name in ("tiny.yaml", "paper.yaml"):
        TorchTrajCLI(args=["study", "--config", str(CONFIGS / "study" / name)], instantiate_only=True)
    for name in ("tiny_report.yaml", "paper_report.yaml"):
        TorchTrajCLI(args=["report", "--config", str(CONFIGS / "study" / name)], instantiate_only=True)
