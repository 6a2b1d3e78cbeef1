"""The simulator's bookkeeping: which event wins, the closest approach, the finals and counters, the
grid, the numerical-failure events and the settings that change where a row ends.

Cases are chosen so that the right answer is known exactly: constant controls on the double
integrator (polynomial solutions, exact under RK4 and DOPRI5), step ends at multiples of RK4's fixed
step, and guards that are equal bit for bit where their order decides the event.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchtraj.box import Box
from torchtraj.errors import DTypeError, NonFiniteError, ShapeError
from torchtraj.simulation import CallablePolicy, ConstantControl, LinearFeedback, simulate
from torchtraj.simulation.policies import Policy
from torchtraj.systems import DoubleIntegrator

F64 = torch.float64


class Tripwire(Policy):
    """``u = 0``; its guard ``p - level`` fires a transition that fails the row (event ``"tripped"``)."""

    n_u = 1
    failure_event = "tripped"

    def __init__(self, level: float):
        self.level = level

    def control(self, t, x, aux, mode):
        return x.new_zeros(x.shape[0], 1)

    def guard(self, t, x, aux, mode):
        return x[:, 0] - self.level

    def transition(self, t, x, aux, mode, fired):
        return aux, mode, fired.clone()


class TwoStage(Policy):
    """``u = 0``; at ``t = 1`` rows with ``p > 0`` fail, the others go to mode 1, whose guard (on the
    auxiliary count) is exactly 0 at once, which fires (``>= 0``), so that they move on to mode 2 in
    the same instant (where the guard is off).  Auxiliary states: the number of transitions and the
    time of the last one."""

    n_u, n_aux = 1, 2

    def control(self, t, x, aux, mode):
        return x.new_zeros(x.shape[0], 1)

    def guard(self, t, x, aux, mode):
        off = torch.full_like(t, -1.0)
        return torch.where(mode == 0, t - 1.0, torch.where(mode == 1, aux[:, 0] - 1.0, off))

    def transition(self, t, x, aux, mode, fired):
        failed = fired & (mode == 0) & (x[:, 0] > 0)
        count = aux[:, 0] + fired
        when = torch.where(fired, t, aux[:, 1])
        return torch.stack([count, when], -1), torch.where(fired & ~failed, mode + 1, mode), failed


def test_events_at_the_start_follow_box_policy_goal_horizon_priority():
    system = DoubleIntegrator()  # box |p| <= 5, |v| <= 3, widened to 5.25 / 3.15
    x0 = torch.tensor([[1.0, 0.0], [0.0, 0.0], [6.0, 0.0], [1.0, 0.0], [0.0, 0.0]], dtype=F64)
    t_final = torch.tensor([0.0, 0.0, 1.0, 1.0, 1.0], dtype=F64)
    res = simulate(system, ConstantControl([0.0]), x0, t_final, goal=[1.0, 0.0])
    assert res.event == ["reached_goal", "horizon", "left_box", "reached_goal", "horizon"]
    assert res.event_time.tolist() == [0.0, 0.0, 0.0, 0.0, 1.0]
    assert res.n_steps[:4].tolist() == [0, 0, 0, 0] and int(res.n_steps[4]) > 0
    # a policy whose guard holds at the start fails the row, unless it is outside the box
    x0 = torch.tensor([[3.0, 0.0], [6.0, 0.0], [0.0, 0.0]], dtype=F64)
    res = simulate(system, Tripwire(level=2.0), x0, 1.0, goal=[3.0, 0.0])
    assert res.event == ["tripped", "left_box", "horizon"]
    assert res.event_time.tolist() == [0.0, 0.0, 1.0]
    assert torch.equal(res.x_final[:2], x0[:2])


class Latch(Policy):
    """``u = 0``; in mode 0 its guard ``p - level`` moves the row to mode 1 (guard off there), which
    fails rows with ``p > fail_above``; the auxiliary state keeps ``t + p`` at the transition."""

    n_u, n_aux = 1, 1

    def __init__(self, level: float, fail_above: float = math.inf):
        self.level, self.fail_above = level, fail_above

    def control(self, t, x, aux, mode):
        return x.new_zeros(x.shape[0], 1)

    def guard(self, t, x, aux, mode):
        return torch.where(mode == 0, x[:, 0] - self.level, torch.full_like(t, -1.0))

    def transition(self, t, x, aux, mode, fired):
        failed = fired & (x[:, 0] > self.fail_above)
        aux = torch.where(fired.unsqueeze(-1), (t + x[:, 0]).unsqueeze(-1), aux)
        return aux, torch.where(fired & ~failed, mode + 1, mode), failed


def test_guards_exactly_zero_or_below_one_at_the_start_fire_at_time_zero():
    """At ``t = 0`` every guard fires at ``>= 0``: the policy's at 0 and at 0.5, the goal's and the
    box's at exactly 0 (all exact in binary); a transition there that does not fail sets the switch
    time 0 and its new mode, one that fails ends the row at 0."""
    system = DoubleIntegrator()  # box |p| <= 5, widened to 5.25
    edge = float(system.state_box.widened(0.05).upper[0])
    x0 = torch.tensor([[2.0, 0.0], [2.5, 0.0], [1.5, 1.0], [0.0, 0.0]], dtype=F64)
    res = simulate(system, Tripwire(level=2.0), x0, 1.0, goal=[1.0, 1.0], reach_tol=0.5)
    assert res.event == ["tripped", "tripped", "reached_goal", "horizon"]
    assert res.event_time.tolist() == [0.0, 0.0, 0.0, 1.0] and res.n_steps[:3].tolist() == [0, 0, 0]
    res = simulate(system, ConstantControl([0.0]), torch.tensor([[edge, 0.0], [0.0, 0.0]], dtype=F64), 1.0)
    assert res.event == ["left_box", "horizon"] and res.event_time.tolist() == [0.0, 1.0]
    x0 = torch.tensor([[2.0, 0.0], [3.0, 0.0], [1.0, 0.0]], dtype=F64)
    res = simulate(system, Latch(level=2.0, fail_above=2.5), x0, 1.0)
    assert res.event == ["horizon", "policy_failure", "horizon"]
    assert res.event_time.tolist() == [1.0, 0.0, 1.0] and res.mode_final.tolist() == [1, 0, 0]
    assert res.switch_time[0].item() == 0.0 and res.switch_time[1:].isnan().all()
    assert res.aux_final[:2, 0].tolist() == [2.0, 3.0] and res.aux_final[2, 0].item() == 0.0  # t + p at t = 0


def test_on_a_tie_the_box_wins_over_the_policy_and_the_policy_over_the_goal():
    system = DoubleIntegrator(u_max=1.0, x_max=(5.0, 10.0))
    edge = float(system.state_box.widened(0.05).upper[0])  # the box guard is p - edge, bit for bit
    x0 = torch.tensor([[0.0, 1.0]], dtype=F64)  # p = t
    opts = {"max_step": 0.5}
    res = simulate(system, Tripwire(level=edge), x0, 10.0, **opts)
    assert res.event == ["left_box"]
    assert float(res.event_time[0]) == pytest.approx(edge, abs=1e-12)
    res = simulate(system, Tripwire(level=edge), x0, 10.0, check_box=False, **opts)
    assert res.event == ["tripped"]
    assert float(res.event_time[0]) == pytest.approx(edge, abs=1e-12)
    # the policy's guard first: it ends the row before the box does
    res = simulate(system, Tripwire(level=4.0), x0, 10.0, **opts)
    assert res.event == ["tripped"] and float(res.event_time[0]) == pytest.approx(4.0, abs=1e-12)
    # goal guard 0.5 - |p - 5.5| equals the policy guard p - 5 exactly for p in [4, 5.5]
    both = {"goal": [5.5, 1.0], "reach_tol": 0.5, "check_box": False, **opts}
    res = simulate(system, Tripwire(level=5.0), x0, 10.0, **both)
    assert res.event == ["tripped"] and float(res.event_time[0]) == pytest.approx(5.0, abs=1e-12)
    res = simulate(system, Tripwire(level=5.2), x0, 10.0, **both)
    assert res.event == ["reached_goal"] and float(res.event_time[0]) == pytest.approx(5.0, abs=1e-12)


def test_closest_approach_is_the_minimum_over_step_ends_starting_at_time_zero():
    """RK4 steps of 0.3 on ``p = p0 + t`` (exact): the closest step end to ``(0, 1)`` is known."""
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[-1.0, 1.0], [0.5, 1.0]], dtype=F64)
    opts = {"method": "rk4", "step_size": 0.3, "goal": [0.0, 1.0]}
    res = simulate(system, ConstantControl([0.0]), x0, 2.1, stop_at_goal=False, **opts)
    assert res.event == ["horizon", "horizon"]
    # row 0 passes the goal at t = 1, between the step ends 0.9 (d = 0.1) and 1.2 (d = 0.2)
    assert float(res.closest_distance[0]) == pytest.approx(0.1, abs=1e-12)
    assert float(res.closest_time[0]) == pytest.approx(0.9, abs=1e-12)
    # row 1 moves away from it: closest at the start
    assert float(res.closest_distance[1]) == 0.5 and float(res.closest_time[1]) == 0.0
    # with the goal stopping the run, the located event (d = reach_tol) is the closest point
    res = simulate(system, ConstantControl([0.0]), x0, 2.1, reach_tol=0.15, **opts)
    assert res.event == ["reached_goal", "horizon"]
    assert float(res.event_time[0]) == pytest.approx(0.85, abs=1e-12)
    assert float(res.closest_distance[0]) == pytest.approx(0.15, abs=1e-12)
    assert float(res.closest_time[0]) == pytest.approx(0.85, abs=1e-12)
    no_goal = simulate(system, ConstantControl([0.0]), x0, 2.1, method="rk4", step_size=0.3)
    assert torch.isnan(no_goal.closest_distance).all() and torch.isnan(no_goal.closest_time).all()


def test_finals_counters_and_an_absent_running_cost():
    system = DoubleIntegrator(u_max=100.0, x_max=(5.0, 50.0))
    K = torch.tensor([[-0.5, 0.0]], dtype=F64)  # p'' = p / 2, unstable: some rows leave the box at different times
    policy = LinearFeedback(K, [0.0, 0.0], [0.0])
    x0 = torch.tensor([[1.0, 0.0], [0.2, 0.1], [-0.1, 0.0]], dtype=F64)
    t_final = torch.tensor([8.0, 8.0, 1.0], dtype=F64)
    res = simulate(system, policy, x0, t_final)
    assert res.event == ["left_box", "left_box", "horizon"]
    # the default grid is (0, t_final) per row: the start, and the final state where the horizon ends it
    assert torch.equal(res.t, torch.stack([torch.zeros(3, dtype=F64), t_final], -1))
    assert torch.equal(res.x[:, 0], x0)
    torch.testing.assert_close(res.x[2, 1], res.x_final[2], rtol=0, atol=1e-14)  # dense output at s = 1
    assert torch.isnan(res.x[:2, 1]).all()  # the others ended before their horizon
    assert len(set(res.event_time.tolist())) == 3
    # the control at the final state, through the policy
    torch.testing.assert_close(res.u_final, -res.x_final @ K.T, rtol=0, atol=1e-14)
    assert torch.isnan(res.cost).all() and torch.isnan(res.cost_final).all()
    # DOPRI5 counts: the start, the first-step heuristic's trial, then 6 per attempted step; every
    # batched call serves all running rows, so the longest-running row took part in each of them
    assert torch.equal(res.n_fev, 2 + 6 * (res.n_steps + res.n_rejected))
    assert res.n_calls == int(res.n_fev.max())
    given = simulate(system, policy, x0, 1.0, first_step=0.01)
    assert torch.equal(given.n_fev, 1 + 6 * (given.n_steps + given.n_rejected))
    rk4 = simulate(system, policy, x0, 1.0, method="rk4", step_size=0.1)
    assert rk4.n_steps.tolist() == [10, 10, 10] and rk4.n_rejected.tolist() == [0, 0, 0]
    assert rk4.n_fev.tolist() == [41, 41, 41] and rk4.n_calls == 41
    assert res.method == "dopri5" and rk4.method == "rk4"


def test_a_row_at_max_steps_ends_while_the_others_go_on():
    """From ``first_step = 1``, the row at rest takes every step (error 0) and reaches 5 steps at
    ``t = 5``; the oscillating one (``p'' = -100 p``) is rejected 4 times first and goes on."""
    system = DoubleIntegrator(u_max=1000.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[0.0, 0.0], [1.0, 0.0]], dtype=F64)
    res = simulate(system, LinearFeedback([[100.0, 0.0]], [0.0, 0.0], [0.0]), x0, 10.0, first_step=1.0,
                   max_step=1.0, max_steps=5)
    assert res.event == ["max_steps", "max_steps"] and res.n_steps.tolist() == [5, 5]
    assert res.n_rejected.tolist() == [0, 4] and res.event_time[0].item() == 5.0
    assert 0.0 < res.event_time[1].item() < 0.1


def test_max_steps_ends_the_row_where_it_is():
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[0.0, 1.0]], dtype=F64)
    grid = torch.linspace(0.0, 1.0, 11, dtype=F64)
    res = simulate(system, ConstantControl([0.5]), x0, 1.0, grid, method="rk4", step_size=0.1, max_steps=5)
    assert res.event == ["max_steps"] and int(res.n_steps[0]) == 5
    t = float(res.event_time[0])
    assert t == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(res.x_final[0].numpy(), [t + 0.25 * t * t, 1.0 + 0.5 * t], rtol=0, atol=1e-14)
    filled = ~torch.isnan(res.x[0, :, 0])
    assert bool(filled[:5].all()) and not bool(filled[6:].any())
    np.testing.assert_allclose(res.x[0, :5, 0].numpy(), (grid[:5] + 0.25 * grid[:5] ** 2).numpy(), atol=1e-14)


def test_a_state_that_overflows_ends_rk4_as_non_finite_at_its_last_finite_step():
    system = DoubleIntegrator(u_max=1e308, x_max=(1e308, 1e308))
    policy = CallablePolicy(lambda t, x: torch.where(x[:, :1] > 1.5, torch.full_like(x[:, :1], 1e306),
                                                     -x[:, :1]), n_u=1)
    x0 = torch.tensor([[2.0, 0.0], [1.0, 0.0]], dtype=F64)
    # p = 2 + 5e305 t^2 is finite at t = 18 and overflows before t = 20 (a stage state of that step)
    res = simulate(system, policy, x0, 24.0, method="rk4", step_size=2.0, check_box=False)
    assert res.event == ["non_finite", "horizon"]
    assert float(res.event_time[0]) == 18.0 and int(res.n_steps[0]) == 9
    np.testing.assert_allclose(res.x_final[0].numpy(), [1.62e308, 1.8e307], rtol=1e-12)
    assert torch.isfinite(res.u_final).all()


def test_per_row_grids_empty_grids_and_grid_errors():
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[0.0, 1.0], [1.0, -1.0]], dtype=F64)
    grid = torch.tensor([[0.0, 0.5, 1.0, 2.0], [0.25, 0.25, 1.5, 3.0]], dtype=F64)
    res = simulate(system, ConstantControl([0.0]), x0, torch.tensor([2.0, 3.0], dtype=F64), grid)
    assert torch.equal(res.t, grid)
    torch.testing.assert_close(res.x[..., 0], x0[:, :1] + x0[:, 1:] * grid, rtol=0, atol=1e-12)
    assert res.mode.tolist() == [[0] * 4] * 2
    empty = simulate(system, ConstantControl([0.0]), x0, 1.0, torch.zeros(0, dtype=F64))
    assert empty.x.shape == (2, 0, 2) and empty.u.shape == (2, 0, 1) and empty.event == ["horizon"] * 2
    moved = torch.tensor([[1.0, 0.0], [-1.0, 0.0]], dtype=F64)  # p + v t at t = 1
    torch.testing.assert_close(empty.x_final, x0 + moved, rtol=0, atol=1e-12)
    with pytest.raises(ShapeError, match=r"t_eval: expected shape \(K,\) or \(2, K\), got \(2, 2, 2\)"):
        simulate(system, ConstantControl([0.0]), x0, 1.0, torch.zeros(2, 2, 2))
    with pytest.raises(NonFiniteError, match=r"^t_eval: 2 non-finite"):
        simulate(system, ConstantControl([0.0]), x0, 1.0, [0.0, float("nan")])
    with pytest.raises(DTypeError, match=r"^t_eval: expected a numeric array"):
        simulate(system, ConstantControl([0.0]), x0, 1.0, ["start", "end"])
    with pytest.raises(ShapeError, match=r"t_final: expected a float or shape \(2,\), got 3 values"):
        simulate(system, ConstantControl([0.0]), x0, [1.0, 2.0, 3.0])
    with pytest.raises(NonFiniteError, match=r"^t_final: 2 non-finite"):
        simulate(system, ConstantControl([0.0]), x0, float("nan"))
    with pytest.raises(DTypeError, match=r"^t_final: expected a numeric array, got str"):
        simulate(system, ConstantControl([0.0]), x0, "one second")
    with pytest.raises(NonFiniteError, match=r"^goal: 1 non-finite"):
        simulate(system, ConstantControl([0.0]), x0, 1.0, goal=[0.0, float("inf")])
    with pytest.raises(DTypeError, match=r"^goal: expected a numeric array, got str"):
        simulate(system, ConstantControl([0.0]), x0, 1.0, goal="origin")


def test_the_box_its_widening_the_goal_switch_and_the_progress_bar():
    system = DoubleIntegrator(u_max=1.0, x_max=(5.0, 10.0))
    x0 = torch.tensor([0.0, 1.0], dtype=F64)  # one state: a batch of one
    opts = {"max_step": 0.5}
    cases = [({}, 5.25), ({"box_widening": 0.2}, 6.0), ({"box_widening": 0.0}, 5.0),
             ({"state_box": Box([-1.0, -10.0], [1.0, 10.0])}, 1.05)]
    for kwargs, t_exit in cases:
        res = simulate(system, ConstantControl([0.0]), x0, 10.0, **kwargs, **opts)
        assert res.event == ["left_box"] and res.batch_size == 1
        assert float(res.event_time[0]) == pytest.approx(t_exit, abs=1e-12)
    res = simulate(system, ConstantControl([0.0]), x0, 10.0, check_box=False, **opts)
    assert res.event == ["horizon"] and float(res.x_final[0, 0]) == pytest.approx(10.0, abs=1e-12)
    # passing through the goal ball: ends there, or keeps going and records the pass
    res = simulate(system, ConstantControl([0.0]), x0, 4.0, goal=[2.0, 1.0], reach_tol=0.1, **opts)
    assert res.event == ["reached_goal"] and float(res.event_time[0]) == pytest.approx(1.9, abs=1e-12)
    res = simulate(system, ConstantControl([0.0]), x0, 4.0, goal=[2.0, 1.0], reach_tol=0.1, stop_at_goal=False,
                   **opts)
    assert res.event == ["horizon"] and float(res.closest_distance[0]) < 0.1
    shown = simulate(system, ConstantControl([0.0]), x0, 4.0, goal=[2.0, 1.0], reach_tol=0.1, progress=True, **opts)
    assert shown.event == ["reached_goal"] and torch.equal(shown.event_time, simulate(
        system, ConstantControl([0.0]), x0, 4.0, goal=[2.0, 1.0], reach_tol=0.1, **opts).event_time)


def test_a_transition_whose_new_mode_fires_at_once_moves_on_while_a_failed_row_stays_failed():
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[1.0, 0.0], [-1.0, 0.0]], dtype=F64)
    for method in ("rk4", "dopri5"):  # rk4 steps of 0.3: both rows fire in the same step attempt
        res = simulate(system, TwoStage(), x0, 2.0, method=method, step_size=0.3, max_step=0.3)
        assert res.event == ["policy_failure", "horizon"]
        assert float(res.event_time[0]) == pytest.approx(1.0, abs=1e-12)
        assert res.mode_final.tolist() == [0, 2]
        assert res.aux_final[:, 0].tolist() == [1.0, 2.0]  # a failed row is not transitioned again
        torch.testing.assert_close(res.aux_final[:, 1], torch.ones(2, dtype=F64), rtol=0, atol=1e-12)
        if method == "rk4":  # it fails in the step where its guard fired (the 4th: 0.9 -> 1.2)
            assert res.n_steps.tolist() == [4, 8]  # row 1: 0.3, 0.6, 0.9, 1.0 | 1.3, 1.6, 1.9, 2.0
            # 1 + 4 per step, and row 1's fresh derivative after its (double) transition
            assert res.n_fev.tolist() == [1 + 4 * 4, 1 + 4 * 8 + 1]
        assert math.isnan(float(res.switch_time[0])) and float(res.switch_time[1]) == pytest.approx(1.0, abs=1e-12)


def test_of_equal_closest_approaches_the_first_is_kept():
    """``p = -1 + t`` with RK4 steps of 0.25 passes ``p = 0.125`` between the step ends 1.0 and 1.25,
    both 0.125 away (exact in binary)."""
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    res = simulate(system, ConstantControl([0.0]), torch.tensor([[-1.0, 1.0]], dtype=F64), 2.0, method="rk4",
                   step_size=0.25, goal=[0.125, 1.0], stop_at_goal=False)
    assert float(res.closest_distance[0]) == 0.125 and float(res.closest_time[0]) == 1.0


def test_a_guard_exactly_zero_at_a_step_end_fires_there():
    """RK4 steps of 0.25 end at ``t = 1`` exactly, where TwoStage's guard ``t - 1`` is 0: the event
    is that step end (``>= 0`` fires), not a point bisected back from the next one."""
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[1.0, 0.0], [-1.0, 0.0]], dtype=F64)
    res = simulate(system, TwoStage(), x0, 2.0, method="rk4", step_size=0.25)
    assert res.event == ["policy_failure", "horizon"] and res.event_time[0].item() == 1.0
    assert res.aux_final[:, 1].tolist() == [1.0, 1.0] and res.switch_time[1].item() == 1.0
    assert res.n_steps.tolist() == [4, 8]


def test_events_of_several_rows_in_one_step_are_located_row_by_row():
    """``p = v t`` crosses the tripwire 0.2 at ``0.2 / v``: both rows inside the first RK4 step; and
    0.75 with ``v = 1`` and steps of 0.5 sits exactly on the second step's first bisection point,
    where the guard is 0 and fires (``>= 0``)."""
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    res = simulate(system, Tripwire(level=0.2), torch.tensor([[0.0, 1.0], [0.0, 1.5]], dtype=F64), 1.0,
                   method="rk4", step_size=0.25)
    assert res.event == ["tripped", "tripped"]
    torch.testing.assert_close(res.event_time, torch.tensor([0.2, 0.2 / 1.5], dtype=F64), rtol=0, atol=1e-12)
    res = simulate(system, Tripwire(level=0.75), torch.tensor([[0.0, 1.0]], dtype=F64), 2.0, method="rk4",
                   step_size=0.5)
    assert res.event_time.item() == 0.75 and res.x_final[0, 0].item() == 0.75


class Alarm(Tripwire):
    """Tripwire whose guard jumps from -1 to +1 at ``t = at`` (not a crossing of 0)."""

    def __init__(self, at: float):
        super().__init__(level=0.0)
        self.at = at

    def guard(self, t, x, aux, mode):
        return torch.where(t >= self.at, 1.0, -1.0).to(x)


def test_the_box_wins_when_another_guard_is_larger_at_the_located_event():
    """``p = t`` leaves the box at ``t = edge`` exactly where the alarm's guard jumps to +1: the box's
    guard is about 0 there, the alarm's 1, and the box still wins."""
    system = DoubleIntegrator(u_max=1.0, x_max=(5.0, 10.0))
    edge = float(system.state_box.widened(0.05).upper[0])
    res = simulate(system, Alarm(at=edge), torch.tensor([[0.0, 1.0]], dtype=F64), 10.0, max_step=0.5)
    assert res.event == ["left_box"] and float(res.event_time[0]) == pytest.approx(edge, abs=1e-12)
    late = simulate(system, Alarm(at=edge + 0.1), torch.tensor([[0.0, 1.0]], dtype=F64), 10.0, max_step=0.5)
    assert late.event == ["left_box"]
    early = simulate(system, Alarm(at=edge - 0.1), torch.tensor([[0.0, 1.0]], dtype=F64), 10.0, max_step=0.5)
    assert early.event == ["tripped"] and float(early.event_time[0]) == pytest.approx(edge - 0.1, abs=1e-12)


