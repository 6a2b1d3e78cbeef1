"""The one table of what an evaluation measures and where each number is written.

:data:`COLUMNS` describes every column of ``per_trajectory.csv`` (one row per test start, in
:func:`~torchtraj.evaluation.evaluate.evaluate_cases`' order); a :class:`Metric` reduces one column of
such a table to a number (or a distribution); :data:`VIEWS` lists, in their order, the metrics each
file or table holds:

- ``summary``: a block of ``summary.json``, overall and per distance group (:func:`metrics.summarize`);
- ``report``, ``fig3``: a run's row of a study report's comparison table and of its Fig. 3 table (headings);
- ``curve``: a point of a learning curve (``learning_curve.csv``, :mod:`torchtraj.study.curves`);
- ``validation``: the validation during learning (``val_<name>`` in ``log.csv``);
- ``robustness``: a row of the robustness table.

A new metric: its column in ``evaluate_cases``' row and in :data:`COLUMNS`, its :class:`Metric` in a view here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from torchtraj.errors import ConfigError

__all__ = ["COLUMNS", "METRICS", "SUMMARIES", "VIEWS", "Column", "Metric", "case_table", "column", "distribution",
           "values", "view"]


@dataclass(frozen=True)
class Column:
    """One column of the per-trajectory table: its unit, whether a larger value is better (``None``:
    neither), a short description, and the title and axis label of a figure panel showing it."""

    name: str
    unit: str
    description: str
    higher_is_better: bool | None = None
    title: str = ""
    axis: str = ""


#: the per-trajectory table, in its order (``per_trajectory.csv``)
COLUMNS = (
    Column("key", "", "the test start's key in the test set"),
    Column("group", "", "its distance group"),
    Column("distance", "state norm", "its start's distance from x0"),
    Column("t_f_ref", "s", "the final time t_f,ref of the optimal reference"),
    Column("event", "", "why the simulation stopped (horizon, reached_goal, left_box, ...)"),
    Column("event_time", "s", "when the simulation stopped"),
    Column("end_time", "s", "t'_sim, the time of the closest approach to the goal (eq. 12)", None,
           "time of closest approach", r"$t'_{sim}$ [s]"),
    Column("final_distance", "state norm", "d, the distance to the goal at t'_sim (eq. 13)", False,
           "final distance to the goal", r"$\|x(t'_{sim}) - x_{goal}\|$ [state norm]"),
    Column("end_time_ratio", "-", "t'_sim / t_f,ref (eq. 14)", None, "end-time ratio", r"$t'_{sim} / t_{f,ref}$ [-]"),
    Column("nmse", "-", "the normalised tracking error against the reference (eq. 15)", False,
           "tracking error (NMSE)", "NMSE to the reference [-]"),
    Column("cost_sim", "cost", "the simulation's Lagrange cost up to t'_sim", False),
    Column("cost_ref", "cost", "the reference's (optimal) Lagrange cost"),
    Column("cost_ratio", "-", "cost_sim / cost_ref (Fig. 3)", None, "Lagrange cost, simulated / optimal",
           "cost ratio [-]"),
    Column("success", "", "d < c_succ without a failure event", True),
    Column("reached", "", "d < reach_tol (or the goal ball entered) without a failure event", True),
    Column("time_to_goal", "s", "when the goal ball was entered (NaN if never)", False),
    Column("handover_time", "s", "when the LQR-PI controller took over (NaN if never)"),
    Column("n_steps", "", "accepted integrator steps"),
    Column("n_rejected", "", "rejected integrator steps"),
    Column("left_component", "", "the state component furthest outside the box (left_box runs)"),
    Column("left_excess", "half-widths", "its distance from the box's centre"),
    Column("failure_time_fraction", "-", "a failed run's event time over t_f,ref"),
    Column("failure_distance", "state norm", "a failed run's distance to the goal where it stopped"),
)
_COLUMNS = {c.name: c for c in COLUMNS}


def case_table(rows: list[dict]) -> pd.DataFrame:
    """The per-trajectory table of ``rows`` (one dict per test start), in :data:`COLUMNS`' order; a row
    with other keys than the columns' is a :class:`ConfigError` naming the difference."""
    for row in rows:
        if row.keys() != _COLUMNS.keys():
            raise ConfigError(f"a per-trajectory row differs from metric_table.COLUMNS: missing "
                              f"{sorted(_COLUMNS.keys() - row.keys())}, unknown {sorted(row.keys() - _COLUMNS.keys())}")
    return pd.DataFrame(rows, columns=list(_COLUMNS))

#: how a metric reduces its column, and the unit it has then (``None``: the column's)
SUMMARIES = {"size": "test starts", "sum": "test starts", "rate": "fraction of test starts",
             "percent": "% of test starts", "median": None, "stats": None, "counts": "test starts"}


