"""Evaluation run: metrics against closed forms, table/summary/figures from a stored test set."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.linalg
import torch
from scipy.integrate import quad
from scipy.optimize import brentq

from tests.figures import bar_heights, box_count, saved_figures, tick_labels  # noqa: F401 (fixture)
from torchtraj.errors import ConfigError, StoreError
from torchtraj.evaluation import ReferenceCase, compare_runs, evaluate, evaluate_cases, load_testset, resolve_policy
from torchtraj.evaluation import metrics as M
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.simulation import Handover, LearnedPolicy, LinearFeedback, SwitchedPolicy, simulate
from torchtraj.systems import DoubleIntegrator, ManutecR3, ops
from torchtraj.systems.manutec_r3 import GEAR

PAPER_HANDOVER = Handover.from_dict(Path(__file__).resolve().parents[1] / "configs/handover/manutec_r3_paper.yaml")

K_DI = np.array([[1.0, 2.0]])  # u = -(p + 2 v): double pole at -1, |u| <= 0.8 from the starts below
A_DI = np.array([[0.0, 1.0], [-1.0, -2.0]])
T_REF = 4.0


def flow(x0, t):
    """expm(A_DI t) x0 in closed form (critically damped)."""
    return np.exp(-t) * np.array([[1 + t, t], [-t, 1 - t]]) @ x0


def test_closed_form_flow():
    assert np.allclose(flow(np.array([0.3, -0.7]), 1.7), scipy.linalg.expm(A_DI * 1.7) @ [0.3, -0.7])


def di_reference(x0, n=2001) -> Trajectory:
    """The closed loop itself as 'optimal' reference on [0, 4] (so NMSE is ~0)."""
    t = np.linspace(0.0, T_REF, n)
    x = np.stack([flow(x0, s) for s in t])
    u = -x @ K_DI.T
    lagrange = quad(lambda s: 0.1 * (K_DI @ flow(x0, s))[0] ** 2, 0.0, T_REF, epsabs=1e-13)[0]
    return Trajectory(t=t, x=x, u=u, costate=np.zeros_like(x), x_start=np.asarray(x0), final_time=T_REF,
                      cost=T_REF + lagrange, success=True, status="closed form", lagrange_cost=lagrange)


def di_cases():
    return [ReferenceCase("a", di_reference(np.array([0.8, 0.0])), "g1", 0.8),
            ReferenceCase("b", di_reference(np.array([0.0, 0.4])), "g1", 0.4),
            ReferenceCase("c", di_reference(np.array([4.9, 2.9])), "g2", 5.7)]  # saturates and leaves the box


def test_metrics_of_a_policy_that_reproduces_its_references():
    system = DoubleIntegrator()
    policy = LinearFeedback(K_DI, [0.0, 0.0], [0.0], control_box=system.control_box)
    table, rollouts = evaluate_cases(policy, di_cases(), system, keep_rollouts=2, progress=False)
    assert list(table["key"]) == ["a", "b", "c"]
    for key, x0 in (("a", np.array([0.8, 0.0])), ("b", np.array([0.0, 0.4]))):
        row = table.set_index("key").loc[key]
        t_goal = brentq(lambda t, x0=x0: np.linalg.norm(flow(x0, t)) - 1e-3, 1.0, 3 * T_REF)
        assert row["event"] == "reached_goal" and bool(row["success"]) and bool(row["reached"])
        assert row["end_time"] == pytest.approx(t_goal, abs=1e-6)
        assert row["time_to_goal"] == pytest.approx(t_goal, abs=1e-6)
        assert row["final_distance"] == pytest.approx(1e-3, abs=1e-9)
        assert row["end_time_ratio"] == pytest.approx(t_goal / T_REF, abs=1e-6)
        assert row["nmse"] < 1e-10
        sim_cost = quad(lambda s, x0=x0: 0.1 * (K_DI @ flow(x0, s))[0] ** 2, 0.0, t_goal, epsabs=1e-13)[0]
        ref_cost = quad(lambda s, x0=x0: 0.1 * (K_DI @ flow(x0, s))[0] ** 2, 0.0, T_REF, epsabs=1e-13)[0]
        assert row["cost_sim"] == pytest.approx(sim_cost, rel=1e-7)
        assert row["cost_ratio"] == pytest.approx(sim_cost / ref_cost, rel=1e-7)
        assert math.isnan(row["handover_time"])
    c = table.set_index("key").loc["c"]
    assert c["event"] == "left_box" and not c["success"] and not c["reached"]
    assert c["nmse"] > 1e-3 and c["end_time"] <= c["event_time"]
    assert len(rollouts) == 2 and rollouts[0]["x"].shape[1] == 2
    assert rollouts[0]["t"][-1] == pytest.approx(table["event_time"][0])


def test_evaluate_writes_table_summary_and_figures(tmp_path, monkeypatch, saved_figures):  # noqa: F811
    store = TrajectoryStore(tmp_path / "testset")
    for case in di_cases():
        store.write(case.key, case.trajectory, meta={"group": case.group, "distance": case.distance})
    store.write("failed", Trajectory.failed([1.0, 1.0], 1, "Infeasible_Problem_Detected"))
    (tmp_path / "di_policy.py").write_text(
        "from torchtraj.simulation import LinearFeedback\n"
        "from torchtraj.systems import DoubleIntegrator\n"
        "def make():\n"
        "    return LinearFeedback([[1.0, 2.0]], [0.0, 0.0], [0.0], DoubleIntegrator().control_box)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "eval"
    summary = evaluate("di_policy:make", tmp_path / "testset", out, system="double_integrator",
                       n_plot=2, progress=False)
    table = pd.read_csv(out / "per_trajectory.csv")
    assert list(table["key"]) == ["a", "b", "c"]  # the failed reference solve is skipped
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["overall"]["successes"] == summary["overall"]["successes"] == 2
    assert on_disk["groups"]["g1"]["successes"] == 2 and on_disk["groups"]["g2"]["successes"] == 0
    assert on_disk["groups"]["g2"]["events"] == {"left_box": 1}
    assert on_disk["settings"]["n_cases"] == 3
    for name in ("fig2_evaluation.png", "fig3_evaluation.png", "trajectories_joint_space.png"):
        assert (out / name).is_file()
    # Fig. 2: successes per group (2 of 2 in g1, 0 of 1 in g2), one box per group in each metric panel
    bars, *panels = saved_figures["fig2_evaluation.png"].axes[:4]
    assert bar_heights(bars) == [2, 0] and tick_labels(bars) == ["g1", "g2"]
    assert bars.get_ylabel() == "successes [test starts]" and bars.get_ylim() == pytest.approx((0, 2 * 1.05))
    assert [ax.get_title() for ax in panels] == ["final distance to the goal", "end-time ratio",
                                                 "tracking error (NMSE)"]
    assert [box_count(ax) for ax in panels] == [2, 2, 2] and all(tick_labels(ax) == ["g1", "g2"] for ax in panels)
    # Fig. 3: one box per policy, labelled by the output folder
    fig3 = saved_figures["fig3_evaluation.png"].axes
    assert [box_count(ax) for ax in fig3] == [1, 1, 1] and all(tick_labels(ax) == ["eval"] for ax in fig3)
    assert fig3[2].get_title() == "time of closest approach" and fig3[2].get_ylabel() == r"$t'_{sim}$ [s]"
    # the rollouts: per state a solid closed loop (up to its event) and a dashed reference (up to t_f,ref)
    joint = saved_figures["trajectories_joint_space.png"].axes
    assert [ax.get_title() for ax in joint] == ["p", "v"] and joint[-1].get_xlabel() == "time t [s]"
    for i, ax in enumerate(joint):
        solid = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
        dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        assert len(solid) == len(dashed) == 2
        for k in range(2):  # rollouts of cases a and b
            assert solid[k].get_xdata()[-1] == pytest.approx(table["event_time"][k])
            np.testing.assert_allclose(solid[k].get_ydata()[0], di_cases()[k].trajectory.x[0, i])
            assert dashed[k].get_xdata()[-1] == pytest.approx(T_REF)
    assert not (out / "tip_path_cartesian.png").exists()  # no kinematic chain for the double integrator
    # a second run side by side (Fig. 3 comparison)
    evaluate("di_policy:make", tmp_path / "testset", tmp_path / "eval_rk4", system="double_integrator",
             method="rk4", step_size=5e-3, n_plot=0, progress=False)
    paths = compare_runs([out, tmp_path / "eval_rk4"], tmp_path / "compare", labels=["dopri5", "rk4"])
    assert all(p.is_file() for p in paths)
    bars = saved_figures["fig2_compare.png"].axes[0]
    assert bar_heights(bars) == [2, 0, 2, 0]  # per policy, per group
    legend = bars.get_legend() or saved_figures["fig2_compare.png"].legends[0]  # on the axes or below them
    assert [t.get_text() for t in legend.get_texts()] == ["dopri5", "rk4"]
    assert all(tick_labels(ax) == ["dopri5", "rk4"] and box_count(ax) == 2
               for ax in saved_figures["fig3_compare.png"].axes)
    rk4 = pd.read_csv(tmp_path / "eval_rk4" / "per_trajectory.csv")
    assert np.allclose(rk4["end_time"], table["end_time"], atol=1e-4)


class _GravityPD:
    """Stand-in approximator: gravity compensation plus a joint PD law, a slow, damped approach."""

    def __init__(self, system, kp=300.0, kd=300.0):
        self.system, self.kp, self.kd = system, kp, kd

    def predict_mean(self, x):
        q, qd = x[:, :3], x[:, 3:]
        g = torch.stack(self.system.gravity_terms(list(q.unbind(-1)), ops.TORCH), -1)
        tau = g - self.kp * (q - torch.as_tensor(self.system.x_goal[:3]).to(x)) - self.kd * qd
        return tau / torch.tensor(GEAR).to(x)


def _near_goal_cases(system, policy, n=2):
    """Stand-in references: the stand-in's own rollouts from rest, 0.3 rad from the goal."""
    rng = np.random.default_rng(5)
    d = rng.normal(size=(n, 6))
    d[:, 3:] = 0.0
    d[:, 1] = np.abs(d[:, 1])  # q2 of the goal lies near its bound: move away from it
    x0 = system.x_goal + 0.3 * d / np.linalg.norm(d, axis=1, keepdims=True)
    grid = torch.linspace(0, 1.5, 301, dtype=torch.float64)
    ref = simulate(system, policy, torch.tensor(x0), 1.5, grid, rtol=1e-6, atol=1e-7)
    cases = []
    for b in range(n):
        x, u = ref.x[b].numpy(), ref.u[b].numpy()
        lagrange = float(np.trapezoid(1e-3 * (u ** 2).sum(-1), grid.numpy()))
        traj = Trajectory(t=grid.numpy(), x=x, u=u, costate=np.zeros_like(x), x_start=x0[b], final_time=1.5,
                          cost=1.5 + lagrange, success=True, status="stand-in", lagrange_cost=lagrange)
        cases.append(ReferenceCase(f"m{b}", traj, "d0.3", 0.3))
    return cases


