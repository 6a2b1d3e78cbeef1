"""Run a grid of learning runs (scenario x approximator x seed) and evaluate each on test sets.

Each cell is one learning run (a base config per approximator plus a scenario overlay and the
study's ``fit_overrides``, ``seed_everything`` and the approximator's own ``seed``, where it takes
one, set to the cell's seed) followed by every requested evaluation, both through
:mod:`torchtraj.experiment` (no command line).  Cells run side by side through the project's executors (``serial``,
``process`` or ``ray``); every cell's run directory resumes, and an evaluation whose
``summary.json`` exists is not repeated, so an interrupted study continues where it stopped.

    study/<scenario>__<approximator>__seed<k>/run/          the learning run
    study/<scenario>__<approximator>__seed<k>/<evaluation>/ per_trajectory.csv, summary.json, figures
    study/cells.json                                        one record per cell (wall times, paths)

Every path a worker needs (the study directory, the configs, the test sets, hand-over settings files)
is made absolute before any cell is dispatched, so that workers of another working directory or
machine (a Ray cluster on a shared filesystem: docs/ray_cluster.md) find the same files; the records
name their folders relative to the study directory.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from itertools import product
from pathlib import Path

import yaml

from torchtraj.errors import ConfigError
from torchtraj.evaluation.layout import budget_dir_name
from torchtraj.io import atomic_write_bytes
from torchtraj.parallel import ExecutorSpec

log = logging.getLogger("torchtraj.study")


@dataclass(frozen=True)
class Cell:
    """One learning run of a study."""

    scenario: str
    approximator: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.scenario}__{self.approximator}__seed{self.seed}"


@dataclass
class CellTask:
    """Plain data a worker needs to run one cell (picklable)."""

    cell: Cell
    out: str
    configs: list[str]
    evaluations: dict[str, dict]
    fit_overrides: dict = field(default_factory=dict)
    budgets: list[int] = field(default_factory=list)


def cells_of(grid: list[dict], evaluations: list[str]) -> dict[Cell, list[str]]:
    """The cells of ``grid`` with the evaluations each one needs.

    ``grid`` is a list of blocks ``{scenarios: [...], approximators: [...], seeds: [...]}`` with an
    optional ``evaluations: [...]`` (default: all of ``evaluations``); a cell appearing in several
    blocks runs once, with the union of their evaluations.
    """
    out: dict[Cell, list[str]] = {}
    for block in grid:
        unknown = set(block) - {"scenarios", "approximators", "seeds", "evaluations"}
        if unknown:
            raise ConfigError(f"grid block has unknown key(s) {sorted(unknown)}")
        wanted = list(block.get("evaluations", evaluations))
        missing = sorted(set(wanted) - set(evaluations))
        if missing:
            raise ConfigError(f"grid block asks for unknown evaluation(s) {missing}; known: {sorted(evaluations)}")
        for s, a, k in product(block["scenarios"], block["approximators"], block["seeds"]):
            names = out.setdefault(Cell(str(s), str(a), int(k)), [])
            names += [name for name in wanted if name not in names]
    return out


def run_cell(task: CellTask) -> dict:
    """Fit and evaluate one cell in this process (resumable); returns its record."""
    import torch

    from torchtraj import experiment

    torch.set_num_threads(1)
    cell_dir = Path(task.out) / task.cell.name
    run_dir = cell_dir / "run"
    record = {**asdict(task.cell), "name": task.cell.name, "run_dir": _relative(run_dir, task.out),
              "evaluations": {}}
    targets = [(name, budget, evaluation_dir(cell_dir, name, budget))
               for name in task.evaluations for budget in (task.budgets or [None])]
    previous = cell_dir / "cell.json"
    earlier = json.loads(previous.read_text()) if previous.exists() else {}
    if all((out / "summary.json").exists() for _, _, out in targets) and earlier:
        return earlier  # finished in an earlier session
    start = time.perf_counter()
    overrides = {**task.fit_overrides, "run.run_dir": str(run_dir)}
    if task.budgets:  # a learning curve: one run up to the largest budget, evaluated at each
        overrides["budget"] = max(task.budgets)
    config = experiment.load_fit_config(task.configs, overrides, seed=task.cell.seed)
    experiment.fit_config(config, run_dir, progress=False, logger="none")
    # a resumed cell adds its time to the earlier sessions' and keeps their evaluations' wall times
    record["fit_wall_time"] = earlier.get("fit_wall_time", 0.0) + time.perf_counter() - start
    for name, budget, out_dir in targets:
        key = name if budget is None else f"{name}@{budget}"
        done_before = earlier.get("evaluations", {}).get(key)
        if (out_dir / "summary.json").exists() and done_before is not None:
            record["evaluations"][key] = done_before
            continue
        start = time.perf_counter()
        if not (out_dir / "summary.json").exists():
            experiment.evaluate_run(run_dir, out_dir=out_dir, label=task.cell.name, progress=False, budget=budget,
                                    **task.evaluations[name])
        record["evaluations"][key] = {"dir": _relative(out_dir, task.out), "wall_time": time.perf_counter() - start,
                                      "evaluation": name, "budget": budget}
    atomic_write_bytes(previous, json.dumps(record, indent=1).encode())
    return record


def evaluation_dir(cell_dir: Path, evaluation: str, budget: int | None = None) -> Path:
    """Where a cell's evaluation lives: ``<cell>/<evaluation>/``, or ``<cell>/<evaluation>/budget_<k>/``
    for the policy after ``k`` successful trajectories of a learning-curve study."""
    out = Path(cell_dir) / evaluation
    return out if budget is None else out / budget_dir_name(int(budget))


def overrides_of(fit_overrides: dict | list | None) -> dict:
    """``fit_overrides`` as a mapping (dotted keys allowed); the command-line form of torchtraj 0.1.0,
    ``["--budget", "10", ...]``, is read as pairs of a key and a YAML value."""
    if fit_overrides is None:
        return {}
    if isinstance(fit_overrides, dict):
        return dict(fit_overrides)
    items = list(fit_overrides)
    if len(items) % 2 or not all(str(k).startswith("--") for k in items[::2]):
        raise ConfigError(f"fit_overrides: expected a mapping (or --key value pairs), got {items}")
    return {str(k)[2:]: yaml.safe_load(str(v)) for k, v in zip(items[::2], items[1::2])}


def _relative(path: Path, study: str) -> str:
    """``path`` as recorded in a cell's record: relative to the study directory (no machine's paths)."""
    return Path(os.path.relpath(path, study)).as_posix()


def absolute_config(config: str) -> str:
    """A study's config file (a file, else the shipped configuration of that name) as an absolute
    path, for a worker that may run in another directory or on another machine."""
    from torchtraj.configfiles import find_config

    return os.path.abspath(find_config(config) or config)  # a missing file stays a path: the cell reports it


def absolute_evaluation(settings: dict) -> dict:
    """An evaluation's settings with its ``testset`` and ``handover_settings`` file as absolute paths."""
    from torchtraj.configfiles import resolve_reference

    settings = dict(settings)
    if isinstance(settings.get("testset"), (str, os.PathLike)):
        settings["testset"] = os.path.abspath(settings["testset"])
    if isinstance(settings.get("handover_settings"), (str, os.PathLike)):
        ref = settings["handover_settings"]
        settings["handover_settings"] = os.path.abspath(resolve_reference(ref) or ref)
    return settings


