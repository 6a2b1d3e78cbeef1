"""The evaluation's plumbing on small double-integrator cases: test-set loading, policy
resolution and ``evaluate``'s settings, files and figures.

``evaluate`` must simulate exactly what :func:`evaluate_cases` simulates with the same arguments:
each test compares the two tables and first checks that every argument it passes changes the
table, so that an argument lost on the way fails it.  Figures are recorded, not rendered
(``drawn_figures``), which keeps these tests fast enough for the mutation runs.
"""

from __future__ import annotations

import io
import json
import math
import sys

import numpy as np
import pandas as pd
import pytest
import torch

from tests.figures import drawn_figures, tick_labels  # noqa: F401 (fixture)
from tests.test_evaluation import flow  # the closed loop of u = -(p + 2 v), in closed form
from torchtraj.errors import ConfigError, StoreError
from torchtraj.evaluation import ReferenceCase, evaluate, evaluate_cases, load_testset, resolve_policy
from torchtraj.evaluation.resolve import ResolvedPolicy, resolve
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.policy import TrainedPolicy
from torchtraj.simulation import Handover, LearnedPolicy, LinearFeedback, SwitchedPolicy
from torchtraj.systems import DoubleIntegrator, system_spec

T_REF = 4.0


def reference(x0, n=101, settings=None) -> Trajectory:
    t = np.linspace(0.0, T_REF, n)
    x = np.stack([flow(np.asarray(x0, float), s) for s in t])
    u = -(x[:, :1] + 2 * x[:, 1:])
    lagrange = float(np.trapezoid(0.1 * u[:, 0] ** 2, t))
    return Trajectory(t=t, x=x, u=u, costate=np.zeros_like(x), x_start=np.asarray(x0, float), final_time=T_REF,
                      cost=T_REF + lagrange, success=True, status="closed form", lagrange_cost=lagrange,
                      settings=dict(settings or {}))


def policy() -> LinearFeedback:
    return LinearFeedback([[1.0, 2.0]], [0.0, 0.0], [0.0], DoubleIntegrator().control_box)


CASES = [("a", [0.8, 0.0], "g1", 0.8), ("b", [0.0, 0.4], "g1", 0.4), ("c", [4.9, 2.9], "g2", 5.7)]  # c leaves the box


@pytest.fixture
def store(tmp_path) -> TrajectoryStore:
    store = TrajectoryStore(tmp_path / "testset")
    for key, x0, group, distance in CASES:
        store.write(key, reference(x0), meta={"group": group, "distance": distance})
    return store


# ---------------------------------------------------------------------------------------------- test sets
def test_load_testset_groups_and_distances_from_meta_then_settings_then_defaults(tmp_path):
    store = TrajectoryStore(tmp_path / "s")
    store.write("a", reference([0.8, 0.0], settings={"group": "ignored", "distance": 9.0}),
                meta={"group": 3, "distance": "0.5"})
    store.write("b", reference([0.0, 0.4], settings={"group": "from_settings", "distance": 0.4}))
    store.write("c", reference([0.1, 0.1]))
    store.write("d_failed", Trajectory.failed([1.0, 0.0], 1, "Infeasible_Problem_Detected"))
    store.write("c2_two_points", reference([0.3, 0.0], n=2))  # the fewest a reference can have
    one = reference([0.2, 0.0], n=2)
    store.write("e_one_point", Trajectory(**{**one.__dict__, "t": one.t[:1], "x": one.x[:1], "u": one.u[:1],
                                              "costate": one.costate[:1]}))
    class Plain:  # a store-like object without per-key metadata
        def load_all(self):
            raise AssertionError("not used")

        def keys(self):
            return store.keys()

        def read(self, key):
            return store.read(key)

    for source in (tmp_path / "s", str(tmp_path / "s"), store, Plain()):
        cases = load_testset(source)
        assert [c.key for c in cases] == ["a", "b", "c", "c2_two_points"]  # failed and one-point ones dropped
        groups = ["3", "from_settings", "all", "all"] if not isinstance(source, Plain) else \
            ["ignored", "from_settings", "all", "all"]
        assert [c.group for c in cases] == groups
        if isinstance(source, Plain):
            continue
        assert cases[0].distance == 0.5 and cases[1].distance == 0.4 and math.isnan(cases[2].distance)
        assert all(isinstance(c.distance, float) for c in cases)
        np.testing.assert_array_equal(cases[1].trajectory.x, reference([0.0, 0.4]).x)


