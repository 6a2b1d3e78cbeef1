"""The strategies' glue against answers computed independently of the code under test.

Each test feeds inputs whose right answer is known by hand or in closed form: a co-state
with peaks at known grid points, a fixed-control flow whose Jacobian is known, a rollout
whose deviation from the reference is known, and variances that differ per output.
"""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError, ShapeError
from torchtraj.learning.context import StrategySimulation, make_flow, make_rollout
from torchtraj.learning.loop import nearest
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.strategies import (
    AdjointStrategy,
    Candidate,
    FixedStarts,
    GoalBallStrategy,
    HaltonStrategy,
    LatinHypercubeStrategy,
    RoundRobin,
    SensitivityStrategy,
    SimulationStrategy,
    StrategyContext,
    UniformBallStrategy,
)
from torchtraj.strategies.base import pick_max_variance, summed_variance
from torchtraj.strategies.sensitivity import sensitivity_vectors
from torchtraj.systems import DoubleIntegrator


def trajectory(t, x, u=None, costate=None, success=True):
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    u = np.zeros((t.size, 1)) if u is None else np.asarray(u, dtype=np.float64)
    costate = np.zeros_like(x) if costate is None else np.asarray(costate, dtype=np.float64)
    return Trajectory(t=t, x=x, u=u, costate=costate, x_start=x[0].copy(), final_time=float(t[-1]), cost=1.0,
                      success=success, status="hand-made", method="trapezoidal")


class PerOutputVariance:
    """Stand-in approximator: a given variance per output at given states (looked up by row)."""

    is_fitted = True

    def __init__(self, states, variances):
        self.states = torch.as_tensor(np.asarray(states), dtype=torch.float64)
        self.variances = torch.as_tensor(np.asarray(variances), dtype=torch.float64)

    def posterior(self, x):
        index = torch.cdist(x, self.states).argmin(1)
        var = self.variances[index]
        return SimpleNamespace(variance=var, mean=torch.zeros_like(var))


class LinearLaw:
    """Stand-in approximator whose mean is the linear law ``u = -K x``."""

    is_fitted = True

    def __init__(self, K):
        self.K = torch.as_tensor(np.asarray(K, dtype=np.float64))

    def predict_mean(self, x):
        return -x @ self.K.T.to(x)


# --- adjoint: hand-computed candidates ------------------------------------------------
def test_adjoint_candidates_by_hand():
    # x_ref(t) = (t, 2t) on t = 0, 0.1, ..., 1; the co-state norm peaks at index 3 (direction (3, 4))
    # and at index 8 (direction (0, -1)); mu = 0.2 -> offsets +/- (0.12, 0.16) and +/- (0, 0.2)
    t = np.linspace(0.0, 1.0, 11)
    x = np.stack([t, 2 * t], 1)
    lam = np.full((11, 2), 0.1)
    lam[3] = [3.0, 4.0]
    lam[8] = [0.0, -2.0]
    box = Box.symmetric([5.0, 5.0])
    strategy = AdjointStrategy(mu=0.2)
    assert strategy.observe(trajectory(t, x, costate=lam), StrategyContext(x0=np.zeros(2), state_box=box)) == 4
    got = np.array(sorted(c.x.tolist() for c in strategy.pool))
    expected = np.array(sorted([[0.3 + 0.12, 0.6 + 0.16], [0.3 - 0.12, 0.6 - 0.16], [0.8, 1.6 - 0.2],
                                [0.8, 1.6 + 0.2]]))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14)
    refs = np.array(sorted(c.x_ref.tolist() for c in strategy.pool))
    np.testing.assert_allclose(refs, [[0.3, 0.6]] * 2 + [[0.8, 1.6]] * 2, atol=1e-14)
    assert {c.strategy for c in strategy.pool} == {"adjoint"}