def test_handover_on_the_manutec_r3(tmp_path, saved_figures):  # noqa: F811
    system = ManutecR3()
    approx = _GravityPD(system)
    cases = _near_goal_cases(system, LearnedPolicy(approx, system.control_box))
    policy = resolve_policy(approx, system, handover=True, handover_settings=PAPER_HANDOVER)
    assert isinstance(policy, SwitchedPolicy) and isinstance(policy.learned, LearnedPolicy)
    opts = {"handover": True, "rtol": 1e-6, "atol": 1e-7, "n_grid": 201, "progress": False}
    table, _ = evaluate_cases(policy, cases, system, **opts)
    # the PI transient from the c_in ball: row 0 overshoots ||x - x_goal|| = 0.6, row 1 settles
    assert list(table["event"]) == ["left_pi_region", "reached_goal"]
    assert list(table["success"]) == [False, True] and list(table["reached"]) == [False, True]
    assert bool((table["handover_time"] > 0).all())
    assert table["time_to_goal"][1] > table["handover_time"][1] and table["time_to_goal"][1] < 10.0
    assert table["event_time"][0] - table["handover_time"][0] < 0.2
    # measuring the exit by the joint distance keeps row 0 in the PI region until the goal
    policy = resolve_policy(approx, system, handover=True, handover_settings=PAPER_HANDOVER, exit_distance="joints")
    table, rollouts = evaluate_cases(policy, cases, system, keep_rollouts=2, **opts)
    assert list(table["event"]) == ["reached_goal"] * 2
    from torchtraj.evaluation import plots

    assert plots.plot_tip_path(rollouts, system, tmp_path / "tip.png").is_file()
    ax = saved_figures["tip.png"].axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x [m]", "y [m]", "z [m]")
    lines = ax.get_lines()
    assert len(lines) == 4  # per rollout: closed loop (solid) and reference (dashed)
    tip_goal = system.end_effector(torch.as_tensor(system.x_goal)[None]).numpy()[0]
    for solid in lines[::2]:
        x, y, z = solid.get_data_3d()
        assert np.linalg.norm(np.array([x[-1], y[-1], z[-1]]) - tip_goal) < 1e-2  # both runs end at the goal


