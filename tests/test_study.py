"""A 2 x 2 grid of tiny scenarios through the process executor, resumed, and its report."""

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from tests.figures import bar_heights, box_count, saved_figures  # noqa: F401 (fixture)
from torchtraj.cli import TorchTrajCLI
from torchtraj.ocp.testsets import generate_testset
from torchtraj.study import run_study, write_report

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def _script(name: str):
    """A module of scripts/ (not a package), imported from its file."""
    spec = importlib.util.spec_from_file_location(f"scripts_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def markdown_tables(text: str) -> list[pd.DataFrame]:
    """The pipe tables of a markdown text, in order, as frames of strings."""
    tables, block = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            block.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif block:
            tables.append(pd.DataFrame(block[2:], columns=block[0]))
            block = []
    return tables


def tiny_study(tmp_path: Path, testset: bool = True) -> dict:
    """configs/study/tiny.yaml into ``tmp_path/study`` on a test set of one start per distance group
    (``tmp_path/testset``, made unless ``testset`` is false); its config paths as written there
    (relative to the repository root)."""
    if testset:
        generate_testset(name="distance_groups", out=tmp_path / "testset", n_per_group=1, system="double_integrator",
                         intervals=20, executor="serial", progress=False)
    study_cfg = yaml.safe_load((CONFIGS / "study" / "tiny.yaml").read_text())
    study_cfg.update(out=tmp_path / "study")
    study_cfg["evaluations"]["distance_groups"]["testset"] = str(tmp_path / "testset")
    return study_cfg


def test_tiny_grid_runs_side_by_side_resumes_and_reports(tmp_path, saved_figures):  # noqa: F811
    study_cfg = tiny_study(tmp_path)
    for group in ("base_configs", "scenarios"):
        study_cfg[group] = {k: str(ROOT / v) for k, v in study_cfg[group].items()}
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
    tables = markdown_tables(report.read_text())
    successes = {name: pd.read_csv(tmp_path / "study" / name / "distance_groups" / "per_trajectory.csv")
                 for name in names}
    # fig2's table: successes per distance group of the two gp cells, as counted from their tables
    groups = tables[0]
    assert list(groups.columns) == ["group", "full", "noSim"] and len(groups) == 6  # d0.05 ... d0.3
    for column, cell in (("full", "full__gp__seed0"), ("noSim", "noSim__gp__seed0")):
        counted = successes[cell].groupby("group", sort=False)["success"].sum()
        assert groups.set_index("group")[column].astype(int).to_dict() == counted.astype(int).to_dict()
    # fig3's table: one row per policy with its number of test trajectories and successes
    fig3 = tables[1].set_index("policy")
    assert list(fig3.index) == ["gp", "mc_dropout"] and list(fig3["n"].astype(int)) == [6, 6]
    assert float(fig3.loc["mc_dropout", "successes"]) == successes["full__mc_dropout__seed0"]["success"].sum()
    # the comparison: every (scenario, approximator) with one seed and its success count
    comparison = tables[2].set_index(["scenario", "approximator"])
    assert sorted(comparison.index) == [("full", "gp"), ("full", "mc_dropout"), ("noSim", "gp"),
                                        ("noSim", "mc_dropout")]
    for name in names:
        scenario, approximator, _ = name.split("__")
        row = comparison.loc[(scenario, approximator)]
        assert int(row["seeds"]) == 1
        assert float(row["successes"]) == successes[name]["success"].sum()
    for figure in ("fig2_scenarios.png", "fig3_approximators.png"):
        assert (tmp_path / "study" / figure).is_file()
    assert [box_count(ax) for ax in saved_figures["fig3_approximators.png"].axes] == [2, 2, 2]
    assert bar_heights(saved_figures["fig2_scenarios.png"].axes[0]) == [
        *successes["full__gp__seed0"].groupby("group", sort=False)["success"].sum(),
        *successes["noSim__gp__seed0"].groupby("group", sort=False)["success"].sum()]


class _Recorder:
    """An executor that records the tasks it is given and runs none."""

    def __init__(self):
        self.tasks = []

    def map(self, task, items, on_result, **kwargs):
        self.tasks += list(items)


def test_a_studys_paths_are_absolute_before_its_cells_are_dispatched(tmp_path, monkeypatch):
    """Relative paths (the study directory, configs, test sets, hand-over settings) reach the workers
    absolute, from the repository root and from another directory (the shipped configs then)."""
    monkeypatch.chdir(tmp_path)
    study_cfg = tiny_study(Path("."), testset=False)
    study_cfg["evaluations"]["lqr"] = {"testset": "testset", "handover": True,
                                       "handover_settings": "configs/handover/manutec_r3_paper.yaml"}
    for cwd in (ROOT, tmp_path):
        monkeypatch.chdir(cwd)
        recorder = _Recorder()
        run_study(**{**study_cfg, "out": os.path.relpath(tmp_path / "study"), "executor": recorder})
        assert len(recorder.tasks) == 4
        for task in recorder.tasks:
            assert task.out == str(tmp_path / "study")
            assert all(Path(c).is_absolute() and Path(c).is_file() for c in task.configs), task.configs
            assert task.evaluations["distance_groups"]["testset"] == str(cwd / "testset")
            handover = Path(task.evaluations["lqr"]["handover_settings"])
            assert handover.is_absolute() and handover.name == "manutec_r3_paper.yaml" and handover.is_file()
        if cwd == ROOT:
            assert recorder.tasks[0].configs[0] == str(ROOT / "configs" / "double_integrator_gp.yaml")


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="Ray is not installed (pip install 'torchtraj[ray]'; CI installs it)")
def test_the_tiny_study_through_ray_gives_the_process_pools_cells(tmp_path, monkeypatch):
    """configs/study/tiny.yaml at budget 1 through the process pool and through RayExecutor (a
    local Ray of two workers whose working directory is another folder, runtime_env's working_dir,
    so that only absolute paths reach the files): the same records and per-cell tables."""
    from torchtraj.parallel import RayExecutor

    study_cfg = {**tiny_study(tmp_path), "fit_overrides": {"budget": 1}}
    monkeypatch.chdir(ROOT)  # the configs as tiny.yaml names them; the rest relative to the root too
    study_cfg["evaluations"]["distance_groups"]["testset"] = os.path.relpath(tmp_path / "testset")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "README").write_text("the Ray workers' working directory\n")
    ray = RayExecutor(workers=2, runtime_env={"working_dir": str(tmp_path / "elsewhere")})
    outputs = {"process": "process", "ray": ray}
    records = {name: run_study(**{**study_cfg, "out": os.path.relpath(tmp_path / name), "executor": executor})
               for name, executor in outputs.items()}
    def untimed(cells: list[dict]) -> list[dict]:
        return [{**r, "fit_wall_time": None, "evaluations": {k: {**e, "wall_time": None}
                                                             for k, e in r["evaluations"].items()}}
                for r in sorted(cells, key=lambda r: r["name"])]

    timeless = untimed(records["process"])
    assert len(timeless) == 4 and all("error" not in r for r in timeless)
    assert untimed(records["ray"]) == timeless
    for record in timeless:
        tables = [pd.read_csv(tmp_path / name / record["name"] / "distance_groups" / "per_trajectory.csv")
                  for name in outputs]
        pd.testing.assert_frame_equal(*tables)
        logs = [pd.read_csv(tmp_path / name / record["name"] / "run" / "log.csv").filter(regex="^(?!.*_time$)")
                for name in outputs]
        pd.testing.assert_frame_equal(*logs)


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

    # resuming seed 0 alone after one of its evaluations was lost: the other evaluation keeps its
    # wall time, the lost one is redone, and cells.json still holds seed 1's record
    before = {r["name"]: r for r in json.loads((study / "cells.json").read_text())}
    lost = study / "uniform__gp__seed0" / "dg" / "budget_002" / "summary.json"
    lost.unlink()
    again = run_study(out=study, base_configs={"gp": str(CONFIGS / "double_integrator_gp.yaml")},
                      scenarios={"uniform": str(overlay)},
                      grid=[{"scenarios": ["uniform"], "approximators": ["gp"], "seeds": [0]}],
                      evaluations={"dg": {"testset": str(testset), "system": "double_integrator", "n_plot": 0}},
                      budgets=[1, 2], executor="serial")
    assert lost.is_file() and [r["name"] for r in again] == ["uniform__gp__seed0"]
    after = {r["name"]: r for r in json.loads((study / "cells.json").read_text())}
    assert after["uniform__gp__seed1"] == before["uniform__gp__seed1"]
    seed0, seed0_before = after["uniform__gp__seed0"]["evaluations"], before["uniform__gp__seed0"]["evaluations"]
    assert seed0["dg@1"] == seed0_before["dg@1"]
    assert seed0["dg@2"]["wall_time"] != seed0_before["dg@2"]["wall_time"]
    assert after["uniform__gp__seed0"]["fit_wall_time"] > before["uniform__gp__seed0"]["fit_wall_time"]

    # RESULTS.md's tables (scripts/curves_tables.py) count what the per-trajectory tables hold
    tables = _script("curves_tables")
    frames = {(seed, budget): pd.read_csv(study / f"uniform__gp__seed{seed}" / "dg" / f"budget_{budget:03d}"
                                          / "per_trajectory.csv") for seed in (0, 1) for budget in (1, 2)}
    counts = {key: int(frame["success"].sum()) for key, frame in frames.items()}
    reached = {key: int(frame["reached"].sum()) for key, frame in frames.items()}
    rows = [line for line in tables.seeds_table(study, "dg", "dg").splitlines() if line.startswith("| gp |")]
    assert rows == [f"| gp | uniform | {seed} | {counts[seed, 1]} / {counts[seed, 2]} | "
                    f"{reached[seed, 1]} / {reached[seed, 2]} |" for seed in (0, 1)]
    assert [line for line in tables.seeds_table(study, "dg", "none").splitlines()
            if line.startswith("| gp |")][0].endswith("| - / - |")  # no such evaluation: dashes
    summary = tables.summary_table(study, "dg", "dg").splitlines()
    assert summary[2].startswith("| gp | uniform | 1 | 2 | ") and len(summary) == 4
    marked = "a\n<!-- curves: seeds -->\nold\n<!-- /curves: seeds -->\nb"
    once = tables.replace_block(marked, "seeds", "new")
    assert once == "a\n<!-- curves: seeds -->\nnew\n<!-- /curves: seeds -->\nb"
    assert tables.replace_block(once, "seeds", "new") == once
    # scripts/goal_stability.py: one row per cell with its successes, as CSV
    out = tmp_path / "goal.csv"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "goal_stability.py"), "--study", str(study),
                    "--budget", "2", "--evaluation", "dg", "--out", str(out)], check=True, capture_output=True)
    goal = pd.read_csv(out)
    assert goal["seed"].tolist() == [0, 1] and goal["successes"].tolist() == [counts[0, 2], counts[1, 2]]
    assert goal["max_real_eigenvalue"].notna().all() and (goal["xdot_norm_at_goal"] >= 0).all()
    assert (study / "curve.png").is_file() and (study / "curve.pdf").is_file()