def test_adjoint_candidate_outside_the_box_is_pulled_towards_its_reference():
    # x_ref(t_m) = (0.9, 0), lambda = (1, 0), mu = 0.3: 1.2 > 1 -> nu = 0.2/0.3 pulls it to (1, 0)
    t = np.linspace(0.0, 1.0, 5)
    x = np.tile([0.9, 0.0], (5, 1))
    lam = np.array([[0.1, 0], [0.2, 0], [1.0, 0], [0.2, 0], [0.1, 0]])
    strategy = AdjointStrategy(mu=0.3)
    strategy.observe(trajectory(t, x, costate=lam), StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([1, 1])))
    by_how = {c.correction: c.x for c in strategy.pool}
    np.testing.assert_allclose(by_how["pulled"], [1.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(by_how["none"], [0.6, 0.0], atol=1e-14)


# --- sensitivity: closed-form flows ---------------------------------------------------
def di_flow(x, u, dt):
    """Exact flow of the double integrator with the control held: (q + v dt + u dt^2 / 2, v + u dt)."""
    q, v = x[:, :1], x[:, 1:]
    return torch.cat([q + v * dt + 0.5 * u * dt**2, v + u * dt], 1)


def test_make_flow_is_the_exact_double_integrator_flow():
    system = DoubleIntegrator()
    flow = make_flow(system, StrategySimulation())
    x = torch.tensor([[0.5, -0.2], [-1.0, 0.7], [2.0, 0.0]], dtype=torch.float64)
    u = torch.tensor([[0.3], [-1.0], [0.0]], dtype=torch.float64)
    for dt in (0.05, 0.4, 1.3):
        got = flow(x, u, dt)
        assert got.dtype == torch.float64 and got.shape == (3, 2)
        torch.testing.assert_close(got, di_flow(x, u, dt), rtol=0, atol=1e-11)


@pytest.mark.parametrize("dt", [0.05, 0.3])
def test_sensitivity_vectors_of_the_double_integrator(dt):
    """Jacobian of the flow [[1, dt], [0, 1]]: p = (||(1, 0)||, ||(dt, 1)||) = (1, sqrt(1 + dt^2))."""
    flow = make_flow(DoubleIntegrator(), StrategySimulation())
    x = torch.tensor([[0.5, -0.2], [-1.0, 0.7]], dtype=torch.float64)
    u = torch.tensor([[0.3], [-1.0]], dtype=torch.float64)
    p = sensitivity_vectors(flow, x, u, dt, 1e-6)
    expected = torch.tensor([[1.0, np.sqrt(1 + dt**2)]] * 2, dtype=torch.float64)
    torch.testing.assert_close(p, expected, rtol=0, atol=1e-6)


C_FORCE, WIDTH = 10.0, 0.4


def force(q):
    """g(q) with g'(q) = 0.3 - q for q < 0.3 (falling to 0), C cos^2(pi (q - 1/2) / WIDTH) on
    |q - 1/2| < WIDTH / 2 (a bump peaking at q = 1/2), 0 after."""
    r = q.clamp(max=0.3)
    s = (q - 0.5).clamp(-WIDTH / 2, WIDTH / 2)
    return 0.3 * r - r**2 / 2 + C_FORCE * (s / 2 + WIDTH / (4 * np.pi) * torch.sin(2 * np.pi * s / WIDTH))


def force_slope(q):
    q = np.asarray(q)
    s = q - 0.5
    bump = np.where(np.abs(s) < WIDTH / 2, C_FORCE * np.cos(np.pi * s / WIDTH) ** 2, 0.0)
    return np.where(q < 0.3, 0.3 - q, 0.0) + bump


def bumped_flow(x, u, dt):
    """The double integrator with a position-dependent force, one explicit step: a closed form
    (q + v dt + u dt^2/2, v + dt (u + g(q))) whose Jacobian is [[1, dt], [dt g'(q), 1]]."""
    q, v = x[:, :1], x[:, 1:]
    return torch.cat([q + v * dt + 0.5 * u * dt**2, v + dt * (u + force(q))], 1)


def test_sensitivity_candidates_from_a_closed_form_flow_depend_on_delta_t_and_eps():
    # x_ref(t) = (t, 1) on [0, 1], sampled on 15 points t_i = i / 14; the force bump covers (0.3, 0.7)
    t = np.linspace(0.0, 1.0, 15)
    traj = trajectory(t, np.stack([t, np.ones_like(t)], 1))
    context = StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([5.0, 5.0]), flow=bumped_flow)
    dt = 0.05
    strategy = SensitivityStrategy(mu=0.1, grid_points=15)
    assert strategy.delta_t == dt and strategy.eps == 1e-6  # the method's settings
    assert strategy.observe(traj, context) == 2
    # p(t) = (sqrt(1 + (dt g'(t))^2), sqrt(1 + dt^2)); its norm falls to index 4 (t = 4/14, the last grid
    # point before the bump, g' = 0.3 - 4/14), then rises to its peak at t = 0.5 (index 7)
    p_peak = np.array([np.sqrt(1 + (dt * C_FORCE) ** 2), np.sqrt(1 + dt**2)])
    direction = p_peak / np.linalg.norm(p_peak)
    x_v = np.array([4 / 14, 1.0])
    got = np.array(sorted(c.x.tolist() for c in strategy.pool))
    np.testing.assert_allclose(got, sorted([x_v - 0.1 * direction, x_v + 0.1 * direction], key=list), atol=1e-6)
    for c in strategy.pool:
        np.testing.assert_allclose(c.x_ref, x_v, atol=1e-12)
    # the whole profile p(t_i) on the grid
    x_grid = torch.as_tensor(np.stack([t, np.ones_like(t)], 1))
    p = sensitivity_vectors(bumped_flow, x_grid, torch.zeros(15, 1, dtype=torch.float64), dt, 1e-6).numpy()
    np.testing.assert_allclose(p[:, 0], np.sqrt(1 + (dt * force_slope(t)) ** 2), atol=1e-6)
    np.testing.assert_allclose(p[:, 1], np.sqrt(1 + dt**2), atol=1e-8)


def test_sensitivity_strategy_passes_its_delta_t_to_the_flow():
    seen = []

    def flow(x, u, dt):
        seen.append(dt)
        return di_flow(x, u, dt)

    t = np.linspace(0.0, 1.0, 5)
    traj = trajectory(t, np.stack([t, np.ones_like(t)], 1))
    SensitivityStrategy(delta_t=0.07).observe(traj, StrategyContext(np.zeros(2), Box.symmetric([5, 5]), flow=flow))
    assert seen == [0.07]


# --- simulation: the tracking error of a known rollout --------------------------------
A_REF = np.array([[0.0, 1.0], [-4.0, -4.0]])  # reference: u = -(4 q + 4 v), double pole at -2
K_LEARNED = np.array([[1.0, 2.0]])  # learned law u = -(q + 2 v): double pole at -1
X0 = np.array([0.5, 0.0])
T_F = 4.0


def closed_loop(A, t, x0=X0):
    return np.stack([scipy.linalg.expm(A * s) @ x0 for s in t])


def test_make_rollout_is_the_closed_loop_of_the_approximator_mean():
    system = DoubleIntegrator()
    rollout = make_rollout(system, LinearLaw(K_LEARNED), system.control_box, StrategySimulation())
    t = np.linspace(0.0, T_F, 41)
    A = np.array([[0.0, 1.0], [-1.0, -2.0]])
    np.testing.assert_allclose(rollout(X0, t), closed_loop(A, t), atol=2e-5)
    np.testing.assert_allclose(rollout(np.array([0.0, 0.4]), t), closed_loop(A, t, [0.0, 0.4]), atol=2e-5)
    # a law that drives the state out of the (widened) box: rows after leaving it are dropped
    away = make_rollout(system, LinearLaw([[0.0, -5.0]]), system.control_box, StrategySimulation())
    x = away(np.array([4.0, 1.0]), t)  # u = +1 (clipped): q = 4 + t + t^2/2 reaches 5.25 at t ~ 1.0
    assert 5 < len(x) < 20
    np.testing.assert_allclose(x, np.stack([4 + t + t**2 / 2, 1 + t], 1)[: len(x)], atol=1e-6)


def test_simulation_candidate_from_a_known_rollout_starts_the_rollout_at_x_ref_0():
    """The learned law (pole -1) lags the reference (pole -2) from the same start: the deviation
    d(t) = (expm(A_K t) - expm(A_ref t)) x0 is zero at t = 0, rises to one interior peak and decays."""
    system = DoubleIntegrator()
    t_ref = np.linspace(0.0, T_F, 4001)
    reference = trajectory(t_ref, closed_loop(A_REF, t_ref))
    calls = []
    inner = make_rollout(system, LinearLaw(K_LEARNED), system.control_box, StrategySimulation(1e-10, 1e-12))

    def rollout(x_start, t):
        calls.append(np.array(x_start))
        return inner(x_start, t)

    context = StrategyContext(x0=X0, state_box=system.state_box, approximator=LinearLaw(K_LEARNED), rollout=rollout)
    strategy = SimulationStrategy(mu=0.1, grid_points=200)
    assert strategy.observe(reference, context) == 1
    np.testing.assert_allclose(calls[0], X0, atol=1e-12)
    t = np.linspace(0.0, T_F, 200)
    d = closed_loop(np.array([[0.0, 1.0], [-1.0, -2.0]]), t) - closed_loop(A_REF, t)
    peak = int(np.argmax(np.linalg.norm(d, axis=1)))
    assert 0 < peak < 199
    expected = X0 + 0.1 * d[peak] / np.linalg.norm(d[peak])  # the rise starts at t = 0 (d(0) = 0)
    np.testing.assert_allclose(strategy.pool[0].x, expected, atol=1e-5)
    np.testing.assert_allclose(strategy.pool[0].x_ref, X0, atol=1e-12)


# --- the variance-based choice: summed over outputs -----------------------------------
def test_choice_sums_the_variances_over_outputs():
    states = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    # output 0 alone, or the largest single output, would pick state 0; the sum picks state 2
    variances = np.array([[1.0, 0.0], [0.2, 0.3], [0.6, 0.6]])
    approx = PerOutputVariance(states, variances)
    np.testing.assert_allclose(summed_variance(approx, states), [1.0, 0.5, 1.2])
    candidates = [Candidate(s, s, "test") for s in states]
    assert pick_max_variance(candidates, approx) == 2
    # through a pool strategy: the pool is emptied in the order of the summed variance
    t = np.linspace(0.0, 1.0, 5)
    lam = np.zeros((5, 2))
    lam[2] = [1.0, 0.0]
    strategy = AdjointStrategy(mu=1.0)
    strategy.observe(trajectory(t, np.tile([0.0, 1.0], (5, 1)), costate=lam),
                     StrategyContext(np.zeros(2), Box.symmetric([5, 5])))
    # candidates (1, 1) and (-1, 1); variances: (1, 1) -> (1.0, 0.0), (-1, 1) -> (0.55, 0.5)
    approx = PerOutputVariance([[1.0, 1.0], [-1.0, 1.0]], [[1.0, 0.0], [0.55, 0.5]])
    ctx = StrategyContext(np.zeros(2), Box.symmetric([5, 5]), approximator=approx)
    np.testing.assert_allclose(strategy.propose(ctx).x, [-1.0, 1.0])
    np.testing.assert_allclose(strategy.propose(ctx).x, [1.0, 1.0])


def test_round_robin_yields_none_when_every_pool_is_empty():
    combo = RoundRobin([AdjointStrategy(), SimulationStrategy()])
    assert combo.propose(StrategyContext(np.zeros(2), Box.symmetric([1, 1]))) is None and len(combo) == 0


def test_uniform_ball_depends_on_its_seed():
    ctx = StrategyContext(np.zeros(3), Box.symmetric([1, 1, 1]))
    a = [UniformBallStrategy(seed=0).propose(ctx).x for _ in range(1)][0]
    b = UniformBallStrategy(seed=1).propose(ctx).x
    assert not np.allclose(a, b)


# --- nearest: the warm start ----------------------------------------------------------
def test_nearest_picks_the_closest_successful_trajectory():
    t = np.linspace(0.0, 1.0, 3)
    near_failed = trajectory(t, np.tile([0.1, 0.0], (3, 1)), success=False)
    a = trajectory(t, np.tile([1.0, 0.0], (3, 1)))
    b = trajectory(t, np.tile([0.0, -0.6], (3, 1)))
    stored = {"f": near_failed, "a": a, "b": b}
    assert nearest(stored, np.array([0.1, 0.0])) is b  # |(0.1, 0.6)| = 0.608 < |(0.9, 0)|; the failed one is skipped
    assert nearest(stored, np.array([0.9, -0.1])) is a
    assert nearest({"f": near_failed}, np.zeros(2)) is None and nearest({}, np.zeros(2)) is None


# --- state, resuming and the sampling strategies' exact values (mutation-checked) -----------------
BOX4 = Box.symmetric([1.0] * 4)


def ctx4(**kw):
    return StrategyContext(x0=np.zeros(4), state_box=BOX4, **kw)


def test_candidate_and_pool_state_round_trip():
    c = Candidate(np.array([0.1, 0.2]), np.array([0.0, 0.3]), "adjoint", "pulled")
    d = c.to_dict()
    assert d == {"x": [0.1, 0.2], "x_ref": [0.0, 0.3], "strategy": "adjoint", "correction": "pulled"}
    back = Candidate.from_dict(d)
    np.testing.assert_array_equal(back.x, c.x)
    np.testing.assert_array_equal(back.x_ref, c.x_ref)
    assert (back.strategy, back.correction) == ("adjoint", "pulled")
    strategy = AdjointStrategy()
    strategy.pool = [c, Candidate(np.array([1.0, 1.0]), np.array([1.0, 0.9]), "adjoint")]
    state = strategy.state_dict()
    assert list(state) == ["pool"] and len(state["pool"]) == 2
    clone = AdjointStrategy()
    clone.load_state_dict(state)
    assert [x.to_dict() for x in clone.pool] == state["pool"]
    clone.load_state_dict({})
    assert clone.pool == []


def test_round_robin_state_keeps_the_turn():
    combo = RoundRobin([HaltonStrategy(), UniformBallStrategy(seed=2), FixedStarts(starts=[[0.5, 0, 0, 0]])])
    assert combo.propose(ctx4()).strategy == "halton"
    state = combo.state_dict()
    assert state["turn"] == 1 and set(state["strategies"]) == {"halton", "uniform_ball", "fixed"}
    clone = RoundRobin([HaltonStrategy(), UniformBallStrategy(seed=2), FixedStarts(starts=[[0.5, 0, 0, 0]])])
    clone.load_state_dict(state)
    assert [clone.propose(ctx4()).strategy for _ in range(3)] == ["uniform_ball", "fixed", "halton"]
    fresh = RoundRobin([HaltonStrategy(), UniformBallStrategy(seed=2)])
    fresh.load_state_dict({})
    assert fresh.turn == 0
    with pytest.raises(ConfigError, match="at least one strategy"):
        RoundRobin([])


def uniform_ball_by_hand(seed, draw, radius, n):
    rng = np.random.default_rng([seed, draw])
    direction = rng.standard_normal(n)
    direction /= np.linalg.norm(direction)
    return radius * rng.uniform() ** (1.0 / n) * direction


def test_uniform_ball_values_and_resuming():
    ball = UniformBallStrategy(radius=0.3, seed=5)
    x0 = np.array([0.2, -0.1, 0.0, 0.0])
    context = StrategyContext(x0=x0, state_box=BOX4)
    got = [ball.propose(context) for _ in range(3)]
    for k, c in enumerate(got):
        np.testing.assert_allclose(c.x, x0 + uniform_ball_by_hand(5, k, 0.3, 4), rtol=1e-14)
        assert c.strategy == "uniform_ball" and c.correction == "none"
    assert ball.state_dict() == {"draws": 3}
    resumed = UniformBallStrategy(radius=0.3, seed=5)
    resumed.load_state_dict({"draws": 3})
    np.testing.assert_array_equal(resumed.propose(context).x, ball.propose(context).x)
    resumed.load_state_dict({})  # no state: from the first draw
    np.testing.assert_array_equal(resumed.propose(context).x, got[0].x)
    # near the box a draw is pulled towards x0 with the strategy's nu_max
    edge = StrategyContext(x0=np.array([0.99, 0, 0, 0]), state_box=BOX4)
    pulled = [c for c in (UniformBallStrategy(radius=0.3, seed=s).propose(edge) for s in range(8))
              if c.correction == "pulled"]
    assert pulled and all(bool(BOX4.contains(c.x)) for c in pulled)


def test_latin_hypercube_values():
    from scipy.stats import qmc

    lhs = LatinHypercubeStrategy(samples=4, half_width=0.2, seed=3)
    x0 = np.array([0.1, 0.0, -0.2, 0.0])
    context = StrategyContext(x0=x0, state_box=BOX4)
    got = np.stack([lhs.propose(context).x for _ in range(5)])
    first = qmc.LatinHypercube(d=4, seed=np.random.default_rng([3, 0])).random(4)
    second = qmc.LatinHypercube(d=4, seed=np.random.default_rng([3, 1])).random(4)
    np.testing.assert_allclose(got[:4], x0 + 0.2 * (2 * first - 1), rtol=1e-14)
    np.testing.assert_allclose(got[4], x0 + 0.2 * (2 * second[0] - 1), rtol=1e-14)
    assert lhs.propose(context).strategy == "latin_hypercube"


def test_fixed_starts_resume_and_errors():
    fixed = FixedStarts(starts=[[0.1, 0, 0, 0], [0.2, 0, 0, 0], [0.3, 0, 0]])
    fixed.load_state_dict({"draws": 1})
    c = fixed.propose(ctx4())
    np.testing.assert_allclose(c.x, [0.2, 0, 0, 0])
    assert c.strategy == "fixed" and len(fixed) == 1
    with pytest.raises(ShapeError, match=r"start 2 has shape \(3,\), expected \(4,\)"):
        fixed.propose(ctx4())


def test_goal_ball_values():
    goal = np.array([0.98, 0.0])
    ball = GoalBallStrategy(count=2, radius=0.05, nu_max=0.9)
    context = StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([1.0, 1.0]), x_goal=goal)
    first = ball.propose(context)
    # Halton point 1 in 2-D: (1/2, 1/3) -> (0, -1/3): direction (0, -1)
    np.testing.assert_allclose(first.x, goal + 0.05 * np.array([0.0, -1.0]), atol=1e-15)
    np.testing.assert_array_equal(first.x_ref, goal)
    assert (first.strategy, first.correction) == ("goal_ball", "none") and len(ball) == 1
    # Halton point 2: (1/4, 2/3) -> (-1/2, 1/3): inside the box
    second = ball.propose(context)
    h = np.array([-0.5, 1.0 / 3.0])
    np.testing.assert_allclose(second.x, goal + 0.05 * h / np.linalg.norm(h), atol=1e-15)
    assert ball.propose(context) is None and len(ball) == 0
    # a goal 0.02 from the bound: a draw past it is pulled back towards the goal
    edge = GoalBallStrategy(count=9, radius=0.05, nu_max=0.9)
    on_bound = StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([1.0, 1.0]), x_goal=np.array([0.98, 0.0]))
    seen = [edge.propose(on_bound) for _ in range(9)]
    assert any(c.correction == "pulled" for c in seen) and all(bool(on_bound.state_box.contains(c.x)) for c in seen)
    with pytest.raises(ConfigError, match="x_goal"):
        GoalBallStrategy().propose(StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([1.0, 1.0])))