def test_optimal_manutec_r3_references(tmp_path, saved_figures):  # noqa: F811
    """Two real optimal references (direct collocation + IPOPT) through the whole pipeline."""
    from torchtraj.ocp import DirectCollocation

    system = ManutecR3()
    solver = DirectCollocation(system, system.point_to_point(), method="hermite_simpson", intervals=30)
    store = TrajectoryStore(tmp_path / "testset")
    for i, dx in enumerate(([0.05, 0, 0, 0, 0, 0], [0, 0.05, 0, 0, 0, 0])):
        traj = solver.solve(system.x0 + np.array(dx))
        assert traj.success
        store.write(f"ref-{i}", traj, meta={"group": "d0.05", "distance": 0.05})
    summary = evaluate(_GravityPD(system), tmp_path / "testset", tmp_path / "eval", system=system, rtol=1e-6, atol=1e-7,
                       n_grid=301, n_plot=2, progress=False)
    table = pd.read_csv(tmp_path / "eval" / "per_trajectory.csv")
    refs = store.load_all()
    assert np.allclose(table["cost_ref"], [r.lagrange_cost for r in refs])
    assert np.allclose(table["t_f_ref"], [r.final_time for r in refs])
    # the slow stand-in runs to the horizon 3 t_f without reaching the goal
    assert list(table["event"]) == ["horizon", "horizon"]
    assert bool((table["end_time"] <= 3 * table["t_f_ref"] + 1e-12).all())
    assert bool((table["nmse"] > 0).all()) and bool(np.isfinite(table["cost_ratio"]).all())
    assert summary["groups"]["d0.05"]["n"] == 2
    bars = saved_figures["fig2_evaluation.png"].axes[0]
    assert bar_heights(bars) == [0] and tick_labels(bars) == ["d0.05"]  # no success within 3 t_f
    joint = saved_figures["trajectories_joint_space.png"].axes
    assert len(joint) == 6 and [ax.get_title() for ax in joint] == list(system.state_names)
    assert all(len(ax.get_lines()) == 4 for ax in joint)
    assert len(saved_figures["tip_path_cartesian.png"].axes[0].get_lines()) == 4


