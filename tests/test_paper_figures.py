"""Every figure function renders on small data, fit for a paper: words for titles, axis labels with
units, black medians, text legible at column width, at least three labelled ticks on log axes,
values a log axis cannot show counted on the panel, and a PDF beside every PNG."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from torchtraj.evaluation import plots
from torchtraj.study.curves import plot_learning_curves
from torchtraj.systems import DoubleIntegrator, ManutecR3

_UNIT = re.compile(r"\[[^\]]+\]")


@pytest.fixture()
def capture(monkeypatch):
    """The figures the plot functions save (matplotlib ``Figure`` objects), in order."""
    saved: list[Figure] = []
    original = plots.save_figure

    def spy(fig, path, dpi=300):
        saved.append(fig)
        return original(fig, path, dpi)

    monkeypatch.setattr(plots, "save_figure", spy)
    return saved


def _table(seed: int, groups=("d0.05", "d0.1", "d0.3")) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for g in groups:
        for _ in range(8):
            rows.append({"group": g, "distance": float(g[1:]), "success": bool(rng.random() < 0.7),
                         "final_distance": float(10 ** rng.uniform(-6, -1)),
                         "end_time_ratio": float(rng.uniform(0.8, 1.5)), "nmse": float(10 ** rng.uniform(-4, -2)),
                         "cost_ratio": float(rng.uniform(0.9, 2.0)), "end_time": float(rng.uniform(0.0, 0.6))})
    table = pd.DataFrame(rows)
    table.loc[0, "final_distance"] = 0.0  # a log axis cannot show these: they must be reported
    table.loc[1, "nmse"] = np.nan
    return table


def _texts(fig: Figure) -> list[str]:
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text") and hasattr(a, "get_fontsize"))]


def _check_paper_figure(fig: Figure, path, min_axes: int) -> None:
    assert path.is_file() and path.stat().st_size > 5_000
    assert path.with_suffix(".pdf").is_file() and path.with_suffix(".pdf").read_bytes()[:5] == b"%PDF-"
    width, _ = fig.get_size_inches()
    assert width <= plots.TWO_COLUMN + 1e-9
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
    assert len(axes) >= min_axes
    for ax in axes:
        assert ax.get_title() and not re.search(r"\(\d+\)", ax.get_title())  # words, no equation numbers
        assert _UNIT.search(ax.get_ylabel()), f"y label without unit: {ax.get_ylabel()!r}"
        if ax.get_yscale() == "log":
            lo, hi = ax.get_ylim()
            labelled = [t for t, lab in zip(ax.yaxis.get_majorticklocs(), ax.yaxis.get_ticklabels())
                        if lo <= t <= hi and lab.get_text()]
            assert len(labelled) >= 3, f"{ax.get_title()}: {len(labelled)} labelled ticks"
    for text in fig.findobj(lambda a: hasattr(a, "get_fontsize") and hasattr(a, "get_text")):
        if text.get_text().strip() and text.get_visible():
            assert 5.5 <= text.get_fontsize() <= 9, (text.get_text(), text.get_fontsize())


def test_fig2_and_fig3(tmp_path, capture):
    tables = {"GP": _table(0), "MC dropout": _table(1)}
    path = plots.plot_fig2(tables, tmp_path / "fig2.png")
    fig2 = capture[-1]
    _check_paper_figure(fig2, path, 4)
    titles = [ax.get_title() for ax in fig2.axes]
    assert titles == ["successes per group", "final distance to the goal", "end-time ratio", "tracking error (NMSE)"]
    assert fig2.get_supxlabel() == "start distance from $x_0$ (group)"
    assert [t.get_text() for t in fig2.legends[0].get_texts()] == ["GP", "MC dropout"]
    assert [ax.get_yscale() for ax in fig2.axes] == ["linear", "log", "linear", "log"]
    # the paper's layout: bars for each policy and group, one box per policy and group
    assert len(fig2.axes[0].patches) == 2 * 3
    for ax in fig2.axes[1:]:
        medians = [ln for ln in ax.lines if ln.get_gid() == "median"]
        assert len(medians) == 2 * 3 and {ln.get_color() for ln in medians} == {"black"}  # one per box
    notes = {ax.get_title(): [t.get_text() for t in ax.texts if t.get_gid() == "hidden-note"] for ax in fig2.axes}
    assert notes["final distance to the goal"] == ["2 values <= 0 not shown"]
    assert notes["tracking error (NMSE)"] == ["2 NaN not shown"]
    assert notes["end-time ratio"] == []

    path = plots.plot_fig3(tables, tmp_path / "fig3.png", width=plots.ONE_COLUMN * 2)
    fig3 = capture[-1]
    _check_paper_figure(fig3, path, 3)
    assert [ax.get_title() for ax in fig3.axes] == ["closest distance to the goal",
                                                    "Lagrange cost, simulated / optimal", "time of closest approach"]
    assert fig3.axes[2].get_ylabel().endswith("[s]")
    assert not any("end time in simulation" in t for t in _texts(fig3))
    assert [len([ln for ln in ax.lines if ln.get_gid() == "median"]) for ax in fig3.axes] == [2, 2, 2]


def test_log_axis_of_a_narrow_range_keeps_three_ticks(tmp_path, capture):
    table = _table(2)
    table["final_distance"] = np.linspace(2e-4, 3e-4, len(table))  # less than one decade
    plots.plot_fig3({"GP": table}, tmp_path / "fig3.png")
    _check_paper_figure(capture[-1], tmp_path / "fig3.png", 3)


def _rollouts(system, n=2):
    rng = np.random.default_rng(0)
    goal = system.point_to_point().x_goal
    out = []
    for k in range(n):
        t = np.linspace(0.0, 1.0, 30)
        start = goal + 0.1 * rng.standard_normal(system.n_x)
        x = start + (goal - start) * t[:, None]
        out.append({"key": f"r{k}", "event": "reached_goal", "t": t, "x": x, "t_ref": t, "x_ref": x + 0.01,
                    "left_component": system.state_names[0]})
    return out


@pytest.mark.parametrize("system", [ManutecR3(), DoubleIntegrator()], ids=["manutec_r3", "double_integrator"])
def test_rollout_figures(tmp_path, capture, system):
    rollouts = _rollouts(system)
    path = plots.plot_joint_space(rollouts, system, tmp_path / "joint.png")
    fig = capture[-1]
    _check_paper_figure(fig, path, system.n_x)
    units = {ax.get_ylabel().split("[")[1].rstrip("]") for ax in fig.axes if ax.axison}
    assert units == set(system.state_units)
    assert sum(len(ax.lines) for ax in fig.axes) == 2 * len(rollouts) * system.n_x
    assert any(ax.get_xlabel() == "time t [s]" for ax in fig.axes)

    path = plots.plot_failures(rollouts, system, tmp_path / "failures.png")
    fig = capture[-1]
    _check_paper_figure(fig, path, system.n_x)
    assert {ax.get_ylabel().split("[")[1].rstrip("]") for ax in fig.axes if ax.axison} == set(system.state_units)


def test_tip_path(tmp_path, capture):
    system = ManutecR3()
    path = plots.plot_tip_path(_rollouts(system, 3), system, tmp_path / "tip.png")
    fig = capture[-1]
    assert path.with_suffix(".pdf").is_file()
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x [m]", "y [m]", "z [m]")
    assert len(ax.lines) == 2 * 3 and fig.get_size_inches()[0] == plots.ONE_COLUMN


def test_learning_curves(tmp_path, capture):
    rows = [{"scenario": s, "approximator": "ExactGP", "seed": seed, "budget": b, "success": 10.0 * b / 3 + seed,
             "reached": 5.0, "median_final_distance": 1e-3} for s in ("full", "noSens") for seed in (0, 1)
            for b in (5, 10, 20)]
    path = plot_learning_curves(pd.DataFrame(rows), tmp_path / "curves.png")
    fig = capture[-1]
    _check_paper_figure(fig, path, 1)
    assert fig.axes[0].get_xlabel() == "trajectories in the training set"
    assert len(fig.axes[0].lines) == 2


def test_rc_params_untouched(tmp_path):
    import matplotlib

    before = dict(matplotlib.rcParams)
    plots.plot_fig3({"GP": _table(0)}, tmp_path / "fig3.png")
    assert dict(matplotlib.rcParams) == before


def _geometry(fig: Figure) -> tuple[int, int]:
    return fig.axes[0].get_subplotspec().get_gridspec().get_geometry()


@pytest.mark.parametrize("system", [ManutecR3(), DoubleIntegrator()], ids=["manutec_r3", "double_integrator"])
def test_rollout_figures_draw_each_rollout_its_reference_and_the_bounds(tmp_path, capture, system):
    """The data behind the lines: time in units of the reference's t_f (here 2 s), one colour per
    rollout for its run and its reference, the state box and its widened bound per panel."""
    rollouts = _rollouts(system)
    for ro in rollouts:
        ro["t"], ro["t_ref"] = 2.0 * ro["t"], 2.0 * ro["t_ref"]
    colours = plots._colours(len(rollouts))
    plots.plot_failures(rollouts, system, tmp_path / "failures.png", widening=0.1)
    fig = capture[-1]
    assert _geometry(fig) == ((2, 3) if system.n_x == 6 else (2, 1))  # velocities in the second row
    box = system.state_box
    for i, ax in enumerate(fig.axes[:system.n_x]):
        runs = [ln for ln in ax.lines if ln.get_linestyle() == "-" and len(ln.get_xdata()) > 2]
        refs = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
        for k, ro in enumerate(rollouts):
            np.testing.assert_allclose(runs[k].get_xdata(), ro["t"] / 2.0)
            np.testing.assert_allclose(runs[k].get_ydata(), ro["x"][:, i])
            np.testing.assert_allclose(refs[k].get_xdata(), ro["t_ref"] / 2.0)
            np.testing.assert_allclose(refs[k].get_ydata(), ro["x_ref"][:, i])
            assert runs[k].get_color() == refs[k].get_color() == colours[k]
        half = 0.5 * (box.upper[i] - box.lower[i])
        red = sorted(ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == ":" and ln.get_color() == "tab:red")
        np.testing.assert_allclose(red, [box.lower[i] - 0.1 * half, box.upper[i] + 0.1 * half])
    name = system.state_names[0]
    assert [ln.get_label() for ln in fig.axes[0].lines[:4:2]] == [f"r0 (left: {name})", f"r1 (left: {name})"]

    plots.plot_joint_space(rollouts, system, tmp_path / "joint.png")
    fig = capture[-1]
    assert _geometry(fig) == ((2, 3) if system.n_x == 6 else (1, 2))
    for i, ax in enumerate(fig.axes[:system.n_x]):
        for k, ro in enumerate(rollouts):
            run, ref = ax.lines[2 * k], ax.lines[2 * k + 1]
            np.testing.assert_allclose(run.get_xdata(), ro["t"])
            np.testing.assert_allclose(ref.get_ydata(), ro["x_ref"][:, i])
            assert run.get_color() == ref.get_color() == colours[k] and ref.get_linestyle() == "--"


def test_tip_path_labels_and_colours_each_rollout(tmp_path, capture):
    system = ManutecR3()
    rollouts = _rollouts(system, 3)
    plots.plot_tip_path(rollouts, system, tmp_path / "tip.png")
    fig = capture[-1]
    ax = fig.axes[0]
    colours = plots._colours(3)
    width, height = fig.get_size_inches()
    assert height == pytest.approx(0.95 * width)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["r0", "r1", "r2", "goal"]
    for k in range(3):
        run, ref = ax.lines[2 * k], ax.lines[2 * k + 1]
        assert run.get_color() == ref.get_color() == colours[k] and ref.get_linestyle() == "--"
        assert run.get_linewidth() == 1.0
    goal = ax.collections[-1]
    assert goal.get_sizes().tolist() == [40.0] and [c.get_sizes().tolist() for c in ax.collections[:3]] == [[8.0]] * 3


def test_state_units_fall_back_to_the_mechanical_convention():
    class Bare(DoubleIntegrator):
        state_units = None

    class Anonymous(Bare):
        position_indices = velocity_indices = None

    assert plots.state_units(Bare()) == ["rad", "rad/s"]
    assert plots.state_units(Anonymous()) == ["-", "-"]
    assert plots.state_units(ManutecR3()) == list(ManutecR3().state_units)


def test_the_note_counts_what_a_log_axis_cannot_show(tmp_path, capture):
    table = _table(3)
    table.loc[2, "final_distance"] = np.nan  # beside row 0's 0.0
    plots.plot_fig3({"GP": table}, tmp_path / "fig3.png")
    notes = [t.get_text() for t in capture[-1].axes[0].texts if t.get_gid() == "hidden-note"]
    assert notes == ["1 value <= 0 and 1 NaN not shown"]
    plots.plot_fig3({"GP": _table(0), "MC dropout": _table(1)}, tmp_path / "fig3.png")
    notes = [t.get_text() for t in capture[-1].axes[0].texts if t.get_gid() == "hidden-note"]
    assert notes == ["2 values <= 0 not shown"]  # summed over the policies


def test_a_figure_is_saved_into_new_directories(tmp_path):
    fig = Figure()
    fig.add_subplot().plot([0.0, 1.0])
    path = plots.save_figure(fig, tmp_path / "new" / "deeper" / "fig.png")
    assert path.is_file() and path.with_suffix(".pdf").is_file()
