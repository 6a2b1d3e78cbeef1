"""The paper's figures (matplotlib ``Figure`` objects, no pyplot state, no backend switch) from
per-trajectory tables, sized and lettered for a paper.

- :func:`plot_fig2`: successes per distance group (bars) and box plots of the final distance
  (eq. 13), the end-time ratio (eq. 14) and the NMSE (eq. 15) per group, one colour per policy;
- :func:`plot_fig3`: closest distance to the goal, Lagrange-cost ratio and time of closest
  approach (eq. 12), one box per policy;
- :func:`plot_joint_space`, :func:`plot_tip_path`, :func:`plot_failures`: a few rollouts against
  their references;
- :func:`plot_learning_curves`: success against the number of trajectories, median and range over
  seeds (:func:`curve_summary`), for one run's curve and a study's;
- :func:`compare_runs`: Fig. 2 and Fig. 3 for several result directories side by side.

Every function writes a PNG to ``path`` and a PDF (vector) beside it, and returns the PNG's
path.  Sizes follow a paper's columns (:data:`ONE_COLUMN` 3.5 in, :data:`TWO_COLUMN` 7 in) with
7-8 pt text, set per figure (a ``matplotlib.rc_context``; the process's rcParams are left alone).
Boxes: whiskers at 1.5 IQR, outliers as open circles, medians as black lines.  Log axes carry
at least three labelled ticks; values a log axis cannot show (<= 0, NaN) are counted in a
note on the panel, never dropped silently.
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure
from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

from torchtraj.errors import StoreError
from torchtraj.evaluation.metric_table import column as table_column
from torchtraj.evaluation.metric_table import view

__all__ = ["CURVE_METRICS", "ONE_COLUMN", "TWO_COLUMN", "compare_runs", "curve_summary", "paper_style", "plot_failures",
           "plot_fig2", "plot_fig3", "plot_joint_space", "plot_learning_curves", "plot_tip_path", "save_figure",
           "state_units"]

#: figure widths of a two-column paper [in]
ONE_COLUMN, TWO_COLUMN = 3.5, 7.0

_BOX = {"whis": 1.5, "showfliers": True, "patch_artist": True,
        "flierprops": {"marker": "o", "markerfacecolor": "none", "markersize": 3, "markeredgewidth": 0.6},
        "medianprops": {"color": "black", "linewidth": 1.2, "gid": "median"}}

#: the rcParams of a paper figure: 8 pt text, 7 pt ticks and legends, thin lines
_PAPER_RC = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7,
             "ytick.labelsize": 7, "legend.fontsize": 7, "figure.titlesize": 8, "figure.labelsize": 8,
             "lines.linewidth": 1.0, "axes.linewidth": 0.6, "xtick.major.width": 0.6, "ytick.major.width": 0.6,
             "pdf.fonttype": 42,
             "savefig.bbox": "tight", "savefig.pad_inches": 0.02}

def paper_style():
    """The rcParams context of the figures here (use around building *and* saving a figure)."""
    return matplotlib.rc_context(_PAPER_RC)


def save_figure(fig: Figure, path: Path | str, dpi: int = 300) -> Path:
    """Write ``fig`` as ``path`` (PNG, ``dpi``) and as a PDF beside it; returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    fonts = logging.getLogger("fontTools")  # its font subsetting for the PDF reports every step
    level = fonts.level
    fonts.setLevel(logging.ERROR)
    try:
        fig.savefig(path.with_suffix(".pdf"))
    finally:
        fonts.setLevel(level)
    return path


def state_units(system) -> list[str]:
    """The unit of each state component: ``system.state_units`` where declared, else the
    mechanical convention (positions in rad, velocities in rad/s) for a system with
    ``position_indices``/``velocity_indices``, else ``-``."""
    units = getattr(system, "state_units", None)
    if units is not None:
        return [str(u) for u in units]
    out = ["-"] * system.n_x
    for i in getattr(system, "position_indices", None) or ():
        out[i] = "rad"
    for i in getattr(system, "velocity_indices", None) or ():
        out[i] = "rad/s"
    return out


def _colours(n: int):
    return [matplotlib.colormaps["tab10"](i % 10) for i in range(n)]


def _group_order(tables: dict[str, pd.DataFrame]) -> list[str]:
    groups = pd.concat([t[["group", "distance"]] for t in tables.values()])
    order = groups.groupby("group")["distance"].mean().sort_values(kind="stable")
    return [str(g) for g in order.index]


def _shown(values: np.ndarray, log: bool) -> tuple[np.ndarray, int, int]:
    """The values a (log) axis can show, the number <= 0 (log axes only) and the number not finite."""
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    nonpositive = int((finite & (values <= 0)).sum()) if log else 0
    keep = finite & (values > 0) if log else finite
    return values[keep], nonpositive, int((~finite).sum())