def test_load_testset_from_memory_keeps_cases_and_names_trajectories_by_position():
    given = ReferenceCase("mine", reference([0.8, 0.0]), "near", 0.8)
    cases = load_testset([reference([0.1, 0.0], settings={"group": "s"}), given,
                          Trajectory.failed([1.0, 0.0], 1, "failed"), reference([0.0, 0.3])])
    assert [(c.key, c.group) for c in cases] == [("traj-0000", "s"), ("mine", "near"), ("traj-0003", "all")]
    assert cases[1].distance == 0.8 and cases[1].trajectory is given.trajectory
    with pytest.raises(ConfigError, match="test set item 1 is a dict, not a Trajectory"):
        load_testset([reference([0.1, 0.0]), {"t": [0.0]}])
    with pytest.raises(StoreError, match="no successful reference"):
        load_testset([Trajectory.failed([1.0, 0.0], 1, "failed")])
    with pytest.raises(StoreError, match="no successful reference"):
        load_testset([])


# ---------------------------------------------------------------------------------------------- resolution
class _Approx:
    """A stand-in approximator (``predict_mean``) that is also callable: it must not be taken for a factory."""

    def predict_mean(self, x):
        return -(x[:, :1] + 2 * x[:, 1:])

    def __call__(self, *args):
        raise AssertionError("an approximator is not a factory")


