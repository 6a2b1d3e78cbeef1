"""Plots of one optimal trajectory: states, controls and co-states over time (Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchtraj.ocp.trajectory import Trajectory


def plot_trajectory(traj: Trajectory, path: str | Path | None = None, state_names=None,
                    control_names=None, n: int = 400):
    """Three panels (states, controls, co-states) of ``traj``, interpolated on ``n`` times;
    grid points are marked.  Saves to ``path`` when given; returns the figure."""
    import matplotlib.pyplot as plt  # the caller's backend (a notebook's inline one, Agg headless)

    t = np.linspace(0.0, traj.final_time, n)
    state_names = state_names or [f"x{i}" for i in range(traj.n_x)]
    control_names = control_names or [f"u{i}" for i in range(traj.n_u)]
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    panels = ((traj.state_at(t), traj.x, state_names, "state"),
              (traj.control_at(t), traj.u, control_names, "control"),
              (traj.costate_at(t), traj.costate, [f"lambda_{s}" for s in state_names], "co-state"))
    for ax, (curve, grid, names, label) in zip(axes, panels):
        for j, name in enumerate(names):
            line, = ax.plot(t, curve[:, j], label=name)
            ax.plot(traj.t, grid[:, j], ".", color=line.get_color(), markersize=3)
        ax.set_ylabel(label)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{traj.method}: cost {traj.cost:.6f}, t_f {traj.final_time:.4f} s ({traj.status})")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
