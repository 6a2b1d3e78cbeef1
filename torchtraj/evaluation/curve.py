"""The learning curve of one run: its saved per-attempt approximators evaluated on a test set.

    table, figure = learning_curve("runs/quickstart", "data/cache/testsets/quickstart", [5, 10, 20, 30])

For each budget ``k`` the approximator the run held after its ``k``-th successful trajectory
(:func:`torchtraj.policy.attempt_for_budget`; nothing is retrained) is evaluated into
``<out_dir>/budget_<k>/`` (table, summary, figures; ``budget_005``, :mod:`torchtraj.evaluation.layout`)
and the success rate against ``k`` is drawn with :func:`torchtraj.evaluation.plots.plot_learning_curves`
(``learning_curve.png`` and ``.pdf``).
Evaluations already in ``out_dir`` are reused, so a longer run only adds its new budgets.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from torchtraj.errors import ConfigError
from torchtraj.evaluation.layout import budget_dir
from torchtraj.evaluation.metric_table import values
from torchtraj.run import RunDirectory

__all__ = ["learning_curve"]


def learning_curve(run_dir: str | Path, testset: str | Path, budgets: list[int], out_dir: str | Path | None = None,
                   *, handover: bool = False, label: str | None = None, metric: str = "success",
                   progress: bool = False, **settings) -> tuple[pd.DataFrame, Path]:
    """Evaluate the run at ``run_dir`` after each of ``budgets`` successful trajectories on ``testset``.

    Args:
        run_dir: a run directory (``torchtraj fit``).
        testset: a trajectory-store directory (``torchtraj testset``).
        budgets: numbers of successful trajectories, each at most the run's.
        out_dir: where ``budget_<k>/`` and the figure go (default: ``<run_dir>/learning_curve``).
        handover: evaluate with the run's LQR-PI hand-over near the goal.
        label: the curve's name in the legend (default: the run directory's name).
        metric: ``success`` or ``reached`` (:data:`torchtraj.evaluation.plots.CURVE_METRICS`).
        settings: further arguments of :func:`torchtraj.evaluation.evaluate` (``limit``, ``rtol``, ...).

    Returns the table (one row per budget: ``budget, n, success, reached, median_final_distance``,
    rates in percent) and the figure's path; the table is also written as ``learning_curve.csv``.
    """
    from torchtraj.evaluation.plots import plot_learning_curves
    from torchtraj.evaluation.run import evaluate

    run = RunDirectory(run_dir)
    budgets = sorted({int(k) for k in budgets})
    if not budgets:
        raise ConfigError("learning_curve needs at least one budget")
    out = Path(out_dir) if out_dir is not None else run.root / "learning_curve"
    label = label or run.root.resolve().name
    recorded = (run.read_info().approximator if run.info.is_file() else None) or {}
    approximator = str(recorded.get("class_path", "approximator")).rpartition(".")[2]
    rows = []
    for k in budgets:
        sub = budget_dir(out, k)
        if not (sub / "summary.json").is_file() or json.loads((sub / "summary.json").read_text()).get(
                "settings", {}).get("testset") != str(testset):
            evaluate(str(run.root), testset, sub, budget=k, handover=handover, label=f"{label}, {k} trajectories",
                     progress=progress, **settings)
        table = pd.read_csv(sub / "per_trajectory.csv")
        rows.append({"scenario": label, "approximator": approximator, "seed": 0, "budget": k,
                     **values("curve", table)})
    curve = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    curve.to_csv(out / "learning_curve.csv", index=False)
    path = plot_learning_curves(curve, out / "learning_curve.png", metric,
                                title=f"{label}: closed-loop {metric} on {len(table)} test starts")
    return curve, path