def test_scan_cells_reads_cell_directories(tmp_path):
    from torchtraj.study.curves import scan_cells

    for name in ("full__gp__seed0", "uniform_ball__ensemble__seed12", "not a cell"):
        (tmp_path / name).mkdir()
    (tmp_path / "cells.json").write_text("[]")
    assert scan_cells(tmp_path) == [
        {"name": "full__gp__seed0", "scenario": "full", "approximator": "gp", "seed": 0},
        {"name": "uniform_ball__ensemble__seed12", "scenario": "uniform_ball", "approximator": "ensemble",
         "seed": 12}]


def test_learning_curve_figure_draws_median_and_range_per_scenario(tmp_path, saved_figures):  # noqa: F811
    from torchtraj.study.curves import plot_learning_curves

    rows = [("ensemble", "full", seed, k, 10.0 * k + seed) for seed in (0, 1, 2) for k in (10, 30)]
    rows += [("gp", "halton", seed, k, 50.0 + seed) for seed in (0, 1) for k in (10, 20, 60)]
    table = pd.DataFrame(rows, columns=["approximator", "scenario", "seed", "budget", "success"])
    plot_learning_curves(table, tmp_path / "curves.png", "success")
    ens, gp = saved_figures["curves.png"].axes
    assert (ens.get_title(), gp.get_title()) == ("ensemble", "gp")
    assert list(ens.get_xticks()) == [10, 30] and list(gp.get_xticks()) == [10, 20, 60]  # the budgets
    (line,) = ens.get_lines()
    assert list(line.get_xdata()) == [10, 30] and list(line.get_ydata()) == [101.0, 301.0]  # medians
    assert [t.get_text() for t in ens.get_legend().get_texts()] == ["full (3 seeds)"]
    assert [t.get_text() for t in gp.get_legend().get_texts()] == ["halton (2 seeds)"]
    band = ens.collections[0].get_paths()[0].vertices[:, 1]
    assert band.min() == 100.0 and band.max() == 302.0  # min to max over seeds
    assert ens.get_ylim() == (0.0, 100.0) and ens.get_ylabel().startswith("success")
