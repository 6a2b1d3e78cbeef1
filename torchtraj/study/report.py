"""Tables and figures of a finished (or partly finished) study.

``write_report(study_dir, figures)`` reads every cell's evaluations and writes
``report.md`` (markdown tables) and the requested figures into the study directory:

- ``fig2``: Fig. 2 of the paper for a set of cells on one evaluation (scenarios side by side);
- ``fig3``: Fig. 3 for a set of (cell, evaluation) pairs (e.g. previous / full / full + LQR);
- the approximator comparison: per scenario and approximator, mean and spread over seeds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from torchtraj.errors import StoreError
from torchtraj.evaluation.metric_table import view
from torchtraj.evaluation.plots import plot_fig2, plot_fig3
from torchtraj.io import atomic_write_bytes
from torchtraj.study.curves import CURVE_METRICS, curve_summary, curve_table, plot_learning_curves, scan_cells

#: per-run quantities of the comparison table (their headings are the columns)
RUN_METRICS = view("report")


def load_cells(study: Path) -> list[dict]:
    path = Path(study) / "cells.json"
    if not path.is_file():
        raise StoreError(f"{path}: no cells recorded; run the study first")
    return json.loads(path.read_text())


def evaluation_table(study: Path, cell: str, evaluation: str) -> pd.DataFrame:
    path = Path(study) / cell / evaluation / "per_trajectory.csv"
    if not path.is_file():
        raise StoreError(f"{path}: missing evaluation {evaluation!r} of cell {cell!r}")
    return pd.read_csv(path)


def run_metrics(table: pd.DataFrame, metrics: str = "report") -> dict:
    """The comparison quantities of one evaluated run (``metrics``: a view of the metric table), by their
    headings; counts of starts as floats (they are averaged over seeds), the number of starts as an int."""
    return {m.heading: float(m.value(table)) if m.summary == "sum" else m.value(table) for m in view(metrics)}


def comparison(study: Path, evaluation: str) -> pd.DataFrame:
    """One row per (scenario, approximator): mean and standard deviation over seeds of
    :data:`RUN_METRICS` on ``evaluation``, the number of seeds and the mean fit wall time."""
    rows = []
    for record in load_cells(study):
        if "error" in record or evaluation not in record.get("evaluations", {}):
            continue
        metrics = run_metrics(evaluation_table(study, record["name"], evaluation))
        rows.append({"scenario": record["scenario"], "approximator": record["approximator"],
                     "seed": record["seed"], "fit wall time [s]": record.get("fit_wall_time", np.nan), **metrics})
    if not rows:
        return pd.DataFrame()
    runs = pd.DataFrame(rows)
    value_columns = [c for c in runs.columns if c not in ("scenario", "approximator", "seed")]
    grouped = runs.groupby(["scenario", "approximator"], sort=False)
    mean, std = grouped[value_columns].mean(), grouped[value_columns].std(ddof=1)
    out = mean.copy()
    for column in value_columns:
        out[column] = [_mean_std(m, s) for m, s in zip(mean[column], std[column])]
    out.insert(0, "seeds", grouped.size())
    return out.reset_index()


def _mean_std(mean: float, std: float) -> str:
    if not np.isfinite(mean):
        return "n/a"
    return f"{mean:.3g}" if not np.isfinite(std) else f"{mean:.3g} ± {std:.2g}"


def _markdown(frame: pd.DataFrame) -> str:
    if frame.empty:
        return "(no finished runs)\n"
    header = "| " + " | ".join(map(str, frame.columns)) + " |"
    rule = "|" + "---|" * len(frame.columns)
    lines = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *lines]) + "\n"


def per_group(study: Path, cells: list[str], evaluation: str) -> pd.DataFrame:
    """Successes per distance group (rows) for each cell (columns)."""
    columns = {}
    for cell in cells:
        table = evaluation_table(study, cell, evaluation)
        columns[cell] = table.groupby("group", sort=False)["success"].sum().astype(int)
    return pd.DataFrame(columns).rename_axis("group").reset_index()


def write_report(study: Path, figures: list[dict] | None = None, comparisons: list[str] | None = None) -> Path:
    """Write ``report.md`` and the figures; returns the report's path.

    Args:
        study: the study directory (``torchtraj study``'s ``out``).
        figures: items ``{"kind": "fig2", "name": ..., "evaluation": ..., "cells": {label: cell}}`` or
            ``{"kind": "fig3", "name": ..., "cells": {label: [cell, evaluation]}}`` or
            ``{"kind": "curves", "name": ..., "evaluation": ..., "metric": "success" | "reached"}`` (a study
            run with ``budgets``).
        comparisons: evaluations to tabulate per scenario and approximator.
    """
    study = Path(study)
    parts = [f"# Study `{study}`\n"]
    for spec in figures or []:
        name = spec["name"]
        if spec["kind"] == "fig2":
            tables = {label: evaluation_table(study, cell, spec["evaluation"]) for label, cell in spec["cells"].items()}
            path = plot_fig2(tables, study / f"{name}.png")
            parts.append(f"## {name}\n\n![{name}]({path.name})\n\nSuccesses per distance group:\n\n"
                         + _markdown(per_group(study, list(spec["cells"].values()), spec["evaluation"])
                                     .rename(columns={v: k for k, v in spec["cells"].items()})))
        elif spec["kind"] == "fig3":
            tables = {label: evaluation_table(study, cell, ev) for label, (cell, ev) in spec["cells"].items()}
            path = plot_fig3(tables, study / f"{name}.png")
            summary = pd.DataFrame([{"policy": label, **run_metrics(t, "fig3")} for label, t in tables.items()])
            parts.append(f"## {name}\n\n![{name}]({path.name})\n\n" + _markdown(summary.round(4)))
        elif spec["kind"] == "curves":
            table = curve_table(study, spec["evaluation"], scan_cells(study))  # finished or not
            metric = spec.get("metric", "success")
            path = plot_learning_curves(table, study / f"{name}.png", metric, spec.get("title"))
            summary = curve_summary(table, metric)
            summary["median [min, max]"] = [f"{m:.1f} [{lo:.1f}, {hi:.1f}]" for m, lo, hi in
                                            zip(summary["median"], summary["min"], summary["max"])]
            wide = summary.pivot_table(index=["approximator", "scenario"], columns="budget",
                                       values="median [min, max]", aggfunc="first").reset_index()
            wide.columns = [str(c) for c in wide.columns]
            parts.append(f"## {name}\n\n![{name}]({path.name})\n\n{CURVE_METRICS[metric]} on "
                         f"`{spec['evaluation']}`, median [min, max] over seeds, by number of trajectories:\n\n"
                         + _markdown(wide))
        else:
            raise StoreError(f"unknown figure kind {spec['kind']!r} (fig2, fig3 or curves)")
    for evaluation in comparisons or []:
        parts.append(f"## Approximators on `{evaluation}` (mean ± std over seeds)\n\n"
                     + _markdown(comparison(study, evaluation)))
    report = study / "report.md"
    atomic_write_bytes(report, "\n".join(parts).encode())
    return report