def column(name: str) -> Column:
    """The per-trajectory column ``name`` (a :class:`ConfigError` naming the known ones otherwise)."""
    if name not in _COLUMNS:
        raise ConfigError(f"unknown per-trajectory column {name!r}; known: {list(_COLUMNS)}")
    return _COLUMNS[name]


def distribution(values) -> dict:
    """``n``, mean, median, quartiles and extremes of the finite ``values`` (``None`` without any)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "mean": None, "median": None, "q25": None, "q75": None, "min": None, "max": None}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"n": int(v.size), "mean": float(v.mean()), "median": float(med), "q25": float(q25),
            "q75": float(q75), "min": float(v.min()), "max": float(v.max())}


@dataclass(frozen=True)
class Metric:
    """One number (or distribution) of a per-trajectory table: written under ``name`` (``label`` in
    report tables and on axes), reducing ``column`` by ``summary`` (a key of :data:`SUMMARIES`)."""

    name: str
    column: str
    summary: str
    description: str
    label: str = ""

    def __post_init__(self) -> None:
        column(self.column)
        if self.summary not in SUMMARIES:
            raise ConfigError(f"metric {self.name!r}: unknown summary {self.summary!r}; known: {list(SUMMARIES)}")

    @property
    def heading(self) -> str:
        return self.label or self.name

    @property
    def unit(self) -> str:
        return SUMMARIES[self.summary] or column(self.column).unit

    @property
    def higher_is_better(self) -> bool | None:
        return None if self.summary in ("size", "counts") else column(self.column).higher_is_better

    def value(self, table):
        """This metric of ``table`` (a DataFrame): an int (size, sum), a float (NaN without values), a dict."""
        n = len(table)
        if self.summary == "size":
            return n
        values = table[self.column]
        if self.summary == "sum":
            return int(values.sum())
        if self.summary in ("rate", "percent"):
            rate = int(values.sum()) / n if n else math.nan
            return 100.0 * rate if self.summary == "percent" else rate
        if self.summary == "median":
            v = values.to_numpy(dtype=np.float64)
            return float(np.nanmedian(v)) if (~np.isnan(v)).any() else math.nan
        if self.summary == "stats":
            return distribution(values.to_numpy(dtype=np.float64))
        return {str(k): int(v) for k, v in values.value_counts().items()}


def _median(name: str, label: str = "") -> Metric:
    return Metric(f"median_{name}", name, "median", f"median over the starts of {column(name).description}", label)


def _stats(name: str) -> Metric:
    return Metric(name, name, "stats", f"distribution over the starts of {column(name).description}")


N = Metric("n", "key", "size", "test starts evaluated")
SUCCESSES = Metric("successes", "success", "sum", "test starts that succeeded")
REACHED = Metric("reached", "reached", "sum", "test starts that reached the goal")
SUCCESS_RATE = Metric("success_rate", "success", "rate", "fraction of the test starts that succeeded")
EVENTS = Metric("events", "event", "counts", "test starts per event that ended the simulation")
MEDIAN_FINAL_DISTANCE = _median("final_distance", "median final distance")
_REPORT = (SUCCESSES, REACHED, MEDIAN_FINAL_DISTANCE, _median("end_time_ratio", "median end-time ratio"),
           _median("nmse", "median NMSE"), _median("cost_ratio", "median cost ratio"))

#: the metrics of each file or table, in its order
VIEWS = {
    "summary": (N, SUCCESSES, REACHED, SUCCESS_RATE,
                *map(_stats, ("final_distance", "end_time", "end_time_ratio", "nmse", "cost_ratio", "time_to_goal")),
                EVENTS),
    "report": _REPORT,
    "fig3": (N, *_REPORT, Metric("median_closest_distance", "final_distance", "median",
                                 "median over the starts of d, as Fig. 3 shows it", "median closest distance"),
             _median("end_time", "median end time [s]")),
    "curve": (N, Metric("success", "success", "percent", "test starts that succeeded", "successes"),
              Metric("reached", "reached", "percent", "test starts that reached the goal", "reached 1e-3"),
              MEDIAN_FINAL_DISTANCE),
    "validation": (Metric("success", "success", "rate", "fraction of the validation starts that succeeded"),
                   MEDIAN_FINAL_DISTANCE, N),
    "robustness": (N, SUCCESS_RATE, Metric("reached_rate", "reached", "rate", "fraction that reached the goal"),
                   _median("time_to_goal"), MEDIAN_FINAL_DISTANCE, EVENTS),
}
#: every metric of every view
METRICS = tuple(dict.fromkeys(m for v in VIEWS.values() for m in v))


def view(name: str) -> tuple[Metric, ...]:
    """The metrics of the view ``name`` (a key of :data:`VIEWS`), in its order."""
    if name not in VIEWS:
        raise ConfigError(f"unknown metric view {name!r}; known: {list(VIEWS)}")
    return VIEWS[name]


def values(name: str, table) -> dict:
    """``{metric name: value}`` of the view ``name`` on the per-trajectory ``table``, in the view's order."""
    return {m.name: m.value(table) for m in view(name)}
