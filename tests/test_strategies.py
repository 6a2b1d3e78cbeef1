"""Start-state strategies on hand-made inputs with known answers."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.strategies import (
    AdjointStrategy,
    FixedStarts,
    GoalBallStrategy,
    HaltonStrategy,
    LatinHypercubeStrategy,
    RoundRobin,
    SensitivityStrategy,
    SimulationStrategy,
    StrategyContext,
    UniformBallStrategy,
    distinguished_peak,
    make_feasible,
    qualifying_peaks,
    rising_start,
)

N = 4
BOX = Box.symmetric([2.0] * N)


def line_trajectory(t, costate=None):
    """x_ref(t) = (t, 0, 0, 0), u = 0, on grid t (linear interpolation)."""
    t = np.asarray(t, dtype=np.float64)
    x = np.zeros((t.size, N))
    x[:, 0] = t
    costate = np.zeros((t.size, N)) if costate is None else costate
    return Trajectory(t=t, x=x, u=np.zeros((t.size, 1)), costate=costate, x_start=x[0], final_time=float(t[-1]),
                      cost=1.0, success=True, status="Solve_Succeeded", method="trapezoidal")


class VarianceByDistance:
    """Stand-in approximator: variance grows with the distance from ``centre``."""

    is_fitted = True

    def __init__(self, centre):
        self.centre = torch.as_tensor(centre, dtype=torch.float64)

    def posterior(self, x):
        d2 = ((x - self.centre) ** 2).sum(-1, keepdim=True)
        return SimpleNamespace(variance=d2.expand(-1, 2), mean=torch.zeros(x.shape[0], 2))


def ctx(**kw):
    return StrategyContext(x0=np.zeros(N), state_box=BOX, **kw)


# --- peak rules -----------------------------------------------------------------------
def test_distinguished_peak_and_rising_start():
    s = np.array([1.0, 1.0, 1.0, 2.0, 5.0, 9.0, 4.0, 3.0, 4.0, 3.0])
    assert distinguished_peak(s) == 5
    assert rising_start(s, 5) == 2  # s[1] == s[2]: the strict rise starts at index 2
    assert qualifying_peaks(s) == [5, 8]  # prominence of index 8 is 1.0 >= 0.1 * range 8
    assert qualifying_peaks(s, prominence=0.13) == [5]
    # monotone or end-point maxima are not interior peaks; a tiny bump is below the prominence rule
    assert distinguished_peak(np.arange(10.0)) is None
    assert distinguished_peak(np.array([0.0, 10.0, 9.99, 10.0 + 1e-3, 20.0])) is None
    assert distinguished_peak(np.ones(5)) is None


# --- feasibility (eq. 9) ----------------------------------------------------------------
def test_feasibility_pulls_back_towards_reference():
    x_ref = np.array([1.5, 0.0, 0.0, 0.0])
    fixed = make_feasible([2.5, 0.0, 0.0, 0.0], x_ref, BOX)
    assert fixed.how == "pulled"
    np.testing.assert_allclose(fixed.nu, 0.5)  # 2.5 + nu (1.5 - 2.5) = 2.0
    np.testing.assert_allclose(fixed.x, [2.0, 0, 0, 0])
    two_bounds = make_feasible([2.2, -2.6, 0, 0], [1.0, -1.0, 0, 0], BOX)
    np.testing.assert_allclose(two_bounds.nu, 0.375)  # the lower bound of x2 needs the larger nu
    assert bool(BOX.contains(two_bounds.x))


def test_feasibility_falls_back_to_clipping_and_keeps_inside_states():
    far = make_feasible([9.0, 0.0, 0.0, 0.0], [1.9, 0.0, 0.0, 0.0], BOX)  # needs nu ~ 0.99 > 0.7
    assert far.how == "clipped"
    np.testing.assert_allclose(far.x, [2.0, 0, 0, 0])
    inside = make_feasible([0.5, 0.5, 0, 0], [0, 0, 0, 0], BOX)
    assert inside.how == "none" and inside.nu == 0.0
    outside_ref = make_feasible([3.0, 0, 0, 0], [2.5, 0, 0, 0], BOX)
    assert outside_ref.how == "clipped"


# --- adjoint --------------------------------------------------------------------------
def test_adjoint_candidates_at_costate_peak():
    t = np.linspace(0.0, 1.0, 41)
    direction = np.array([0.0, 3.0, 4.0, 0.0]) / 5.0
    lam = np.exp(-((t - 0.5) ** 2) / 0.005)[:, None] * direction + 0.01
    strategy = AdjointStrategy(mu=0.1)
    assert strategy.observe(line_trajectory(t, lam), ctx()) == 2
    x_ref = np.array([0.5, 0, 0, 0])
    got = sorted(c.x.tolist() for c in strategy.pool)
    unit = (lam[20] / np.linalg.norm(lam[20]))
    expected = sorted([(x_ref + 0.1 * unit).tolist(), (x_ref - 0.1 * unit).tolist()])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert strategy.observe(line_trajectory(t, np.ones((41, N))), ctx()) == 0  # flat: no peak


def test_pool_choice_is_by_largest_variance_and_removes_the_candidate():
    t = np.linspace(0.0, 1.0, 41)
    lam = np.exp(-((t - 0.5) ** 2) / 0.005)[:, None] * np.array([0.0, 1.0, 0.0, 0.0])
    strategy = AdjointStrategy(mu=0.1)
    strategy.observe(line_trajectory(t, lam), ctx())
    context = ctx(approximator=VarianceByDistance([0.5, -1.0, 0.0, 0.0]))
    first = strategy.propose(context)
    np.testing.assert_allclose(first.x, [0.5, 0.1, 0, 0])  # farther from the low-variance centre
    second = strategy.propose(context)
    np.testing.assert_allclose(second.x, [0.5, -0.1, 0, 0])
    assert strategy.propose(context) is None and len(strategy) == 0


# --- sensitivity ----------------------------------------------------------------------
def bump(q):
    inside = (q - 0.5).abs() < 0.2
    return torch.where(inside, torch.cos(torch.pi * (q - 0.5) / 0.4) ** 2, torch.zeros_like(q))


def bump_flow(x, u, dt):
    """M(x) = (x_1, (1 + b(x_1)) x_2, ...): on x_ref = (t, 0, 0, 0) the sensitivity vector is
    p = (1, 1 + b, 1 + b, 1 + b), peaking where the bump peaks (x_1 = 0.5)."""
    return torch.cat([x[:, :1], x[:, 1:] * (1.0 + bump(x[:, :1]))], 1)


def test_sensitivity_candidates_at_the_peak_direction_from_where_the_rise_starts():
    strategy = SensitivityStrategy(mu=0.1, grid_points=15)
    t = np.linspace(0.0, 1.0, 15)
    assert strategy.observe(line_trajectory(t), ctx(flow=bump_flow)) == 2
    # grid t_i = i / 14: the bump is zero up to i = 4 (0.2857 < 0.3), peaks at i = 7 (0.5)
    x_v = np.array([4 / 14, 0, 0, 0])
    direction = np.array([1.0, 2.0, 2.0, 2.0]) / np.sqrt(13.0)  # p(t_p) with b = 1
    got = sorted(c.x.tolist() for c in strategy.pool)
    expected = sorted([(x_v + 0.1 * direction).tolist(), (x_v - 0.1 * direction).tolist()])
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_sensitivity_needs_a_flow():
    with pytest.raises(ConfigError, match="flow"):
        SensitivityStrategy().observe(line_trajectory(np.linspace(0, 1, 5)), ctx())


# --- simulation -----------------------------------------------------------------------
def test_simulation_candidate_where_the_deviation_starts_rising():
    direction = np.array([0.0, 0.6, 0.0, -0.8])

    def rollout(x_start, t):
        rise = np.clip((t - 0.3) / 0.3, 0.0, None)
        f = np.where(t <= 0.6, rise, np.clip(1.0 - (t - 0.6) / 0.2, 0.1, None))
        x = np.zeros((t.size, N))
        x[:, 0] = t
        return x + 0.05 * f[:, None] * direction

    strategy = SimulationStrategy(mu=0.1, grid_points=201)
    context = ctx(rollout=rollout, approximator=VarianceByDistance(np.zeros(N)))
    assert strategy.observe(line_trajectory(np.linspace(0, 1, 11)), context) == 1
    t = np.linspace(0, 1, 201)
    v = int(np.flatnonzero(t <= 0.3 + 1e-12)[-1])  # last grid time with zero deviation
    np.testing.assert_allclose(strategy.pool[0].x, np.array([t[v], 0, 0, 0]) + 0.1 * direction, atol=1e-12)
    # before any approximator is fitted there is nothing to simulate
    assert SimulationStrategy().observe(line_trajectory(np.linspace(0, 1, 11)), ctx(rollout=rollout)) == 0


# --- Halton and the baselines ---------------------------------------------------------
def radical_inverse(i, base):
    value, f = 0.0, 1.0 / base
    while i:
        value += f * (i % base)
        i //= base
        f /= base
    return value


def test_halton_gives_the_first_points_of_the_sequence_in_every_orthant():
    strategy = HaltonStrategy(mu=0.3)
    context = StrategyContext(x0=np.array([0.0, -1.5, 0.0, 0.0, 0.0, 0.0]), state_box=Box.symmetric([3.0] * 6))
    primes = [2, 3, 5, 7, 11, 13]
    signs = set()
    for i in range(1, 9):
        h = 2.0 * np.array([radical_inverse(i, b) for b in primes]) - 1.0
        candidate = strategy.propose(context)
        np.testing.assert_allclose(candidate.x, context.x0 + 0.3 * h / np.linalg.norm(h), rtol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(candidate.x - context.x0), 0.3)
        signs.add(tuple(np.sign(h[:2])))
    assert len(signs) >= 3  # not confined to one orthant
    state = strategy.state_dict()
    again = HaltonStrategy(mu=0.3)
    again.load_state_dict(state)
    np.testing.assert_allclose(again.propose(context).x, strategy.propose(context).x)


def test_halton_candidate_outside_the_box_is_pulled_towards_x0():
    strategy = HaltonStrategy(mu=0.5)
    context = StrategyContext(x0=np.array([0.0, 1.9, 0.0, 0.0]), state_box=Box.symmetric([2.0] * 4))
    seen = [strategy.propose(context) for _ in range(6)]
    assert all(bool(context.state_box.contains(c.x)) for c in seen)
    assert any(c.correction != "none" for c in seen)


def test_uniform_ball_and_latin_hypercube_are_seeded_and_inside():
    context = ctx()
    a = [UniformBallStrategy(radius=0.3, seed=3).propose(context).x for _ in range(1)]
    ball = UniformBallStrategy(radius=0.3, seed=3)
    xs = np.stack([ball.propose(context).x for _ in range(200)])
    np.testing.assert_allclose(xs[0], a[0])
    assert np.linalg.norm(xs, axis=1).max() <= 0.3 + 1e-12
    assert np.linalg.norm(xs, axis=1).mean() > 0.3 * 0.7  # volume concentrates at the rim in 4-D
    lhs = LatinHypercubeStrategy(samples=10, half_width=0.2, seed=1)
    pts = np.stack([lhs.propose(context).x for _ in range(10)])
    for j in range(N):  # one point per stratum in every coordinate
        strata = np.floor((pts[:, j] + 0.2) / 0.04).astype(int)
        assert sorted(strata.tolist()) == list(range(10))


# --- combination ----------------------------------------------------------------------
def test_round_robin_takes_turns_and_skips_empty_pools():
    t = np.linspace(0.0, 1.0, 41)
    lam = np.exp(-((t - 0.5) ** 2) / 0.005)[:, None] * np.array([0.0, 1.0, 0.0, 0.0])
    combo = RoundRobin([AdjointStrategy(), SensitivityStrategy(), HaltonStrategy()])
    context = ctx(flow=lambda x, u, dt: x)  # identity flow: no sensitivity peak, empty pool
    combo.observe(line_trajectory(t, lam), context)
    assert combo.pool_sizes() == {"adjoint": 2, "sensitivity": 0, "halton": 0}
    order = [combo.propose(context).strategy for _ in range(5)]
    assert order == ["adjoint", "halton", "adjoint", "halton", "halton"]
    clone = RoundRobin([AdjointStrategy(), SensitivityStrategy(), HaltonStrategy()])
    clone.load_state_dict(combo.state_dict())
    np.testing.assert_allclose(clone.propose(context).x, combo.propose(context).x)
    with pytest.raises(ConfigError, match="unique"):
        RoundRobin([HaltonStrategy(), HaltonStrategy()])


def test_fixed_starts_and_goal_ball():
    fixed = FixedStarts(starts=[[0.1, 0, 0, 0], [5.0, 0, 0, 0]])
    context = ctx()
    np.testing.assert_allclose(fixed.propose(context).x, [0.1, 0, 0, 0])
    far = fixed.propose(context)
    assert far.correction != "none" and bool(BOX.contains(far.x))
    assert fixed.propose(context) is None and len(fixed) == 0
    goal = np.array([1.0, -1.0, 0.0, 0.0])
    ball = GoalBallStrategy(count=3, radius=0.05)
    context = StrategyContext(x0=np.zeros(N), state_box=BOX, x_goal=goal)
    got = [ball.propose(context) for _ in range(4)]
    assert got[-1] is None
    for c in got[:3]:
        np.testing.assert_allclose(np.linalg.norm(c.x - goal), 0.05)
    assert len({tuple(c.x) for c in got[:3]}) == 3


def test_adjoint_on_components_finds_peaks_the_norm_hides():
    t = np.linspace(0.0, 1.0, 41)
    # lambda_1 rises where lambda_2 falls: the norm is constant, each component has an interior peak
    a = np.exp(-((t - 0.3) ** 2) / 0.01)
    lam = np.stack([np.sqrt(1 + a), np.sqrt(2 - a), np.zeros_like(t), np.zeros_like(t)], 1)
    assert AdjointStrategy().observe(line_trajectory(t, lam), ctx()) == 0
    strategy = AdjointStrategy(signal="components")
    assert strategy.peak_indices(lam) == [12]  # t = 0.3 (lambda_2's minimum is not a peak)
    assert strategy.observe(line_trajectory(t, lam), ctx()) == 2
    with pytest.raises(ConfigError, match="signal"):
        AdjointStrategy(signal="max")


class _Fitted:
    is_fitted = True


def test_dagger_proposes_the_state_a_lead_time_before_the_earliest_box_exit():
    """Closed-form rollouts x(t) = x_start + t c_b with speeds c_b: the fastest one leaves the
    box |x_0| <= 1 first, at t = (1 - x_start) / c; the candidate is its state `lead` earlier."""
    from torchtraj.strategies import DAggerStrategy

    box = Box.symmetric([1.0, 1.0])
    speeds = np.array([0.5, 4.0, 2.0, 1.0])

    def rollout(starts, t):
        x = starts[:, None, :] + t[None, :, None] * np.stack([speeds, np.zeros(4)], 1)[:, None, :]
        x[np.abs(x).max(-1) > 1.05] = np.nan  # the simulator's widened box
        return x

    strategy = DAggerStrategy(probes=4, radius=0.2, r_min=0.2, horizon=1.0, lead=0.1, margin=0.0,
                              grid_points=1001)
    ctx = StrategyContext(x0=np.zeros(2), state_box=box, approximator=_Fitted(), x_goal=np.zeros(2),
                          rollout=rollout)
    starts = strategy.probe_starts(ctx)
    np.testing.assert_allclose(np.linalg.norm(starts, axis=1), 0.2)
    candidate = strategy.propose(ctx)
    t_exit = (1.05 - starts[1, 0]) / 4.0  # the fastest probe exits first
    expected = starts[1] + (np.floor(t_exit * 1000) / 1000 - 0.1) * np.array([4.0, 0.0])
    np.testing.assert_allclose(candidate.x, expected, atol=1e-12)
    np.testing.assert_allclose(candidate.x_ref, starts[1])
    assert candidate.strategy == "dagger" and strategy.draws == 1
    # the next draw uses other probes; the run seed changes them too
    assert not np.allclose(strategy.probe_starts(ctx), starts)
    other = DAggerStrategy(probes=4, radius=0.2, r_min=0.2).probe_starts(
        StrategyContext(x0=np.zeros(2), state_box=box, seed=1))
    assert not np.allclose(other, starts)


def test_dagger_without_an_exit_takes_the_closest_approach_of_the_worst_rollout():
    from torchtraj.strategies import DAggerStrategy

    box = Box.symmetric([1.0, 1.0])

    def rollout(starts, t):  # every rollout halves its distance to the goal, then drifts back out
        s = np.minimum(t, 0.5)[None, :, None] - np.maximum(t - 0.5, 0)[None, :, None]
        return starts[:, None, :] * (1 - s) * np.array([1.0, 1.0])

    strategy = DAggerStrategy(probes=3, radius=0.3, r_min=0.1, horizon=1.0, grid_points=101, margin=0.0)
    ctx = StrategyContext(x0=np.zeros(2), state_box=box, approximator=_Fitted(), x_goal=np.zeros(2),
                          rollout=rollout)
    starts = strategy.probe_starts(ctx)
    candidate = strategy.propose(ctx)
    worst = int(np.argmax(np.linalg.norm(starts, axis=1)))
    np.testing.assert_allclose(candidate.x, 0.5 * starts[worst], atol=1e-12)