def _failed(task: CellTask, reason: str) -> dict:
    return {**asdict(task.cell), "name": task.cell.name, "error": reason}


def run_study(
    out: Path = Path("results/study"),
    base_configs: dict[str, str] | None = None,
    scenarios: dict[str, str] | None = None,
    grid: list[dict] | None = None,
    evaluations: dict[str, dict] | None = None,
    fit_overrides: dict | list[str] | None = None,
    executor: ExecutorSpec = "process",
    workers: int | None = None,
    budgets: list[int] | None = None,
) -> list[dict]:
    """Run every cell of ``grid`` and its evaluations; returns the cell records (also in ``cells.json``).

    Args:
        out: the study directory.
        base_configs: approximator name -> fit config (e.g. ``gp: configs/manutec_r3_gp.yaml``).
        scenarios: scenario name -> overlay config (e.g. ``noAdj: configs/scenarios/noAdj.yaml``).
        grid: blocks of ``scenarios`` x ``approximators`` x ``seeds`` (optionally ``evaluations``: a subset).
        evaluations: evaluation name -> arguments of :func:`torchtraj.evaluation.evaluate` (``testset``,
            ``handover``, ...; system, problem and hand-over settings come from each run).
        fit_overrides: settings of every fit over its configs (e.g. ``{budget: 10}``, dotted keys allowed).
        executor: how cells run side by side: ``serial``, ``process`` or ``ray`` (or class_path/init_args).
        workers: cells at a time (default: one per CPU).
        budgets: a learning-curve study: every run goes to ``max(budgets)`` successful trajectories
            and every evaluation is made of the policy after each budget (``<evaluation>/budget_<k>/``),
            from the run's saved per-attempt approximators.
    """
    from torchtraj.parallel import make_executor

    base_configs, scenarios = dict(base_configs or {}), dict(scenarios or {})
    evaluations = dict(evaluations or {})
    cells = cells_of(grid or [], list(evaluations))
    for cell in cells:
        if cell.approximator not in base_configs:
            raise ConfigError(f"cell {cell.name}: no base config for approximator {cell.approximator!r}; "
                              f"known: {sorted(base_configs)}")
        if cell.scenario not in scenarios:
            raise ConfigError(f"cell {cell.name}: unknown scenario {cell.scenario!r}; known: {sorted(scenarios)}")
    out = Path(os.path.abspath(out))  # absolute before dispatch: a worker's working directory may differ
    out.mkdir(parents=True, exist_ok=True)
    budgets = sorted({int(b) for b in budgets or []})
    if budgets and budgets[0] < 1:
        raise ConfigError(f"budgets must be at least 1, got {budgets}")
    evaluations = {name: absolute_evaluation(settings) for name, settings in evaluations.items()}
    tasks = [CellTask(cell, str(out), [absolute_config(base_configs[cell.approximator]),
                                       absolute_config(scenarios[cell.scenario])],
                      {name: evaluations[name] for name in names}, overrides_of(fit_overrides), budgets)
             for cell, names in cells.items()]
    records: list[dict | None] = [None] * len(tasks)
    # cells.json keeps the records of cells that an earlier invocation (another grid) finished
    index = out / "cells.json"
    kept = [r for r in (json.loads(index.read_text()) if index.exists() else [])
            if r.get("name") not in {task.cell.name for task in tasks}]

    def on_result(i: int, record: dict) -> None:
        records[i] = record
        log.info("cell %s done: %s", tasks[i].cell.name, record.get("error", "ok"))
        done = [r for r in records if r is not None]
        atomic_write_bytes(index, json.dumps(kept + done, indent=1).encode())

    def on_failure(i: int, task: CellTask, reason: str) -> dict:
        return _failed(task, reason)

    make_executor(executor, workers).map(run_cell, tasks, on_result, on_failure=on_failure)
    return [r for r in records if r is not None]
