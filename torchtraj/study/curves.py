"""Learning curves of a study run with ``budgets``: success against the number of trajectories.

``curve_table(study, evaluation)`` collects one row per (scenario, approximator, seed,
budget) from ``<cell>/<evaluation>/budget_<k>/per_trajectory.csv``; ``curve_summary`` reduces
the seeds (median, min, max, mean, std); ``plot_learning_curves`` draws median and range.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from torchtraj.errors import StoreError
from torchtraj.evaluation.layout import budget_of
from torchtraj.evaluation.metric_table import values, view

_CELL = re.compile(r"^(?P<scenario>.+)__(?P<approximator>.+)__seed(?P<seed>\d+)$")

#: what a curve can show: its column in the curve table -> axis label (the curve view's percentages)
CURVE_METRICS = {m.name: f"{m.heading} [{m.unit}]" for m in view("curve") if m.summary == "percent"}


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


def curve_summary(table: pd.DataFrame, metric: str = "success") -> pd.DataFrame:
    """Per (approximator, scenario, budget): seeds, median, min, max, mean and std of ``metric``."""
    grouped = table.groupby(["approximator", "scenario", "budget"], sort=True)[metric]
    out = grouped.agg(seeds="count", median="median", min="min", max="max", mean="mean", std="std")
    return out.reset_index()


def plot_learning_curves(table: pd.DataFrame, path: Path | str, metric: str = "success",
                         title: str | None = None) -> Path:
    """One panel per approximator: ``metric`` against the number of trajectories, one line per
    scenario (median over seeds, the band spans min to max over seeds).  PNG and PDF."""
    import matplotlib
    from matplotlib.figure import Figure

    from torchtraj.evaluation.plots import ONE_COLUMN, TWO_COLUMN, paper_style, save_figure

    if metric not in CURVE_METRICS:
        raise StoreError(f"unknown curve metric {metric!r}; known: {sorted(CURVE_METRICS)}")
    summary = curve_summary(table, metric)
    approximators = list(dict.fromkeys(summary["approximator"]))
    scenarios = list(dict.fromkeys(table.sort_values("scenario")["scenario"]))
    colours = {s: matplotlib.colormaps["tab10"](i % 10) for i, s in enumerate(scenarios)}
    width = ONE_COLUMN if len(approximators) == 1 else TWO_COLUMN
    with paper_style():
        fig = Figure(figsize=(width, 2.6), layout="constrained")
        axes = fig.subplots(1, len(approximators), squeeze=False, sharey=True)
        for ax, approximator in zip(axes[0], approximators):
            part = summary[summary["approximator"] == approximator]
            for scenario in scenarios:
                s = part[part["scenario"] == scenario]
                if s.empty:
                    continue
                low, high = int(s["seeds"].min()), int(s["seeds"].max())
                seeds = str(low) if low == high else f"{low}-{high}"
                ax.plot(s["budget"], s["median"], marker="o", ms=3, lw=1.2, color=colours[scenario],
                        label=f"{scenario} ({seeds} seed{'s' if high != 1 else ''})")
                ax.fill_between(s["budget"], s["min"], s["max"], color=colours[scenario], alpha=0.15, lw=0)
            ax.set_title(approximator)
            ax.set_xlabel("trajectories in the training set")
            ax.set_xticks(sorted(int(k) for k in part["budget"].unique()))  # the budgets evaluated
            ax.set_ylim(0, 100)
            ax.grid(alpha=0.3)
            ax.legend(loc="best", frameon=False, fontsize="x-small")  # each panel its own seeds
        axes[0, 0].set_ylabel(CURVE_METRICS[metric])
        if title:
            fig.suptitle(title)
        return save_figure(fig, path)