def test_policy_and_testset_errors(tmp_path):
    system = DoubleIntegrator()
    with pytest.raises(ConfigError, match="entry point"):
        resolve_policy("not_an_entry_point", system)
    with pytest.raises(ConfigError, match="cannot import"):
        resolve_policy("no_such_module_xyz:make", system)
    with pytest.raises(ConfigError, match="no attribute"):
        resolve_policy("torchtraj.simulation:NoSuchThing", system)
    with pytest.raises(ConfigError, match="cannot make a policy"):
        resolve_policy(object(), system)
    with pytest.raises(StoreError, match="not a trajectory store"):
        load_testset(tmp_path)
    with pytest.raises(StoreError, match="no successful"):
        load_testset([Trajectory.failed([0.0, 0.0], 1, "failed")])


def test_failure_analysis_names_the_component_the_time_and_the_distance_of_a_box_exit():
    """Case c: u = -1 (saturated) from (4.9, 2.9), so p(t) = 4.9 + 2.9 t - t^2 / 2 crosses the
    widened bound 5 * 1.05 = 5.25 at t = 2.9 - sqrt(2.9^2 - 0.7), with v = 2.9 - t."""
    system = DoubleIntegrator()
    policy = LinearFeedback(K_DI, [0.0, 0.0], [0.0], control_box=system.control_box)
    failures: list = []
    table, _ = evaluate_cases(policy, di_cases(), system, progress=False, keep_failures=3, failures=failures)
    row = table.set_index("key").loc["c"]
    t_exit = 2.9 - math.sqrt(2.9 ** 2 - 0.7)
    assert row["left_component"] == "p"
    assert row["left_excess"] == pytest.approx(1.05, abs=1e-9)
    assert row["failure_time_fraction"] == pytest.approx(t_exit / T_REF, abs=1e-7)
    assert row["failure_distance"] == pytest.approx(math.hypot(5.25, 2.9 - t_exit), abs=1e-6)
    ok = table.set_index("key").loc["a"]
    assert ok["left_component"] == "" and math.isnan(ok["failure_time_fraction"])
    assert [f["key"] for f in failures] == ["c"] and failures[0]["left_component"] == "p"