def _note_hidden(ax, nonpositive: int, not_finite: int) -> None:
    """A note in the panel's lower left corner: how many values are not shown, and why."""
    parts = []
    if nonpositive:
        parts.append(f"{nonpositive} value{'s' if nonpositive != 1 else ''} <= 0")
    if not_finite:
        parts.append(f"{not_finite} NaN")
    if parts:
        ax.text(0.02, 0.02, " and ".join(parts) + " not shown", transform=ax.transAxes, fontsize=6,
                ha="left", va="bottom", color="0.3", gid="hidden-note")


def _log_axis(ax, values: list[np.ndarray]) -> None:
    """Log y axis with at least three labelled ticks: limits span at least one decade; labelled
    ticks at 1, 2, 5 times powers of ten up to two decades, 1 and 3 up to three, else powers of ten."""
    ax.set_yscale("log")
    data = np.concatenate([v for v in values if v.size] or [np.array([1.0])])
    data = data[np.isfinite(data) & (data > 0)]
    lo, hi = (float(data.min()), float(data.max())) if data.size else (0.1, 1.0)
    if hi / lo < 10.0:  # widen around the geometric centre to one decade
        centre = np.sqrt(lo * hi)
        lo, hi = centre / np.sqrt(10.0) / 1.2, centre * np.sqrt(10.0) * 1.2
    else:
        lo, hi = lo / 1.5, hi * 1.5
    ax.set_ylim(lo, hi)
    decades = np.log10(hi / lo)
    subs = (1.0, 2.0, 5.0) if decades <= 2 else (1.0, 3.0) if decades <= 3 else (1.0,)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, subs=subs, numticks=12))
    ax.yaxis.set_major_formatter(LogFormatterSciNotation(base=10.0, labelOnlyBase=False,
                                                         minor_thresholds=(np.inf, np.inf)))
    ax.yaxis.set_minor_locator(LogLocator(base=10.0, subs=np.arange(2, 10) * 1.0, numticks=12))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _colour_boxes(bp, colours) -> None:
    for patch, colour in zip(bp["boxes"], colours):
        patch.set_facecolor(colour)
        patch.set_alpha(0.6)
        patch.set_linewidth(0.6)


def _grouped_boxes(ax, tables, groups, column, log=False):
    labels, colours = list(tables), _colours(len(tables))
    width = 0.8 / len(labels)
    hidden = [0, 0]
    shown_all = []
    for j, table in enumerate(tables.values()):
        data, pos = [], []
        for i, g in enumerate(groups):
            v, nonpositive, not_finite = _shown(table.loc[table["group"].astype(str) == g, column], log)
            hidden[0] += nonpositive
            hidden[1] += not_finite
            shown_all.append(v)
            data.append(v if v.size else np.array([np.nan]))
            pos.append(i + (j - (len(labels) - 1) / 2) * width)
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, **_BOX)
        _colour_boxes(bp, [colours[j]] * len(data))
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(groups, rotation=45, ha="right", rotation_mode="anchor")
    ax.set_xlim(-0.5, len(groups) - 0.5)
    if log:
        _log_axis(ax, shown_all)
    _note_hidden(ax, *hidden)


#: x label of the per-group panels
_GROUP_AXIS = "start distance from $x_0$ (group)"


def plot_fig2(tables: dict[str, pd.DataFrame], path: Path | str, width: float = TWO_COLUMN) -> Path:
    """The paper's Fig. 2, one row of four panels: successes per distance group (bars) and box
    plots per group of the final distance (eq. 13), the end-time ratio (eq. 14) and the NMSE
    (eq. 15), one colour per policy (``tables``: label -> per-trajectory table).  ``width`` in
    inches (:data:`TWO_COLUMN` by default).  Writes ``path`` (PNG) and its PDF."""
    groups = _group_order(tables)
    labels, colours = list(tables), _colours(len(tables))
    with paper_style():
        fig = Figure(figsize=(width, 0.36 * width), layout="constrained")
        axes = fig.subplots(1, 4)
        bar_width = 0.8 / len(labels)
        for j, (label, table) in enumerate(tables.items()):
            counts = [int(table.loc[table["group"].astype(str) == g, "success"].sum()) for g in groups]
            pos = np.arange(len(groups)) + (j - (len(labels) - 1) / 2) * bar_width
            axes[0].bar(pos, counts, width=bar_width, color=colours[j], label=label)
        axes[0].set_xticks(range(len(groups)))
        axes[0].set_xticklabels(groups, rotation=45, ha="right", rotation_mode="anchor")
        axes[0].set_ylabel("successes [test starts]")
        largest = max(int((t["group"].astype(str) == g).sum()) for t in tables.values() for g in groups)
        axes[0].set_ylim(0, max(1, largest) * 1.05)  # the top is the largest group's size
        axes[0].yaxis.get_major_locator().set_params(integer=True)
        axes[0].set_title("successes per group")
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center", ncol=min(len(labels), 5),
                   frameon=False)
        for ax, column, log in ((axes[1], "final_distance", True), (axes[2], "end_time_ratio", False),
                                (axes[3], "nmse", True)):
            _grouped_boxes(ax, tables, groups, column, log)
            ax.set_title(table_column(column).title)
            ax.set_ylabel(table_column(column).axis)
        fig.supxlabel(_GROUP_AXIS)
        return save_figure(fig, path)