class Clock(Policy):
    """``u = 0`` with one auxiliary state ``z' = t`` (a time-dependent auxiliary derivative)."""

    n_u, n_aux = 1, 1

    def control(self, t, x, aux, mode):
        return x.new_zeros(x.shape[0], 1)

    def aux_derivative(self, t, x, aux, mode):
        return t.reshape(-1, 1).to(x)


def test_auxiliary_derivatives_get_the_time():
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.zeros(2, 2, dtype=F64)
    for method in ("dopri5", "rk4"):
        res = simulate(system, Clock(), x0, torch.tensor([1.0, 2.0], dtype=F64), method=method, step_size=0.25)
        torch.testing.assert_close(res.aux_final[:, 0], torch.tensor([0.5, 2.0], dtype=F64), rtol=0, atol=1e-12)


class ClockOrOverflow(Clock):
    """``z' = t (1 + mode)``; rows starting at ``p > 0.5`` push with an overflowing control."""

    def control(self, t, x, aux, mode):
        return torch.where(x[:, :1] > 0.5, torch.full_like(x[:, :1], 1e308), torch.zeros_like(x[:, :1]))

    def aux_derivative(self, t, x, aux, mode):
        return (t * (1 + mode)).reshape(-1, 1).to(x)


def test_rows_beside_an_overflowing_one_keep_their_time_and_mode():
    """RK4: row 0's stage states overflow, so the right-hand side is evaluated on the finite rows
    only; row 1 still gets its time and mode (``z(1) = 1/2``)."""
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    x0 = torch.tensor([[1.0, 0.0], [0.0, 0.0]], dtype=F64)
    res = simulate(system, ClockOrOverflow(), x0, 1.0, method="rk4", step_size=0.25, check_box=False)
    assert res.event == ["non_finite", "horizon"]
    assert res.aux_final[1, 0].item() == pytest.approx(0.5, abs=1e-12)


def test_leaving_the_box_through_a_lower_bound():
    system = DoubleIntegrator(u_max=1.0, x_max=(5.0, 10.0))  # |p| <= 5 * 1.05 = 5.25 widened
    res = simulate(system, ConstantControl([0.0]), torch.tensor([[0.0, -1.0], [0.0, 1.0]], dtype=F64), 10.0)
    assert res.event == ["left_box", "left_box"]
    torch.testing.assert_close(res.event_time, torch.full((2,), 5.25, dtype=F64), rtol=0, atol=1e-12)
    assert res.x_final[:, 0].tolist() == pytest.approx([-5.25, 5.25], abs=1e-12)


def test_the_defaults_rk4_step_and_a_silent_run(capsys):
    """RK4's default step is 1e-3 (ten steps to ``t = 0.01``), and no progress bar unless asked."""
    system = DoubleIntegrator(u_max=1.0, x_max=(50.0, 50.0))
    res = simulate(system, ConstantControl([0.0]), torch.tensor([[0.0, 1.0]], dtype=F64), 0.01, method="rk4")
    assert res.n_steps.tolist() == [10] and res.event == ["horizon"]
    assert capsys.readouterr().err == ""