def test_batches_equal_one_run_and_the_row_bookkeeping():
    system = DoubleIntegrator()
    policy = LinearFeedback(K_DI, [0.0, 0.0], [0.0], control_box=system.control_box)
    seen, failures = [], []
    table, rollouts = evaluate_cases(policy, di_cases(), system, batch_size=2, keep_rollouts=3, keep_failures=1,
                                     failures=failures, on_batch=lambda t: seen.append(len(t)), progress=False)
    one, _ = evaluate_cases(policy, di_cases(), system, batch_size=1, progress=False)
    assert seen == [2, 3]  # on_batch gets the table so far after every batch
    numeric = ["event_time", "end_time", "final_distance", "nmse", "cost_sim", "cost_ref", "n_steps"]
    pd.testing.assert_frame_equal(table[numeric], one[numeric], rtol=1e-12)
    assert list(table["event"]) == list(one["event"]) == ["reached_goal", "reached_goal", "left_box"]
    # the case's own data, copied into its row
    assert list(table["group"]) == ["g1", "g1", "g2"] and list(table["distance"]) == [0.8, 0.4, 5.7]
    assert list(table["t_f_ref"]) == [T_REF] * 3
    assert list(table["n_steps"] > 10) == [True, True, False] and bool((table["n_rejected"] >= 0).all())
    # keep_rollouts: the first three (all), keep_failures: only the one failure ("c")
    assert [r["key"] for r in rollouts] == ["a", "b", "c"] and [f["key"] for f in failures] == ["c"]
    assert failures[0]["event"] == "left_box" and failures[0]["t"][-1] == pytest.approx(table["event_time"][2])
    assert rollouts[2]["u"].shape[1] == 1 and np.allclose(rollouts[0]["x_ref"], di_cases()[0].trajectory.x)
    # the smallest settings allowed, and the ones below them
    small, _ = evaluate_cases(policy, di_cases()[:1], system, n_grid=2, nmse_points=3, batch_size=1, progress=False)
    assert small["event"][0] == "reached_goal"
    for bad in ({"n_grid": 1}, {"nmse_points": 2}, {"batch_size": 0}):
        with pytest.raises(ConfigError, match="^need n_grid >= 2"):
            evaluate_cases(policy, di_cases()[:1], system, progress=False, **bad)
    free_goal = dataclasses.replace(system.point_to_point(), x_goal=np.array([0.0, np.nan]))
    with pytest.raises(ConfigError, match="^evaluation needs a fully specified goal"):
        evaluate_cases(policy, di_cases()[:1], system, free_goal, progress=False)