def plot_fig3(tables: dict[str, pd.DataFrame], path: Path | str, width: float = TWO_COLUMN) -> Path:
    """The paper's Fig. 3, one row of three panels: closest distance to the goal (eq. 13), ratio of
    the simulated to the optimal Lagrange cost and time of closest approach (eq. 12), one box per
    policy.  ``width`` in inches.  Writes ``path`` (PNG) and its PDF."""
    labels = list(tables)
    colours = _colours(len(labels))
    with paper_style():
        fig = Figure(figsize=(width, 0.36 * width), layout="constrained")
        axes = fig.subplots(1, 3)
        for ax, column, title, log in (
                (axes[0], "final_distance", "closest distance to the goal", True),
                (axes[1], "cost_ratio", table_column("cost_ratio").title, False),
                (axes[2], "end_time", table_column("end_time").title, False)):
            data, hidden, shown_all = [], [0, 0], []
            for table in tables.values():
                v, nonpositive, not_finite = _shown(table[column], log)
                hidden[0] += nonpositive
                hidden[1] += not_finite
                shown_all.append(v)
                data.append(v if v.size else np.array([np.nan]))
            bp = ax.boxplot(data, **_BOX)
            _colour_boxes(bp, colours)
            ax.set_xticks(range(1, len(labels) + 1))
            ax.set_xticklabels(labels, rotation=20)
            ax.set_title(title)
            ax.set_ylabel(table_column(column).axis)
            ax.set_xlabel("policy")
            if log:
                _log_axis(ax, shown_all)
            _note_hidden(ax, *hidden)
        return save_figure(fig, path)


def _legend_below(fig, axes_flat, ncol: int) -> None:
    handles, labels = axes_flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, frameon=False)