def _entry_module(tmp_path, monkeypatch):
    (tmp_path / "entry_mod.py").write_text(
        "import types\n"
        "from tests.test_glue_evaluation_run import policy, _Approx\n"
        "POLICY = policy()\n"
        "APPROX = _Approx()\n"
        "from torchtraj.policy import TrainedPolicy\n"
        "from torchtraj.systems import DoubleIntegrator\n"
        "TRAINED = TrainedPolicy(APPROX, DoubleIntegrator(), DoubleIntegrator().point_to_point())\n"
        "calls = []\n"
        "def make():\n"
        "    calls.append(1)\n"
        "    return POLICY\n"
        "NS = types.SimpleNamespace(inner=types.SimpleNamespace(make=make))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(sys.modules, "entry_mod", None)  # so that the fresh module is removed after the test
    del sys.modules["entry_mod"]
    import importlib

    return importlib.import_module("entry_mod")


def test_entry_points_call_factories_only(tmp_path, monkeypatch):
    mod = _entry_module(tmp_path, monkeypatch)
    system = DoubleIntegrator()
    assert resolve_policy("entry_mod:POLICY", system) is mod.POLICY and mod.calls == []
    assert resolve_policy("entry_mod:make", system) is mod.POLICY and mod.calls == [1]
    assert resolve_policy("entry_mod:NS.inner.make", system) is mod.POLICY and mod.calls == [1, 1]
    learned = resolve_policy("entry_mod:APPROX", system)
    assert isinstance(learned, LearnedPolicy) and learned.approximator is mod.APPROX
    trained = resolve_policy("entry_mod:TRAINED")  # callable, but a trained policy: not a factory either
    assert isinstance(trained, LearnedPolicy) and trained.approximator is mod.APPROX
    resolved = resolve("entry_mod:make", system)
    assert resolved.source == "entry_mod:make" and resolved.handover is None
    with pytest.raises(ConfigError, match="entry_mod.*has no attribute 'NS.missing'"):
        resolve_policy("entry_mod:NS.missing", system)
    for bad in ("entry_mod:", ":make", str(tmp_path)):  # a directory without run.json is no run
        with pytest.raises(ConfigError, match="expected a run directory or an entry point"):
            resolve_policy(bad, system)


def test_a_policy_resolves_with_the_systems_problem_and_an_optional_handover(tmp_path):
    system, p = DoubleIntegrator(), policy()
    plain = resolve(p, system)
    assert isinstance(plain, ResolvedPolicy) and plain.closed_loop is p and plain.handover is None
    assert plain.system is system and plain.source == "LinearFeedback"
    assert plain.problem.to_dict() == system.point_to_point().to_dict()
    assert resolve(p, "double_integrator").system.config() == system.config()  # an alias is built
    moved = resolve(p, system, problem={"x_goal": [0.5, 0.0]}, handover=True, handover_settings={"c_in": 0.1},
                    c_out=0.5, c_in=None)
    closed = moved.closed_loop
    assert isinstance(closed, SwitchedPolicy) and closed.learned is p
    assert (closed.c_in, closed.c_out, closed.on_exit, closed.exit_distance) == (0.1, 0.5, "fail", "state")
    assert closed.pi.x_goal.tolist() == [0.5, 0.0] and moved.problem.x_goal.tolist() == [0.5, 0.0]
    held = resolve(p, system, problem={"u_goal": [0.3]}, handover=True).closed_loop
    assert held.pi.u_goal.tolist() == [0.3]  # the PI controller is designed at the problem's goal control
    assert moved.handover.to_dict() == Handover(c_in=0.1, c_out=0.5, joint_indices=[0]).to_dict()
    defaults = resolve(p, system, handover=True)  # c_in 3 % of the position half-width, c_out 4x
    assert (defaults.closed_loop.c_in, defaults.closed_loop.c_out) == pytest.approx((0.15, 0.6))
    assert (defaults.handover.c_in, defaults.handover.c_out) == pytest.approx((0.15, 0.6))  # recorded as built
    assert defaults.handover.joint_indices == [0]
    (tmp_path / "h.yaml").write_text("c_in: 0.2\nexit_distance: joints\non_exit: switch_back\n")
    from_file = resolve(p, system, handover=True, handover_settings=tmp_path / "h.yaml", c_out=0.9).closed_loop
    assert (from_file.c_in, from_file.c_out, from_file.exit_distance, from_file.on_exit) == \
        (0.2, 0.9, "joints", "switch_back")
    assert resolve(p, system, handover=False, handover_settings={"c_in": 0.1}).closed_loop is p
    short = resolve_policy(p, system, True, problem={"x_goal": [0.5, 0.0]}, handover_settings={"c_in": 0.1},
                           c_out=0.5)  # resolve_policy passes everything on
    assert short.pi.x_goal.tolist() == [0.5, 0.0] and (short.c_in, short.c_out) == (0.1, 0.5)
    switched = Handover().build(system, p)
    again = resolve(switched, system, handover=True, c_in=0.05)
    assert again.closed_loop is switched and again.handover is None  # already switched: kept as given


def test_an_approximator_needs_the_system_and_becomes_the_clipped_learned_policy():
    system, approx = DoubleIntegrator(u_max=0.5), _Approx()
    with pytest.raises(ConfigError, match="evaluating a _Approx needs the system"):
        resolve(approx)
    with pytest.raises(ConfigError, match="evaluating a LinearFeedback needs the system"):
        resolve(policy())
    learned = resolve(approx, system).closed_loop
    assert isinstance(learned, LearnedPolicy) and learned.approximator is approx
    u = learned(torch.zeros(1, dtype=torch.float64), torch.tensor([[3.0, 0.0]], dtype=torch.float64))
    assert u.tolist() == [[-0.5]]  # the system's control box
    switched = resolve(approx, system, handover=True, handover_settings={"c_in": 0.1}, c_out=0.3)
    assert isinstance(switched.closed_loop, SwitchedPolicy)
    assert (switched.closed_loop.c_in, switched.closed_loop.c_out) == (0.1, 0.3)
    assert (switched.handover.c_in, switched.handover.c_out) == (0.1, 0.3)
    for handover in (True, False):  # refused even where it would be ignored
        with pytest.raises(ConfigError, match=r"unknown hand-over setting\(s\) \['c_inn'\]"):
            resolve(approx, system, handover=handover, c_inn=0.1)
    with pytest.raises(ConfigError, match="cannot make a policy from a object"):
        resolve(object(), system)


def test_a_trained_policy_takes_overrides_of_its_system_problem_and_settings(tmp_path):
    system, approx = DoubleIntegrator(), _Approx()
    trained = TrainedPolicy(approx, system, system.point_to_point(), {"c_in": 0.1, "c_out": 0.4})
    same = resolve(trained)
    assert same.system is system and isinstance(same.closed_loop, LearnedPolicy) and same.handover is None
    assert same.closed_loop.approximator is approx
    merged = resolve(trained, handover=True, handover_settings={"c_out": 0.7})
    assert (merged.closed_loop.c_in, merged.closed_loop.c_out) == (0.1, 0.7)  # a dict adjusts the run's
    (tmp_path / "h.yaml").write_text("c_out: 0.9\n")
    from_file = resolve(trained, handover=True, handover_settings=tmp_path / "h.yaml")
    assert (from_file.closed_loop.c_in, from_file.closed_loop.c_out) == (0.1, 0.9)  # a YAML file adjusts it too
    replaced = resolve(trained, handover=True, handover_settings=Handover(c_out=0.8))
    assert replaced.closed_loop.c_in == pytest.approx(0.15) and replaced.closed_loop.c_out == 0.8  # replaces
    assert replaced.handover.c_in == pytest.approx(0.15) and replaced.source == "TrainedPolicy"  # as built
    wider = resolve(trained, DoubleIntegrator(u_max=2.0), {"x_goal": [0.2, 0.0]}, handover=True, c_in=0.05)
    assert wider.system.u_max == 2.0 and wider.problem.x_goal.tolist() == [0.2, 0.0]
    assert wider.closed_loop.pi.x_goal.tolist() == [0.2, 0.0]
    assert (wider.closed_loop.c_in, wider.closed_loop.c_out) == (0.05, 0.4) and wider.handover.c_in == 0.05
    with pytest.raises(ConfigError, match="contradicts"):
        resolve(trained, "pendulum")
    for kw in ({"attempt": 0}, {"budget": 3}):
        with pytest.raises(ConfigError, match="a TrainedPolicy is not one"):
            resolve(trained, **kw)
        with pytest.raises(ConfigError, match="'entry_mod:make' is not one"):
            resolve("entry_mod:make", system, **kw)


def test_a_users_trained_policy_like_object_gets_overrides_only_with_handover():
    class Mine:
        system, problem = DoubleIntegrator(), DoubleIntegrator().point_to_point()

        def __init__(self):
            self.calls = []

        def closed_loop(self, handover=False, **settings):
            self.calls.append((handover, settings))
            return policy()

    mine = Mine()
    resolved = resolve(mine, c_in=0.1)
    assert mine.calls == [(False, {})] and resolved.handover is None and resolved.system is Mine.system
    resolve(mine, handover=True, c_in=0.1, c_out=None)
    assert mine.calls[-1] == (True, {"c_in": 0.1})


# ---------------------------------------------------------------------------------------------- evaluate
def pngs(figures) -> list[str]:
    return sorted(name for name in figures if name.endswith(".png"))


def _table(tmp_path, name) -> pd.DataFrame:
    return pd.read_csv(tmp_path / name / "per_trajectory.csv")


def as_written(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` after the CSV round trip of ``per_trajectory.csv``."""
    return pd.read_csv(io.StringIO(table.to_csv(index=False)))


SETTINGS = {  # argument of evaluate -> non-default value that changes the table
    "dopri5": {"c_succ": 0.03, "reach_tol": 3e-2, "horizon_factor": 1.2, "rtol": 1e-3, "atol": 1e-3,
               "nmse_points": 7},
    "rk4": {"method": "rk4", "step_size": 0.1, "horizon_factor": 1.5},
    # the hand-over's own settings reach the closed loop (checked by the settings it was built with)
    "handover": {"handover": True, "handover_horizon": 3.0, "c_in": 0.3, "c_out": 2.0, "exit_distance": "joints",
                 "on_exit": "switch_back"},
}


@pytest.mark.parametrize("kind", list(SETTINGS))
def test_evaluate_simulates_what_evaluate_cases_does_with_every_setting(tmp_path, store, drawn_figures, kind):  # noqa: F811
    settings = SETTINGS[kind]
    system = DoubleIntegrator()
    cases = load_testset(store)
    handover = {k: settings[k] for k in ("c_in", "c_out", "exit_distance", "on_exit") if k in settings}
    run_kw = {k: v for k, v in settings.items() if k not in handover}
    closed = resolve(policy(), system, handover=bool(handover), **handover).closed_loop

    def cases_table(**kw):  # batches of 2 like evaluate's below: batched round-off differs in the last bits
        return evaluate_cases(closed, cases, system, progress=False, batch_size=2, **kw)[0]

    table = cases_table(**run_kw)
    for key in run_kw:  # each argument matters here: a lost one changes the table
        if key == "step_size":
            continue  # rk4 at the default 1e-3 takes a minute; its steps of 0.1 cannot agree with it to the bit
        others = {k: v for k, v in run_kw.items() if k != key}
        assert not cases_table(**others).equals(table), key
    summary = evaluate(policy(), store.root, tmp_path / "out", system="double_integrator", n_plot=0, progress=False,
                       batch_size=2, **settings)
    written = _table(tmp_path, "out")
    pd.testing.assert_frame_equal(written, as_written(table), check_exact=True)
    assert json.loads((tmp_path / "out" / "summary.json").read_text()) == json.loads(json.dumps(summary))
    expected = {"policy": "LinearFeedback", "testset": str(store.root), "system": system_spec(system),
                "problem": system.point_to_point().to_dict(), "plant": None, "handover": bool(handover),
                "handover_settings": None, "c_succ": 0.15, "reach_tol": 1e-3, "horizon_factor": 3.0,
                "handover_horizon": 10.0, "method": "dopri5", "rtol": 1e-8, "atol": 1e-9, "step_size": 1e-3,
                "n_grid": 1001, "nmse_points": 100, "label": "out", "n_cases": 3, "attempt": None, "budget": None}
    expected.update(run_kw)
    if handover:
        expected["handover_settings"] = Handover(**handover, joint_indices=[0]).to_dict()
    assert summary["settings"] == json.loads(json.dumps(expected))
    assert summary["overall"]["n"] == 3 and summary["overall"]["successes"] == int(table["success"].sum())


def test_evaluate_limit_label_batches_and_the_figures_it_draws(tmp_path, store, drawn_figures):  # noqa: F811
    system = DoubleIntegrator()
    full = evaluate_cases(policy(), load_testset(store), system, progress=False, n_grid=51, batch_size=1)[0]
    summary = evaluate(policy(), store.root, tmp_path / "o", system="double_integrator", n_grid=np.int64(51),
                       limit=2, n_plot=0, label="mine", progress=False, batch_size=1)  # numpy numbers from a script
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["settings"]["n_grid"] == 51
    written = _table(tmp_path, "o")
    pd.testing.assert_frame_equal(written, as_written(full.iloc[:2]), check_exact=True)
    assert summary["settings"]["n_cases"] == 2 and summary["settings"]["label"] == "mine"
    assert pngs(drawn_figures) == ["fig2_evaluation.png", "fig3_evaluation.png"]  # no rollouts kept
    assert all(tick_labels(ax) == ["mine"] for ax in drawn_figures["fig3_evaluation.png"].axes)
    drawn_figures.clear()
    evaluate(policy(), store.root, tmp_path / "p", system="double_integrator", n_grid=51, n_plot=1, progress=False)
    assert pngs(drawn_figures) == ["failures_vs_reference.png", "fig2_evaluation.png", "fig3_evaluation.png",
                                     "trajectories_joint_space.png"]  # case c leaves the box
    solid = [ln for ln in drawn_figures["trajectories_joint_space.png"].axes[0].get_lines()
             if ln.get_linestyle() == "-"]
    assert len(solid) == 1 and 2 < len(solid[0].get_xdata()) <= 52  # the 51-point output grid, up to the event
    assert all(tick_labels(ax) == ["p"] for ax in drawn_figures["fig3_evaluation.png"].axes)
    drawn_figures.clear()
    evaluate(policy(), store.root, tmp_path / "q", system="double_integrator", n_grid=51, n_plot=1, limit=2,
             progress=False)
    assert "failures_vs_reference.png" not in drawn_figures and "trajectories_joint_space.png" in drawn_figures


def test_evaluate_writes_the_table_after_every_batch(tmp_path, store, monkeypatch, drawn_figures):  # noqa: F811
    import torchtraj.evaluation.run as run

    rows = []
    real = run.atomic_write_text

    def recording(path, text):
        if path.name == "per_trajectory.csv":
            rows.append(text.count("\n") - 1)
        return real(path, text)

    monkeypatch.setattr(run, "atomic_write_text", recording)
    evaluate(policy(), store.root, tmp_path / "o", system="double_integrator", n_grid=21, n_plot=0,
             progress=False, batch_size=1)
    assert rows == [1, 2, 3, 3]  # after each batch, then the final table


def test_evaluate_builds_the_system_from_system_config(tmp_path, store, drawn_figures):  # noqa: F811
    wide = DoubleIntegrator(x_max=(7.0, 4.0))  # case c leaves the box later
    expected = evaluate_cases(policy(), load_testset(store), wide, progress=False, n_grid=21)[0]
    assert not expected.equals(evaluate_cases(policy(), load_testset(store), DoubleIntegrator(), progress=False,
                                              n_grid=21)[0])
    given = {"class_path": "double_integrator", "init_args": {"x_max": [9.0, 9.0], "u_max": 0.9}}
    for system, built in (("double_integrator", wide), (given, DoubleIntegrator(u_max=0.9, x_max=(7.0, 4.0)))):
        summary = evaluate(policy(), store.root, tmp_path / "o", system=system, system_config={"x_max": [7.0, 4.0]},
                           n_grid=21, n_plot=0, progress=False)  # system_config adjusts a dict's init_args
        assert summary["settings"]["system"] == json.loads(json.dumps(system_spec(built)))
        assert summary["settings"]["problem"] == json.loads(json.dumps(built.point_to_point().to_dict()))
        pd.testing.assert_frame_equal(_table(tmp_path, "o"), as_written(expected), check_exact=True)
    with pytest.raises(ConfigError, match="system_config given without system"):
        evaluate(policy(), store.root, tmp_path / "x", system_config={"u_max": 0.3})
    with pytest.raises(ConfigError, match="not an instance"):
        evaluate(policy(), store.root, tmp_path / "x", system=wide, system_config={"u_max": 0.3})
    assert not (tmp_path / "x").exists()


def test_evaluate_records_the_entry_point_and_the_problem_override(tmp_path, store, monkeypatch,
                                                                    drawn_figures):  # noqa: F811
    _entry_module(tmp_path, monkeypatch)
    problem = {"x_goal": [0.1, 0.0]}
    system = DoubleIntegrator()
    moved = system.point_to_point().replace(x_goal=[0.1, 0.0])
    expected = evaluate_cases(policy(), load_testset(store), system, moved, progress=False, n_grid=21)[0]
    summary = evaluate("entry_mod:make", store.root, tmp_path / "o", system="double_integrator", problem=problem,
                       n_grid=21, n_plot=0, progress=False)
    assert summary["settings"]["policy"] == "entry_mod:make"
    assert summary["settings"]["problem"] == json.loads(json.dumps(moved.to_dict()))
    pd.testing.assert_frame_equal(_table(tmp_path, "o"), as_written(expected), check_exact=True)
    for kw in ({"budget": 2}, {"attempt": 1}):
        with pytest.raises(ConfigError, match="not one"):
            evaluate("entry_mod:make", store.root, tmp_path / "x", system="double_integrator", **kw)
    deep = tmp_path / "a" / "b" / "c"  # made with its parents; hand-over settings from a dict
    summary = evaluate(policy(), store.root, deep, system="double_integrator", handover=True,
                       handover_settings={"c_in": 0.25, "exit_distance": "joints"}, c_out=0.7, n_grid=21,
                       n_plot=0, progress=False)
    assert (deep / "per_trajectory.csv").is_file()
    assert summary["settings"]["handover_settings"] == Handover(c_in=0.25, c_out=0.7, exit_distance="joints",
                                                               joint_indices=[0]).to_dict()
    with pytest.raises(StoreError, match="not a trajectory store"):
        evaluate(policy(), tmp_path, tmp_path / "x", system="double_integrator")