def test_defaults_horizons_grids_and_the_state_held_after_an_early_event():
    """The defaults the loop's validation relies on (horizon 3 t_f,ref, or 10 s with the hand-over;
    1001 output points; NMSE on 100 points) and eq. 15 after an early box exit (state held)."""
    system = DoubleIntegrator()
    still = LinearFeedback(np.zeros((1, 2)), [0.0, 0.0], [0.0], control_box=system.control_box)  # u = 0
    case = di_cases()[:1]  # from (0.8, 0): with u = 0 the state never moves
    failures = []
    table, rollouts = evaluate_cases(still, case, system, keep_rollouts=1, failures=failures, progress=False)
    assert table["event"][0] == "horizon" and table["event_time"][0] == pytest.approx(3 * T_REF, rel=1e-12)
    assert len(rollouts[0]["t"]) == 1001 + 1 and failures == []  # the grid, then the event point
    np.testing.assert_allclose(rollouts[0]["t"][:-1], np.linspace(0.0, 3 * T_REF, 1001), rtol=0, atol=1e-12)
    table, kept = evaluate_cases(still, case, system, handover=True, progress=False)
    assert table["event_time"][0] == pytest.approx(10.0, rel=1e-12) and kept == []  # no rollouts by default
    table, _ = evaluate_cases(still, case, system, handover=True, handover_horizon=0.05, method="rk4",
                              progress=False)
    assert table["n_steps"][0] == 50  # rk4's default step of 1e-3 s
    # another closed loop than the reference's, u = -(p + 3 v): eq. 15 on 100 points over [0, t_f,ref]
    slow = LinearFeedback(np.array([[1.0, 3.0]]), [0.0, 0.0], [0.0], control_box=system.control_box)
    table, _ = evaluate_cases(slow, case, system, progress=False)
    grid = np.linspace(0.0, T_REF, 100)
    A = np.array([[0.0, 1.0], [-1.0, -3.0]])
    x_sim = np.stack([scipy.linalg.expm(A * s) @ [0.8, 0.0] for s in grid])
    x_ref = np.stack([flow(np.array([0.8, 0.0]), s) for s in grid])
    assert table["nmse"][0] == pytest.approx(M.nmse(x_sim, x_ref), rel=1e-6)
    # an early box exit: after the event the state is held at its last value on the common grid
    dropped = []
    table, rollouts = evaluate_cases(slow, di_cases()[2:], system, keep_rollouts=1, failures=dropped, progress=False)
    t_exit = table["event_time"][0]
    assert table["event"][0] == "left_box" and 0.1 < t_exit < T_REF
    assert dropped == []  # failures are kept only on request (keep_failures)
    # the same simulation (the evaluation's output grid: 1001 points over 3 t_f,ref and the 100 common ones)
    both = np.concatenate([np.linspace(0.0, 3 * T_REF, 1001), grid])
    order = np.argsort(both, kind="stable")
    res = simulate(system, slow, torch.tensor([[4.9, 2.9]], dtype=torch.float64), torch.tensor([3 * T_REF]),
                   torch.tensor(both[order][None]),
                   box_widening=0.05, rtol=1e-8, atol=1e-9, goal=np.zeros(2), reach_tol=1e-3, stop_at_goal=True,
                   running_cost=system.point_to_point().running_cost)  # the evaluation's settings
    held = res.x[0].numpy()[np.argsort(order, kind="stable")][1001:]
    last = int(np.nonzero(np.isfinite(held).all(-1))[0][-1])
    assert 0 < last < 99
    held[last + 1:] = held[last]
    x_ref = di_cases()[2].trajectory.state_at(grid)
    assert table["nmse"][0] == pytest.approx(M.nmse(held, x_ref), rel=1e-9)