def plot_joint_space(rollouts: list[dict], system, path: Path | str, width: float = TWO_COLUMN) -> Path:
    """Each state component over time (rad, rad/s for a robot: :func:`state_units`): closed-loop
    rollouts (solid) against their optimal references (dashed), one colour per start.  Each
    rollout: ``key``, ``event``, ``t (n,)``, ``x (n, n_x)``, ``t_ref (m,)``, ``x_ref (m, n_x)``."""
    n_x = system.n_x
    names = list(getattr(system, "state_names", [f"x{i}" for i in range(n_x)]))
    units = state_units(system)
    cols = 3 if n_x % 3 == 0 else 2
    rows = int(np.ceil(n_x / cols))
    colours = _colours(len(rollouts))
    with paper_style():
        fig = Figure(figsize=(width, 1.6 * rows + 0.6), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
        for k, ro in enumerate(rollouts):
            for i in range(n_x):
                ax = axes.flat[i]
                ax.plot(ro["t"], ro["x"][:, i], color=colours[k], lw=1.0, label=f"{ro['key']} ({ro['event']})")
                ax.plot(ro["t_ref"], ro["x_ref"][:, i], color=colours[k], lw=0.8, ls="--")
        for i in range(n_x):
            axes.flat[i].set_title(names[i])
            axes.flat[i].set_ylabel(f"{names[i]} [{units[i]}]")
            if i >= n_x - cols:
                axes.flat[i].set_xlabel("time t [s]")
        for ax in list(axes.flat)[n_x:]:
            ax.axis("off")
        _legend_below(fig, list(axes.flat), ncol=min(3, max(1, len(rollouts))))
        fig.suptitle("closed loop (solid) vs optimal reference (dashed)")
        return save_figure(fig, path)


def plot_failures(failures: list[dict], system, path: Path | str, widening: float = 0.05,
                  width: float = TWO_COLUMN) -> Path:
    """Failed rollouts (solid) against their optimal references (dashed), time in units of the
    reference's ``t_f``; one panel per state component, velocities in the second row, with the
    state bound (grey) and the widened bound whose crossing ended the run (red, dotted)."""
    n_x = system.n_x
    names = list(getattr(system, "state_names", [f"x{i}" for i in range(n_x)]))
    units = state_units(system)
    cols = n_x // 2 if n_x % 2 == 0 else n_x
    rows = int(np.ceil(n_x / cols))
    colours = _colours(len(failures))
    box = system.state_box
    with paper_style():
        fig = Figure(figsize=(width, 1.6 * rows + 0.7), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
        for k, ro in enumerate(failures):
            t_f = float(ro["t_ref"][-1])
            for i in range(n_x):
                ax = axes.flat[i]
                label = f"{ro['key']} (left: {ro.get('left_component', '')})" if i == 0 else None
                ax.plot(ro["t"] / t_f, ro["x"][:, i], color=colours[k], lw=1.0, label=label)
                ax.plot(ro["t_ref"] / t_f, ro["x_ref"][:, i], color=colours[k], lw=0.8, ls="--")
        for i in range(n_x):
            ax = axes.flat[i]
            half = 0.5 * (box.upper[i] - box.lower[i])
            for bound in (box.lower[i], box.upper[i]):
                ax.axhline(bound, color="0.6", lw=0.6)
            for bound in (box.lower[i] - widening * half, box.upper[i] + widening * half):
                ax.axhline(bound, color="tab:red", lw=0.6, ls=":")
            ax.set_title(names[i])
            ax.set_ylabel(f"{names[i]} [{units[i]}]")
            if i >= n_x - cols:
                ax.set_xlabel(r"time / $t_{f,ref}$ [-]")
        for ax in list(axes.flat)[n_x:]:
            ax.axis("off")
        _legend_below(fig, list(axes.flat), ncol=min(3, max(1, len(failures))))
        fig.suptitle("failed rollouts (solid) vs optimal references (dashed); red: widened state box")
        return save_figure(fig, path)


def plot_tip_path(rollouts: list[dict], system, path: Path | str, width: float = ONE_COLUMN) -> Path:
    """Cartesian tip paths through the kinematic chain (``system.end_effector``), 3-D, in m."""
    colours = _colours(len(rollouts))
    with paper_style():
        fig = Figure(figsize=(width, 0.95 * width), layout="constrained")
        ax = fig.add_subplot(projection="3d")
        for k, ro in enumerate(rollouts):
            sim = system.end_effector(torch.as_tensor(ro["x"], dtype=torch.float64)).numpy()
            ref = system.end_effector(torch.as_tensor(ro["x_ref"], dtype=torch.float64)).numpy()
            ax.plot(*sim.T, color=colours[k], lw=1.0, label=ro["key"])
            ax.plot(*ref.T, color=colours[k], lw=0.8, ls="--")
            ax.scatter(*sim[0], color=colours[k], marker="o", s=8)
        goal = system.end_effector(torch.as_tensor(system.point_to_point().x_goal, dtype=torch.float64)).numpy()
        ax.scatter(*goal, color="k", marker="*", s=40, label="goal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.tick_params(labelsize=6)
        ax.legend(loc="upper left", fontsize=6, frameon=False)
        ax.set_title("tip path: closed loop (solid) vs optimal (dashed)")
        return save_figure(fig, path)


# --- learning curves: success against the number of trajectories (one run's, a study's) ---------------
#: what a curve can show: its column in the curve table -> axis label (the curve view's percentages)
CURVE_METRICS = {m.name: f"{m.heading} [{m.unit}]" for m in view("curve") if m.summary == "percent"}


def curve_summary(table: pd.DataFrame, metric: str = "success") -> pd.DataFrame:
    """Per (approximator, scenario, budget): seeds, median, min, max, mean and std of ``metric``."""
    grouped = table.groupby(["approximator", "scenario", "budget"], sort=True)[metric]
    out = grouped.agg(seeds="count", median="median", min="min", max="max", mean="mean", std="std")
    return out.reset_index()


def plot_learning_curves(table: pd.DataFrame, path: Path | str, metric: str = "success",
                         title: str | None = None) -> Path:
    """One panel per approximator: ``metric`` against the number of trajectories, one line per
    scenario (median over seeds, the band spans min to max over seeds).  PNG and PDF."""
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


def compare_runs(result_dirs: list[Path], out_dir: Path = Path("evaluation/compare"),
                 labels: list[str] | None = None) -> list[Path]:
    """Fig. 2 and Fig. 3 for several evaluation directories (each with ``per_trajectory.csv``).

    ``labels`` default to the directory names.  Returns the written figure paths (PNG; a PDF
    beside each).
    """
    dirs = [Path(d) for d in result_dirs]
    if not dirs:
        raise StoreError("compare_runs needs at least one result directory")
    labels = list(labels) if labels else [d.name for d in dirs]
    if len(labels) != len(dirs):
        raise StoreError(f"{len(labels)} labels for {len(dirs)} result directories")
    tables = {}
    for label, d in zip(labels, dirs):
        csv = d / "per_trajectory.csv"
        if not csv.is_file():
            raise StoreError(f"{csv}: missing; run `torchtraj evaluate` into {d} first")
        tables[label] = pd.read_csv(csv)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [plot_fig2(tables, out / "fig2_compare.png"), plot_fig3(tables, out / "fig3_compare.png")]
