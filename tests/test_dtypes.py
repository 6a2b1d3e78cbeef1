"""Dtypes follow torch: mixed floating inputs promote as torch.result_type does (dynamics, approximators,
policies); non-float, non-finite and wrong-shape inputs keep their typed errors.  And the README's
``closed_loop(handover=True)`` works for every system that declares its positions."""

import numpy as np
import pytest
import torch

from approximators import ExactGP
from torchtraj.errors import DTypeError, NonFiniteError, ShapeError
from torchtraj.policy import TrainedPolicy
from torchtraj.simulation import LinearFeedback, SwitchedPolicy, simulate
from torchtraj.systems import DoubleIntegrator, ManutecR3, Pendulum

F32, F64 = torch.float32, torch.float64


@pytest.mark.parametrize("system", [ManutecR3(), Pendulum()], ids=lambda s: type(s).__name__)
def test_dynamics_promote_mixed_floating_inputs(system):
    rng = np.random.default_rng(0)
    x = torch.tensor(rng.uniform(-0.5, 0.5, (5, system.n_x)), dtype=F64)
    u = torch.tensor(rng.uniform(-1, 1, (5, system.n_u)), dtype=F32)
    mixed = system.dynamics(x, u)
    assert mixed.dtype == torch.result_type(x, u) == F64
    torch.testing.assert_close(mixed, system.dynamics(x, u.double()), rtol=0, atol=0)
    assert system.dynamics(x.float(), u).dtype == F32  # both float32: float32


def test_dynamics_keep_the_typed_errors():
    robot = ManutecR3()
    with pytest.raises(DTypeError):
        robot.dynamics([["a"] * 6], torch.zeros(1, 3))
    with pytest.raises(DTypeError, match="complex"):
        robot.dynamics(torch.zeros(6), torch.zeros(3, dtype=torch.complex64))
    with pytest.raises(NonFiniteError):
        robot.dynamics(torch.zeros(6, dtype=F32), torch.full((3,), float("inf")))
    with pytest.raises(ShapeError):
        robot.dynamics(torch.zeros(6, dtype=F32), torch.zeros(4))


def _data(n=30, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 2))
    return x, np.sin(x[:, :1] * 2) + 0.3 * x[:, 1:]


def test_approximator_fit_promotes_mixed_pairs_and_predictions_follow_the_input():
    x, u = _data()
    mixed = ExactGP(max_iter=30)
    mixed.fit(torch.tensor(x, dtype=F32), torch.tensor(u, dtype=F64))
    same = ExactGP(max_iter=30)
    same.fit(torch.tensor(x, dtype=F32).double(), torch.tensor(u, dtype=F64))
    q = torch.tensor(x[:5], dtype=F64)
    torch.testing.assert_close(mixed.predict_mean(q), same.predict_mean(q))
    assert mixed.predict_mean(q.float()).dtype == F32
    with pytest.raises(ShapeError):
        mixed.predict_mean(q[:, :1])
    with pytest.raises(NonFiniteError):
        mixed.predict_mean(torch.full((1, 2), float("nan")))
    with pytest.raises(DTypeError):
        mixed.fit([["a", "b"]], [[0.0]])


def _trained(system, seed=2):
    """A real GP fitted to a linear feedback around the system's goal (a stand-in learned policy)."""
    problem = system.point_to_point()
    rng = np.random.default_rng(seed)
    x = problem.x_goal + rng.uniform(-1, 1, (40, system.n_x))
    u = problem.u_goal - 0.5 * (x - problem.x_goal)[:, : system.n_u]
    approx = ExactGP(max_iter=30)
    approx.fit(torch.tensor(x), torch.tensor(u))
    return TrainedPolicy(approx, system, problem)


@pytest.mark.parametrize("system", [DoubleIntegrator(), Pendulum()], ids=lambda s: type(s).__name__)
def test_the_readme_closed_loop_with_handover_works_for_small_systems(system):
    policy = _trained(system)
    closed = policy.closed_loop(handover=True)  # as in the README
    assert isinstance(closed, SwitchedPolicy)
    assert closed.pi.joint_indices == system.position_indices
    assert 0 < closed.c_in < closed.c_out
    goal = policy.problem.x_goal
    x0 = torch.tensor(goal + 0.5 * closed.c_in * np.ones(system.n_x))[None]  # inside the hand-over ball
    res = simulate(system, closed, x0, 30.0, goal=goal, reach_tol=1e-3)
    assert res.event == ["reached_goal"]  # the PI controller designed for this system brings it home


def test_policies_promote_like_torch():
    system = DoubleIntegrator()
    policy = _trained(system)
    x = torch.tensor([[0.3, -0.2]], dtype=F32)
    assert policy(x).dtype == F32 and policy(x.double()).dtype == F64
    torch.testing.assert_close(policy(x).double(), policy(x.double()), rtol=1e-5, atol=1e-6)
    feedback = LinearFeedback(torch.tensor([[1.0, 2.0]], dtype=F64), [0.0, 0.0], [0.0])
    assert feedback(0.0, x).dtype == F32
    with pytest.raises(ShapeError):
        policy(torch.zeros(1, 3))
    with pytest.raises(DTypeError):
        policy([["a", "b"]])
