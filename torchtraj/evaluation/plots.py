"""The paper's figures (matplotlib ``Figure`` objects, no pyplot state, no backend switch) from
per-trajectory tables.

- :func:`plot_fig2`: successes per distance group (bars) and box plots of eqs. 13-15
  per group (whiskers at 1.5 IQR, outliers as circles), one colour per policy;
- :func:`plot_fig3`: closest distance, Lagrange-cost ratio and end time, one box per policy;
- :func:`plot_joint_space`, :func:`plot_tip_path`: a few rollouts against their references;
- :func:`compare_runs`: Fig. 2 and Fig. 3 for several result directories side by side.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure

from torchtraj.errors import StoreError

__all__ = ["compare_runs", "plot_failures", "plot_fig2", "plot_fig3", "plot_joint_space", "plot_tip_path"]

_BOX = {"whis": 1.5, "showfliers": True, "flierprops": {"marker": "o", "markerfacecolor": "none"}}


def _colours(n: int):
    return [matplotlib.colormaps["tab10"](i % 10) for i in range(n)]


def _group_order(tables: dict[str, pd.DataFrame]) -> list[str]:
    groups = pd.concat([t[["group", "distance"]] for t in tables.values()])
    order = groups.groupby("group")["distance"].mean().sort_values(kind="stable")
    return [str(g) for g in order.index]


def _grouped_boxes(ax, tables, groups, column, log=False):
    labels, colours = list(tables), _colours(len(tables))
    width = 0.8 / len(labels)
    for j, table in enumerate(tables.values()):
        data, pos = [], []
        for i, g in enumerate(groups):
            v = table.loc[table["group"].astype(str) == g, column].to_numpy(dtype=float)
            v = v[np.isfinite(v) & ((v > 0) if log else True)]
            data.append(v if v.size else np.array([np.nan]))
            pos.append(i + (j - (len(labels) - 1) / 2) * width)
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, **_BOX)
        for patch in bp["boxes"]:
            patch.set_facecolor(colours[j])
            patch.set_alpha(0.6)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(groups, rotation=30)
    if log:
        ax.set_yscale("log")


def plot_fig2(tables: dict[str, pd.DataFrame], path: Path | str) -> Path:
    """Fig. 2: successes per distance group (bars) and box plots of eqs. 13, 14, 15 per group."""
    groups = _group_order(tables)
    labels, colours = list(tables), _colours(len(tables))
    fig = Figure(figsize=(18, 4.5))
    axes = fig.subplots(1, 4)
    width = 0.8 / len(labels)
    for j, (label, table) in enumerate(tables.items()):
        counts = [int(table.loc[table["group"].astype(str) == g, "success"].sum()) for g in groups]
        pos = np.arange(len(groups)) + (j - (len(labels) - 1) / 2) * width
        axes[0].bar(pos, counts, width=width, color=colours[j], label=label)
    axes[0].set_xticks(range(len(groups)))
    axes[0].set_xticklabels(groups, rotation=30)
    axes[0].set_ylabel("successes")
    largest = max(int((t["group"].astype(str) == g).sum()) for t in tables.values() for g in groups)
    axes[0].set_ylim(0, max(1, largest) * 1.05)  # the top is the largest group's size
    axes[0].yaxis.get_major_locator().set_params(integer=True)
    axes[0].set_title("successes per distance group")
    axes[0].legend(fontsize=8)
    for ax, column, title, log in ((axes[1], "final_distance", "final distance (13)", True),
                                   (axes[2], "end_time_ratio", "end-time ratio (14)", False),
                                   (axes[3], "nmse", "NMSE (15)", True)):
        _grouped_boxes(ax, tables, groups, column, log)
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_fig3(tables: dict[str, pd.DataFrame], path: Path | str) -> Path:
    """Fig. 3: closest distance to the goal, Lagrange-cost ratio and end time, one box per policy."""
    labels = list(tables)
    colours = _colours(len(labels))
    fig = Figure(figsize=(14, 4.5))
    axes = fig.subplots(1, 3)
    for ax, column, title, log in ((axes[0], "final_distance", "closest distance to the goal", True),
                                   (axes[1], "cost_ratio", "Lagrange cost, simulated / optimal", False),
                                   (axes[2], "end_time", "end time in simulation [s]", False)):
        data = []
        for table in tables.values():
            v = table[column].to_numpy(dtype=float)
            v = v[np.isfinite(v) & ((v > 0) if log else True)]
            data.append(v if v.size else np.array([np.nan]))
        bp = ax.boxplot(data, patch_artist=True, **_BOX)
        for patch, c in zip(bp["boxes"], colours):
            patch.set_facecolor(c)
            patch.set_alpha(0.6)
        ax.set_xticks(range(1, len(labels) + 1))
        ax.set_xticklabels(labels, rotation=20)
        ax.set_title(title)
        if log:
            ax.set_yscale("log")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_joint_space(rollouts: list[dict], system, path: Path | str) -> Path:
    """Each state component over time: rollouts (solid) against references (dashed)."""
    n_x = system.n_x
    names = getattr(system, "state_names", [f"x{i}" for i in range(n_x)])
    cols = 3 if n_x % 3 == 0 else 2
    rows = int(np.ceil(n_x / cols))
    fig = Figure(figsize=(4.5 * cols, 3 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    colours = _colours(len(rollouts))
    for k, ro in enumerate(rollouts):
        for i in range(n_x):
            ax = axes.flat[i]
            ax.plot(ro["t"], ro["x"][:, i], color=colours[k], lw=1.2, label=f"{ro['key']} ({ro['event']})")
            ax.plot(ro["t_ref"], ro["x_ref"][:, i], color=colours[k], lw=1.0, ls="--")
    for i in range(n_x):
        axes.flat[i].set_title(names[i])
        axes.flat[i].set_xlabel("t [s]")
    for ax in list(axes.flat)[n_x:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("closed loop (solid) vs optimal reference (dashed)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_failures(failures: list[dict], system, path: Path | str, widening: float = 0.05) -> Path:
    """Failed rollouts (solid) against their optimal references (dashed), time in units of the
    reference's ``t_f``; one panel per state component, velocities in the second row, with the
    state bound (grey) and the widened bound whose crossing ended the run (red, dotted)."""
    n_x = system.n_x
    names = list(getattr(system, "state_names", [f"x{i}" for i in range(n_x)]))
    cols = n_x // 2 if n_x % 2 == 0 else n_x
    rows = int(np.ceil(n_x / cols))
    fig = Figure(figsize=(2.6 * cols, 2.2 * rows))
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    colours = _colours(len(failures))
    box = system.state_box
    for k, ro in enumerate(failures):
        t_f = float(ro["t_ref"][-1])
        for i in range(n_x):
            ax = axes.flat[i]
            label = f"{ro['key']} (left: {ro.get('left_component', '')})" if i == 0 else None
            ax.plot(ro["t"] / t_f, ro["x"][:, i], color=colours[k], lw=1.2, label=label)
            ax.plot(ro["t_ref"] / t_f, ro["x_ref"][:, i], color=colours[k], lw=1.0, ls="--")
    for i in range(n_x):
        ax = axes.flat[i]
        half = 0.5 * (box.upper[i] - box.lower[i])
        for bound in (box.lower[i], box.upper[i]):
            ax.axhline(bound, color="0.6", lw=0.8)
        for bound in (box.lower[i] - widening * half, box.upper[i] + widening * half):
            ax.axhline(bound, color="tab:red", lw=0.8, ls=":")
        unit = "rad/s" if i >= n_x // 2 and n_x % 2 == 0 else "rad"
        ax.set_title(names[i], fontsize=9)
        ax.set_ylabel(f"{names[i]} [{unit}]", fontsize=8)
        if i >= n_x - cols:
            ax.set_xlabel("t / t_f,ref", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n_x:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("failed rollouts (solid) vs optimal references (dashed); red: widened state box", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=150)
    fig.savefig(path.with_suffix(".pdf"))
    return path


def plot_tip_path(rollouts: list[dict], system, path: Path | str) -> Path:
    """Cartesian tip paths through the kinematic chain (``system.end_effector``), 3-D."""
    fig = Figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    colours = _colours(len(rollouts))
    for k, ro in enumerate(rollouts):
        sim = system.end_effector(torch.as_tensor(ro["x"], dtype=torch.float64)).numpy()
        ref = system.end_effector(torch.as_tensor(ro["x_ref"], dtype=torch.float64)).numpy()
        ax.plot(*sim.T, color=colours[k], lw=1.2, label=ro["key"])
        ax.plot(*ref.T, color=colours[k], lw=1.0, ls="--")
        ax.scatter(*sim[0], color=colours[k], marker="o", s=12)
    goal = system.end_effector(torch.as_tensor(system.point_to_point().x_goal, dtype=torch.float64)).numpy()
    ax.scatter(*goal, color="k", marker="*", s=80, label="goal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(fontsize=7)
    ax.set_title("tip path: closed loop (solid) vs optimal (dashed)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def compare_runs(result_dirs: list[Path], out_dir: Path = Path("evaluation/compare"),
                 labels: list[str] | None = None) -> list[Path]:
    """Fig. 2 and Fig. 3 for several evaluation directories (each with ``per_trajectory.csv``).

    ``labels`` default to the directory names.  Returns the written figure paths.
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
