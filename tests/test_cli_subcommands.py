"""Every subcommand through the console entry point: testset, fit, evaluate, study (two seeds,
resumed after an interruption) and report, on the double integrator at tiny size."""

import json
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml

from approximators import Approximator
from tests.test_study import markdown_tables
from torchtraj.cli import main
from torchtraj.ocp.store import TrajectoryStore

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
QUIET = ["--run.progress", "false", "--run.logger", "none"]


@pytest.fixture(scope="module")
def testset(tmp_path_factory):
    """``torchtraj testset`` with the shipped tiny config (1 start per distance group), into a temporary store."""
    out = tmp_path_factory.mktemp("testset") / "double_integrator_tiny"
    main(["testset", "--config", str(CONFIGS / "testsets" / "double_integrator_tiny.yaml"), "--out", str(out)])
    return out


def test_testset_subcommand_writes_one_reference_per_group(testset):
    store = TrajectoryStore(testset)
    assert len(store.keys()) == 6
    groups = sorted(store.meta(k)["group"] for k in store.keys())
    assert groups == ["d0.05", "d0.1", "d0.15", "d0.2", "d0.25", "d0.3"]
    for key in store.keys():
        traj, meta = store.read(key), store.meta(key)
        assert traj.success
        assert float(((traj.x_start - [1.0, 0.0]) ** 2).sum() ** 0.5) == pytest.approx(meta["distance"], abs=1e-9)


def test_fit_and_evaluate_subcommands(testset, tmp_path, capsys):
    run = tmp_path / "run"
    main(["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--run.run_dir", str(run),
          "--budget", "2", *QUIET])
    assert "2 successful trajectories in 2 attempts (budget reached)" in capsys.readouterr().out
    log = pd.read_csv(run / "log.csv")
    assert list(log["attempt"]) == [0, 1] and log["success"].all()
    resolved = yaml.safe_load((run / "config.yaml").read_text())
    assert resolved["budget"] == 2 and resolved["model"]["class_path"] == "approximators.ExactGP"
    out = tmp_path / "eval"
    main(["evaluate", "--policy", str(run), "--testset", str(testset), "--out_dir", str(out),
          "--system", "double_integrator", "--n_plot", "1", "--progress", "false"])
    assert '"n": 6' in capsys.readouterr().out  # the overall summary is printed
    table = pd.read_csv(out / "per_trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert len(table) == 6 and summary["overall"]["n"] == 6
    assert summary["overall"]["successes"] == int(table["success"].sum())
    assert summary["settings"]["policy"] == str(run) and summary["settings"]["testset"] == str(testset)


def study_overlay(tmp_path, testset, budget, out):
    overlay = {
        "out": str(out),
        "base_configs": {"mc_dropout": str(CONFIGS / "double_integrator_mc_dropout.yaml")},
        "scenarios": {"full": str(CONFIGS / "scenarios" / "full.yaml")},
        "grid": [{"scenarios": ["full"], "approximators": ["mc_dropout"], "seeds": [0, 1]}],
        "evaluations": {"distance_groups": {"testset": str(testset), "system": "double_integrator", "n_plot": 0}},
        "fit_overrides": ["--budget", str(budget)],
        "executor": "serial",
    }
    path = tmp_path / f"study_budget{budget}.yaml"
    path.write_text(yaml.safe_dump(overlay))
    return ["study", "--config", str(CONFIGS / "study" / "tiny.yaml"), "--config", str(path)]


def test_study_with_two_seeds_resumes_a_partly_done_cell_and_reports(testset, tmp_path):
    out = tmp_path / "study"
    names = ["full__mc_dropout__seed0", "full__mc_dropout__seed1"]
    # an interrupted study: each cell's run stopped after one trajectory, before its evaluation
    main(study_overlay(tmp_path, testset, 1, out))
    for name in names:
        (out / name / "cell.json").unlink()
        for f in (out / name / "distance_groups").iterdir():
            f.unlink()
    first = {name: (out / name / "run" / "trajectories" / "attempt_0000.npz").stat().st_mtime for name in names}
    main(study_overlay(tmp_path, testset, 2, out))
    records = json.loads((out / "cells.json").read_text())
    assert sorted(r["name"] for r in records) == names and all("error" not in r for r in records)
    for name in names:
        run = out / name / "run"
        log = pd.read_csv(run / "log.csv")
        assert list(log["attempt"]) == [0, 1]  # continued, not restarted: the first solve was kept
        assert (run / "trajectories" / "attempt_0000.npz").stat().st_mtime == first[name]
        assert (out / name / "distance_groups" / "summary.json").is_file()
    # the seed reaches the run: recorded in its config and the approximator's own seed
    for seed, name in enumerate(names):
        cfg = yaml.safe_load((out / name / "run" / "config.yaml").read_text())
        assert cfg["seed_everything"] == seed and cfg["model"]["init_args"]["seed"] == seed
    # and the two seeds give different runs: other network weights, other predictions
    x = torch.tensor([[1.0, 0.0], [0.5, -0.3], [2.0, 1.0]], dtype=torch.float64)
    a, b = (Approximator.load(out / name / "run" / "approximator.pt") for name in names)
    assert not torch.allclose(a.predict_mean(x), b.predict_mean(x), atol=1e-6)
    assert a.seed == 0 and b.seed == 1
    # report through the CLI: the approximator comparison has both seeds
    report_cfg = tmp_path / "report.yaml"
    report_cfg.write_text(yaml.safe_dump({
        "study": str(out), "comparisons": ["distance_groups"],
        "figures": [{"kind": "fig3", "name": "fig3_seeds",
                     "cells": {f"seed{k}": [n, "distance_groups"] for k, n in enumerate(names)}}]}))
    main(["report", "--config", str(report_cfg)])
    text = (out / "report.md").read_text()
    assert "## fig3_seeds" in text and (out / "fig3_seeds.png").is_file()
    comparison = markdown_tables(text)[-1]
    row = comparison.set_index(["scenario", "approximator"]).loc[("full", "mc_dropout")]
    assert row["seeds"] == "2"
    successes = [int(pd.read_csv(out / n / "distance_groups" / "per_trajectory.csv")["success"].sum()) for n in names]
    mean, _, std = row["successes"].partition(" ± ")
    assert float(mean) == pytest.approx(sum(successes) / 2, rel=1e-3)
    assert float(std) == pytest.approx(abs(successes[0] - successes[1]) / 2**0.5, rel=0.05, abs=1e-12)
