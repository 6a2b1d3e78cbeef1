"""The paper's metrics on hand-made trajectories with known values."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from torchtraj.errors import NonFiniteError, ShapeError
from torchtraj.evaluation import metrics as M


def line(t, offset=0.0):
    """x(t) = (1 - t, offset): passes the goal (0, 0) at t = 1 at distance |offset|."""
    return np.stack([1.0 - t, np.full_like(t, offset)], -1)


def test_closest_approach_end_time_and_distance():
    t = np.linspace(0.0, 2.0, 21)
    assert M.closest_approach(t, line(t), [0.0, 0.0]) == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-15), 10)
    assert M.end_time(t, line(t, 0.2), [0.0, 0.0]) == pytest.approx(1.0)
    assert M.final_distance(t, line(t, 0.2), [0.0, 0.0]) == pytest.approx(0.2)
    # a trajectory moving away: the closest point is the start (eq. 12 takes the first minimiser)
    assert M.closest_approach(t, line(-t), [0.0, 0.0])[0] == 0.0
    # NaN samples (after an event) are ignored
    x = line(t)
    x[10:] = np.nan
    t_end, d, i = M.closest_approach(t, x, [0.0, 0.0])
    assert (t_end, i) == (pytest.approx(0.9), 9) and d == pytest.approx(0.1)
    assert math.isnan(M.closest_approach(t, np.full((21, 2), np.nan), [0.0, 0.0])[0])
    with pytest.raises(ShapeError):
        M.closest_approach(t, line(t)[:5], [0.0, 0.0])
    with pytest.raises(ShapeError):
        M.goal_distance(line(t), [0.0, 0.0, 0.0])


def test_end_time_ratio():
    assert M.end_time_ratio(0.6, 0.5) == pytest.approx(1.2)
    with pytest.raises(ValueError):
        M.end_time_ratio(0.6, 0.0)


def test_nmse_by_hand():
    x_sim = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [3.0, 0.0]])  # norms 0, 1, 2, 3
    x_ref = x_sim + np.array([[0.1, -0.1]])
    sigma = math.sqrt(((0 - 1.5) ** 2 + (1 - 1.5) ** 2 + (2 - 1.5) ** 2 + (3 - 1.5) ** 2) / 3)
    expected = 4 * 2 * 0.01 / (4 * sigma)
    assert M.nmse(x_sim, x_ref) == pytest.approx(expected, rel=1e-12)
    assert M.nmse(x_sim, x_ref, ddof=0) == pytest.approx(expected * sigma / math.sqrt(1.25), rel=1e-12)
    assert M.nmse(x_sim, x_sim) == 0.0
    assert math.isnan(M.nmse(np.ones((5, 2)), np.zeros((5, 2))))  # constant norm: sigma = 0
    with pytest.raises(ShapeError):
        M.nmse(x_sim, x_ref[:3])
    with pytest.raises(NonFiniteError):
        M.nmse(np.where(x_sim > 2, np.nan, x_sim), x_ref)


def test_costs_thresholds_and_time_to_reach():
    t = np.linspace(0.0, 2.0, 201)
    assert M.trapezoid_cost(t, 3.0 * t + 1.0) == pytest.approx(8.0, rel=1e-13)  # exact for linear
    assert M.trapezoid_cost(t, t ** 2) == pytest.approx(8 / 3, rel=1e-4)
    assert M.cost_ratio(1.5, 1.2) == pytest.approx(1.25)
    assert math.isnan(M.cost_ratio(1.5, 0.0))
    assert M.success([0.1, 0.15, 0.2, np.nan]).tolist() == [True, False, False, False]
    assert M.reached([5e-4, 1e-3, 2e-3]).tolist() == [True, False, False]
    # distance 1 - t sampled every 0.1: the 0.25 ball is first reached at t = 0.75
    t = np.linspace(0.0, 1.0, 11)
    assert M.time_to_reach(t, line(t), [0.0, 0.0], tol=0.25) == pytest.approx(0.75)
    assert math.isnan(M.time_to_reach(t, line(t, 0.5), [0.0, 0.0], tol=0.25))
    assert M.time_to_reach(t, line(t), [1.0, 0.0], tol=0.25) == 0.0


def test_summary_per_distance_group():
    table = pd.DataFrame({
        "group": ["d0.05", "d0.05", "d0.05", "d0.1", "d0.1"],
        "final_distance": [0.01, 0.02, 0.3, 0.05, np.nan],
        "nmse": [1.0, 2.0, 3.0, 4.0, 5.0],
        "success": [True, True, False, True, False],
        "reached": [False, False, False, True, False],
        "event": ["horizon", "horizon", "left_box", "reached_goal", "left_box"],
    })
    s = M.summarize(table)
    assert s["overall"]["n"] == 5 and s["overall"]["successes"] == 3 and s["overall"]["reached"] == 1
    g = s["groups"]["d0.05"]
    assert g["successes"] == 2 and g["success_rate"] == pytest.approx(2 / 3)
    assert g["final_distance"]["median"] == pytest.approx(0.02)
    assert g["nmse"]["mean"] == pytest.approx(2.0) and g["nmse"]["q25"] == pytest.approx(1.5)
    assert g["events"] == {"horizon": 2, "left_box": 1}
    assert s["groups"]["d0.1"]["final_distance"]["n"] == 1  # NaN ignored
    assert "end_time" not in g  # absent columns are skipped
    # every statistic by hand: nmse of group d0.05 is (1, 2, 3)
    assert g["nmse"] == {"n": 3, "mean": 2.0, "median": 2.0, "q25": 1.5, "q75": 2.5, "min": 1.0, "max": 3.0}
    assert s["groups"]["d0.1"]["success_rate"] == 0.5 and s["overall"]["success_rate"] == pytest.approx(0.6)
    assert s["overall"]["events"] == {"horizon": 2, "left_box": 2, "reached_goal": 1}
    # groups are listed sorted, whatever order the table has them in
    assert list(M.summarize(table.iloc[::-1])["groups"]) == ["d0.05", "d0.1"]
    # a column without a finite value, and a table without the group column
    empty = M.summarize(table.assign(nmse=np.nan), group_column="none")
    assert empty["groups"] == {}
    assert M.summarize(table.iloc[:0])["overall"] | {"nmse": None, "final_distance": None} == {
        "n": 0, "successes": 0, "reached": 0, "success_rate": None, "nmse": None, "final_distance": None,
        "events": {}}
    assert empty["overall"]["nmse"] == {"n": 0, "mean": None, "median": None, "q25": None, "q75": None,
                                        "min": None, "max": None}


def test_time_to_reach_edge_cases():
    t = np.array([0.0, 1.0, 2.0])
    # touching the ball exactly at one sample counts as reaching it (d <= tol), without interpolation
    touch = np.array([[1.0, 0.0], [0.25, 0.0], [0.5, 0.0]])
    assert M.time_to_reach(t, touch, [0.0, 0.0], tol=0.25) == 1.0
    # a NaN sample (a run that had stopped) before the first hit: the hit's own time, no interpolation
    after_nan = np.array([[np.nan, np.nan], [0.1, 0.0], [0.05, 0.0]])
    assert M.time_to_reach(t, after_nan, [0.0, 0.0], tol=0.25) == 1.0
    # linear interpolation between the samples around the crossing: d = 1.0 at t = 1, 0.0 at t = 2
    cross = np.array([[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    assert M.time_to_reach(t, cross, [0.0, 0.0], tol=0.25) == pytest.approx(1.75, abs=1e-15)
    # a column of samples is flattened the same way for t and for the integrand of the cost
    assert M.trapezoid_cost(t[:, None], (3.0 * t + 1.0)[:, None]) == pytest.approx(8.0, rel=1e-14)
    with pytest.raises(ShapeError):
        M.trapezoid_cost(t, t[:2])


def test_box_exit_names_the_component_furthest_outside_and_its_ratio():
    lower, upper = np.array([-1.0, -2.0, 0.0]), np.array([1.0, 2.0, 4.0])  # centres 0, 0, 2; half 1, 2, 2
    # ratios |x - c| / half: 0.5, 1.05, 0.25
    assert M.box_exit([0.5, -2.1, 2.5], lower, upper) == ("x1", pytest.approx(1.05, rel=1e-14))
    assert M.box_exit([0.5, -2.1, 2.5], lower, upper, names=["a", "b", "c"]) == ("b", pytest.approx(1.05))
    # names of the wrong length fall back to x<j>; a (1, n) row is the same state as an (n,) one
    assert M.box_exit([[0.5, -2.1, 2.5]], lower[None], upper[None], names=["a", "b"])[0] == "x1"
    # a narrow component (half-width 0.25) is measured in its own half-widths
    assert M.box_exit([0.3, 0.0], [-0.25, -2.0], [0.25, 2.0]) == ("x0", pytest.approx(1.2, rel=1e-14))
    # inside the box: the component nearest its bound (ratio below 1)
    assert M.box_exit([0.9, 0.0, 2.0], lower, upper) == ("x0", pytest.approx(0.9))
    # the upper side counts as the lower one, and an offset centre is used: x2 = 6.4 is 2.2 half-widths out
    assert M.box_exit([0.0, 0.0, 6.4], lower, upper) == ("x2", pytest.approx(2.2))
    # a component without width counts 0 on its value and is infinitely far out off it, as a
    # non-finite one is
    assert M.box_exit([0.5, 3.0, 2.0], [-1.0, 3.0, 0.0], [1.0, 3.0, 4.0]) == ("x0", pytest.approx(0.5))
    assert M.box_exit([0.5, 3.01, 2.0], [-1.0, 3.0, 0.0], [1.0, 3.0, 4.0]) == ("x1", math.inf)
    assert M.box_exit([0.5, np.nan, 2.0], lower, upper) == ("x1", math.inf)
    with pytest.raises(ShapeError):
        M.box_exit([0.0, 0.0], lower, upper)
