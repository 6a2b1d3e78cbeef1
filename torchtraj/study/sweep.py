"""Run a grid of learning runs (scenario x approximator x seed) and evaluate each on test sets.

Each cell is one ``torchtraj fit`` (a base config per approximator plus a scenario overlay,
``seed_everything`` set to the seed) followed by ``torchtraj evaluate`` for every requested
evaluation.  Cells run side by side through the project's executors (``serial``,
``process`` or ``ray``); every cell's run directory resumes, and an evaluation whose
``summary.json`` exists is not repeated, so an interrupted study continues where it stopped.

    study/<scenario>__<approximator>__seed<k>/run/          the learning run
    study/<scenario>__<approximator>__seed<k>/<evaluation>/ per_trajectory.csv, summary.json, figures
    study/cells.json                                        one record per cell (wall times, paths)
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from itertools import product
from pathlib import Path

from torchtraj.errors import ConfigError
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
    fit_overrides: list[str] = field(default_factory=list)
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

    from torchtraj.cli import TorchTrajCLI

    torch.set_num_threads(1)
    cell_dir = Path(task.out) / task.cell.name
    run_dir = cell_dir / "run"
    record = {**asdict(task.cell), "name": task.cell.name, "run_dir": str(run_dir), "evaluations": {}}
    args = ["fit"]
    for config in task.configs:
        args += ["--config", config]
    # the seed reaches the global RNGs and the approximator's own (MLP initialisation, dropout masks)
    args += ["--seed_everything", str(task.cell.seed), "--model.init_args.seed", str(task.cell.seed),
             "--trainer.run_dir", str(run_dir),
             "--trainer.progress", "false", "--trainer.logger", "none", *task.fit_overrides]
    if task.budgets:  # a learning curve: one run up to the largest budget, evaluated at each
        args += ["--budget", str(max(task.budgets))]
    targets = [(name, budget, evaluation_dir(cell_dir, name, budget))
               for name in task.evaluations for budget in (task.budgets or [None])]
    previous = cell_dir / "cell.json"
    if all((out / "summary.json").exists() for _, _, out in targets) and previous.exists():
        return json.loads(previous.read_text())  # finished in an earlier session
    start = time.perf_counter()
    TorchTrajCLI(args=args)
    record["fit_wall_time"] = time.perf_counter() - start
    for name, budget, out_dir in targets:
        settings = task.evaluations[name]
        summary_path = out_dir / "summary.json"
        start = time.perf_counter()
        if not summary_path.exists():
            eval_args = ["evaluate", "--policy", str(run_dir), "--out_dir", str(out_dir), "--label",
                         task.cell.name, "--progress", "false"]
            if budget is not None:
                eval_args += ["--budget", str(budget)]
            for key, value in settings.items():
                eval_args += [f"--{key}", json.dumps(value) if not isinstance(value, str) else value]
            TorchTrajCLI(args=eval_args)
        key = name if budget is None else f"{name}@{budget}"
        record["evaluations"][key] = {"dir": str(out_dir), "wall_time": time.perf_counter() - start,
                                      "evaluation": name, "budget": budget}
    atomic_write_bytes(previous, json.dumps(record, indent=1).encode())
    return record


def evaluation_dir(cell_dir: Path, evaluation: str, budget: int | None = None) -> Path:
    """Where a cell's evaluation lives: ``<cell>/<evaluation>/``, or ``<cell>/<evaluation>/budget_<k>/``
    for the policy after ``k`` successful trajectories of a learning-curve study."""
    out = Path(cell_dir) / evaluation
    return out if budget is None else out / f"budget_{int(budget):03d}"


def _failed(task: CellTask, reason: str) -> dict:
    return {**asdict(task.cell), "name": task.cell.name, "error": reason}


def run_study(
    out: Path = Path("results/study"),
    base_configs: dict[str, str] | None = None,
    scenarios: dict[str, str] | None = None,
    grid: list[dict] | None = None,
    evaluations: dict[str, dict] | None = None,
    fit_overrides: list[str] | None = None,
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
        evaluations: evaluation name -> arguments of ``torchtraj evaluate`` (``testset``, ``handover``, ...).
        fit_overrides: extra command-line arguments of every ``fit`` (e.g. ``["--budget", "10"]``).
        executor, workers: how cells run side by side (``serial``, ``process`` or ``ray``).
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
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    budgets = sorted({int(b) for b in budgets or []})
    if budgets and budgets[0] < 1:
        raise ConfigError(f"budgets must be at least 1, got {budgets}")
    tasks = [CellTask(cell, str(out), [base_configs[cell.approximator], scenarios[cell.scenario]],
                      {name: evaluations[name] for name in names}, list(fit_overrides or []), budgets)
             for cell, names in cells.items()]
    records: list[dict | None] = [None] * len(tasks)

    def on_result(i: int, record: dict) -> None:
        records[i] = record
        log.info("cell %s done: %s", tasks[i].cell.name, record.get("error", "ok"))
        done = [r for r in records if r is not None]
        atomic_write_bytes(out / "cells.json", json.dumps(done, indent=1).encode())

    def on_failure(i: int, task: CellTask, reason: str) -> dict:
        return _failed(task, reason)

    make_executor(executor, workers).map(run_cell, tasks, on_result, on_failure=on_failure)
    return [r for r in records if r is not None]