def test_halton_state_restores_the_index():
    context = StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([1.0, 1.0]))
    third = HaltonStrategy(start_index=3)
    third.load_state_dict({})
    h3 = np.array([2 * 0.75 - 1, 2 * (1 / 9) - 1])  # point 3: (3/4, 1/9)
    np.testing.assert_allclose(third.propose(context).x, 0.3 * h3 / np.linalg.norm(h3), atol=1e-15)
    at_zero = HaltonStrategy()
    at_zero.load_state_dict({"index": 0})  # point 0 is the corner (-1, -1)
    np.testing.assert_allclose(at_zero.propose(context).x, 0.3 * np.array([-1.0, -1.0]) / np.sqrt(2), atol=1e-15)


class Unfitted(PerOutputVariance):
    is_fitted = False


class NoFlag:
    """A posterior without an is_fitted flag counts as fitted."""

    def __init__(self, inner):
        self.inner = inner

    def posterior(self, x):
        assert x.dtype == torch.float64
        return self.inner.posterior(x)


def test_choice_without_a_fitted_approximator_takes_the_first():
    states = np.array([[0.0, 0.0], [1.0, 0.0]])
    variances = np.array([[0.1, 0.1], [1.0, 1.0]])
    candidates = [Candidate(s, s, "test") for s in states]
    assert pick_max_variance(candidates, Unfitted(states, variances)) == 0
    assert pick_max_variance(candidates, None) == 0
    assert pick_max_variance(candidates, NoFlag(PerOutputVariance(states, variances))) == 1
    assert summed_variance(NoFlag(PerOutputVariance(states, variances)), states.astype(np.float32)).shape == (2,)


