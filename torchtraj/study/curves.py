"""Learning curves of a study run with ``budgets``: success against the number of trajectories.

``curve_table(study, evaluation)`` collects one row per (scenario, approximator, seed,
budget) from ``<cell>/<evaluation>/budget_<k>/per_trajectory.csv``; ``curve_summary`` reduces
the seeds (median, min, max, mean, std); ``plot_learning_curves`` draws median and range (both
defined in :mod:`torchtraj.evaluation.plots`, re-exported here).
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from torchtraj.errors import StoreError
from torchtraj.evaluation.layout import budget_of
from torchtraj.evaluation.metric_table import values
from torchtraj.evaluation.plots import CURVE_METRICS, curve_summary, plot_learning_curves  # moved down, kept here

__all__ = ["CURVE_METRICS", "curve_summary", "curve_table", "plot_learning_curves", "scan_cells"]

_CELL = re.compile(r"^(?P<scenario>.+)__(?P<approximator>.+)__seed(?P<seed>\d+)$")


def scan_cells(study: Path | str) -> list[dict]:
    """Cell records ``{name, scenario, approximator, seed}`` from the study's cell directories
    (``<scenario>__<approximator>__seed<k>``), for a study still running or stopped mid-way, whose
    ``cells.json`` lists only the cells that finished."""
    out = []
    for path in sorted(Path(study).iterdir()):
        match = _CELL.match(path.name)
        if path.is_dir() and match:
            out.append({"name": path.name, "scenario": match["scenario"], "approximator": match["approximator"],
                        "seed": int(match["seed"])})
    return out


def curve_table(study: Path | str, evaluation: str, cells: list[dict]) -> pd.DataFrame:
    """Rows ``scenario, approximator, seed, budget, n, success, reached, median_final_distance``
    (success and reached in percent) for every evaluated budget of ``evaluation`` in the study's
    ``cells`` (its ``cells.json`` records)."""
    study = Path(study)
    rows = []
    for record in cells:
        if "error" in record:
            continue
        root = study / record["name"] / evaluation
        if not root.is_dir():
            continue
        for sub in sorted(root.iterdir()):
            budget = budget_of(sub.name)
            if budget is None or not (sub / "summary.json").is_file():  # written last: the evaluation finished
                continue
            table = pd.read_csv(sub / "per_trajectory.csv")
            rows.append({"scenario": record["scenario"], "approximator": record["approximator"],
                         "seed": int(record["seed"]), "budget": budget, **values("curve", table)})
    if not rows:
        raise StoreError(f"{study}: no learning-curve evaluations of {evaluation!r} (budget_<k> folders)")
    return pd.DataFrame(rows).sort_values(["approximator", "scenario", "budget", "seed"], ignore_index=True)