def _line_case(t_f: float) -> ReferenceCase:
    """A reference moving at v = 1.5 from p = -1 (u = 0) for ``t_f`` seconds."""
    t = np.linspace(0.0, t_f, 201)
    x = np.stack([-1.0 + 1.5 * t, np.full_like(t, 1.5)], -1)
    traj = Trajectory(t=t, x=x, u=np.zeros((201, 1)), costate=np.zeros_like(x), x_start=x[0], final_time=t_f,
                      cost=t_f, success=True, status="by hand", lagrange_cost=0.0)
    return ReferenceCase("line", traj, "g", 1.0)


def test_closest_approach_between_step_ends_thresholds_and_the_goal_offset():
    system = DoubleIntegrator()
    still = LinearFeedback(np.zeros((1, 2)), [0.0, 0.0], [0.0], control_box=system.control_box)  # u = 0
    moving_goal = dataclasses.replace(system.point_to_point(), x_goal=np.array([0.0, 1.5]))
    # u = 0 from (-1, 1.5): the state passes the goal (0, 1.5) at t = 2/3 inside one long, exact
    # Dormand-Prince step; the output grid (every 1 ms) sees it within 0.01, so the run reached the
    # goal ball of 0.01 although no step end (no event) did
    table, _ = evaluate_cases(still, [_line_case(1.0)], system, moving_goal, reach_tol=0.01, n_grid=3001,
                              progress=False)
    row = table.iloc[0]
    assert row["event"] == "horizon" and row["final_distance"] < 1.5e-3
    assert row["end_time"] == pytest.approx(2 / 3, abs=1e-3)
    assert bool(row["reached"]) and bool(row["success"])
    # a coarser grid (452 points) whose closest point is 0.0022 away: inside 0.01, outside the default 1e-3
    table, _ = evaluate_cases(still, [_line_case(1.0)], system, moving_goal, reach_tol=0.01, n_grid=452,
                              progress=False)
    assert 1e-3 < table["final_distance"][0] < 0.01 and bool(table["reached"][0])
    # the same run leaving the box at p = 5.25 (t = 6.25 / 1.5): the failure's distance is to the goal
    table, _ = evaluate_cases(still, [_line_case(3.0)], system, moving_goal, progress=False)
    row = table.iloc[0]
    assert row["event"] == "left_box" and row["event_time"] == pytest.approx(6.25 / 1.5, abs=1e-6)
    assert row["failure_distance"] == pytest.approx(5.25, abs=1e-6) and row["left_component"] == "p"
    assert not row["success"] and not row["reached"]
    table, _ = evaluate_cases(still, [_line_case(3.0)], system, moving_goal, box_widening=0.0, progress=False)
    assert table["event_time"][0] == pytest.approx(6.0 / 1.5, abs=1e-6)  # the unwidened box: p = 5
    # c_succ and reach_tol are the evaluation's, not the defaults: a start 0.8 from the goal that never moves
    table, _ = evaluate_cases(still, di_cases()[:1], system, c_succ=1.0, progress=False)
    assert bool(table["success"][0]) and math.isnan(table["failure_distance"][0])
    policy = LinearFeedback(K_DI, [0.0, 0.0], [0.0], control_box=system.control_box)
    table, _ = evaluate_cases(policy, di_cases()[:1], system, reach_tol=0.25, progress=False)
    x0 = np.array([0.8, 0.0])
    t_hit = brentq(lambda t: np.linalg.norm(flow(x0, t)) - 0.25, 0.1, T_REF)
    assert table["event"][0] == "reached_goal" and table["event_time"][0] == pytest.approx(t_hit, abs=1e-7)
    cost = quad(lambda s: 0.1 * (K_DI @ flow(x0, s))[0] ** 2, 0.0, t_hit, epsabs=1e-13)[0]
    assert table["cost_sim"][0] == pytest.approx(cost, rel=1e-7)  # the running cost up to the event point
    # rk4's step size is the evaluation's
    table, _ = evaluate_cases(still, di_cases()[:1], system, handover=True, handover_horizon=0.05, method="rk4",
                              step_size=0.01, progress=False)
    assert table["n_steps"][0] == 5