def test_strategies_without_a_pool_observe_nothing():
    t = np.linspace(0.0, 1.0, 3)
    context = StrategyContext(np.zeros(2), Box.symmetric([1, 1]))
    assert HaltonStrategy().observe(trajectory(t, np.zeros((3, 2))), context) == 0


def test_peak_prominence_is_used():
    # a prominence threshold above the signal's range admits no peak
    t = np.linspace(0.0, 1.0, 15)
    traj = trajectory(t, np.stack([t, np.ones_like(t)], 1))
    context = StrategyContext(x0=np.zeros(2), state_box=Box.symmetric([5.0, 5.0]), flow=bumped_flow)
    assert SensitivityStrategy(peak_prominence=1.01).observe(traj, context) == 0
    lam = np.zeros((15, 2))
    lam[7] = [1.0, 0.0]
    assert AdjointStrategy(peak_prominence=1.01).observe(trajectory(t, np.zeros((15, 2)), costate=lam), context) == 0


def test_peak_rules_edge_cases():
    from torchtraj.strategies import distinguished_peak, make_feasible, rising_start

    assert distinguished_peak([0.0, 1.0, 0.0]) == 1  # three samples can hold an interior peak
    # prominence exactly 0.1 x range (1.0 of 10): qualifies (the rule is "at least")
    assert distinguished_peak([10.0, 0.0, 1.0, 0.0, 10.0]) == 2
    assert rising_start([1.0, 2.0, 3.0, 0.0], 2) == 0  # the rise starts at the first sample, not before it
    # feasibility: the pull is the excess over the step (here 0.5 / 2), a component on its bound needs none
    fixed = make_feasible([2.5, 0.0], [0.5, 0.0], Box.symmetric([2.0, 2.0]))
    assert fixed.how == "pulled" and fixed.nu == pytest.approx(0.25)
    np.testing.assert_allclose(fixed.x, [2.0, 0.0])
    on_bound = make_feasible([2.0, 2.5], [2.0, 1.5], Box.symmetric([2.0, 2.0]))
    assert on_bound.how == "pulled" and on_bound.nu == pytest.approx(0.5)


def test_sensitivity_vectors_with_two_controls():
    def flow(x, u, dt):  # x' = x + dt (u_1 x_2, u_2 x_1): Jacobian [[1, dt u_1], [dt u_2, 1]]
        return x + dt * torch.stack([u[:, 0] * x[:, 1], u[:, 1] * x[:, 0]], 1)

    x = torch.tensor([[0.3, -0.2]], dtype=torch.float64)
    u = torch.tensor([[2.0, -3.0]], dtype=torch.float64)
    p = sensitivity_vectors(flow, x, u, 0.1, 1e-6)
    torch.testing.assert_close(p, torch.tensor([[np.hypot(1, 0.3), np.hypot(0.2, 1)]], dtype=torch.float64),
                               rtol=0, atol=1e-8)


def test_simulation_strategy_with_a_rollout_that_stops_early_and_unfitted_models():
    t_ref = np.linspace(0.0, T_F, 4001)
    reference = trajectory(t_ref, closed_loop(A_REF, t_ref))
    system = DoubleIntegrator()
    full = make_rollout(system, LinearLaw(K_LEARNED), system.control_box, StrategySimulation())

    def stops(x_start, t):  # as if the simulation left the box at t = 3
        return full(x_start, t)[t <= 3.0]

    context = StrategyContext(x0=X0, state_box=system.state_box, approximator=LinearLaw(K_LEARNED), rollout=stops)
    strategy = SimulationStrategy(mu=0.1, grid_points=200)
    assert strategy.observe(reference, context) == 1  # the deviation's peak lies before t = 3
    unfitted = StrategyContext(X0, system.state_box, approximator=Unfitted([[0, 0]], [[1, 1]]), rollout=stops)
    assert SimulationStrategy().observe(reference, unfitted) == 0
    flagless = StrategyContext(X0, system.state_box, approximator=object(), rollout=stops)
    assert SimulationStrategy().observe(reference, flagless) == 1
    assert SimulationStrategy(peak_prominence=1.01).observe(reference, context) == 0


def test_feasibility_pull_moves_every_component_towards_the_reference():
    from torchtraj.strategies import make_feasible

    box = Box.symmetric([2.0, 2.0])
    fixed = make_feasible([2.5, 0.0], [0.5, 1.0], box)  # nu = 0.5 / 2: (2.0, 0.25)
    np.testing.assert_allclose(fixed.x, [2.0, 0.25])
    assert make_feasible([-2.0, 2.5], [-2.0, 1.5], box).how == "pulled"  # on the lower bound already
    exact = make_feasible([2.5, 0.0], [1.5, 0.0], box, nu_max=0.5)  # needs exactly nu_max
    assert exact.how == "pulled" and exact.nu == pytest.approx(0.5)


def test_adjoint_components_use_the_prominence():
    lam = np.zeros((15, 2))
    lam[7] = [1.0, 0.0]
    strategy = AdjointStrategy(signal="components", peak_prominence=1.01)
    assert strategy.peak_indices(lam) == [] and AdjointStrategy(signal="components").peak_indices(lam) == [7]
