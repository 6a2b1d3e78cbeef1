"""Systems: reference values, torch/CasADi parity, batching, gradients, dtypes, errors."""

import csv
import os

import casadi as ca
import numpy as np
import pytest
import torch

from torchtraj.errors import DTypeError, NonFiniteError, ShapeError, TorchTrajError
from torchtraj.systems import SYSTEMS, ManutecR3, make_system, system_name

from .conftest import DATA


def random_points(system, rng, n):
    lo, hi = system.state_box.lower, system.state_box.upper
    ulo, uhi = system.control_box.lower, system.control_box.upper
    return rng.uniform(lo, hi, (n, system.n_x)), rng.uniform(ulo, uhi, (n, system.n_u))


ALL = [pytest.param(make_system(name), id=name) for name in SYSTEMS] + [
    pytest.param(ManutecR3(load_mass=12.5), id="manutec_r3_loaded")
]


def test_manutec_r3_matches_every_reference_row():
    with open(os.path.join(DATA, "manutec_r3_dynamics.csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 240
    worst = 0.0
    for row in rows:
        x = [float(row[k]) for k in ("q1", "q2", "q3", "qd1", "qd2", "qd3")]
        u = [float(row[k]) for k in ("u1", "u2", "u3")]
        ref = np.array([float(row[k]) for k in ("qdd1", "qdd2", "qdd3")])
        xdot = ManutecR3(float(row["load_mass"])).dynamics(x, u).numpy()
        np.testing.assert_array_equal(xdot[:3], x[3:])
        worst = max(worst, float(np.max(np.abs(xdot[3:] - ref) / np.abs(ref))))
    assert worst < 1e-9


@pytest.mark.parametrize("system", ALL)
def test_torch_and_casadi_agree(system, rng):
    x, u = random_points(system, rng, 50)
    torch_out = system.dynamics(x, u).numpy()
    f = system.casadi_dynamics()
    assert isinstance(f, ca.Function) and f.is_a("SXFunction")
    casadi_out = np.array(f.map(50)(x.T, u.T)).T
    np.testing.assert_allclose(torch_out, casadi_out, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("system", ALL)
def test_batched_equals_looped_and_broadcasts(system, rng):
    x, u = random_points(system, rng, 12)
    batched = system.dynamics(torch.tensor(x).reshape(3, 4, -1), torch.tensor(u).reshape(3, 4, -1))
    assert batched.shape == (3, 4, system.n_x)
    looped = torch.stack([system.dynamics(x[i], u[i]) for i in range(12)])
    torch.testing.assert_close(batched.reshape(12, -1), looped, rtol=0, atol=0)
    # one control broadcast against many states
    broadcast = system.dynamics(torch.tensor(x), torch.tensor(u[0]))
    torch.testing.assert_close(broadcast[5], system.dynamics(x[5], u[0]))


@pytest.mark.parametrize("system", ALL)
def test_autograd_jacobian_matches_casadi_and_linearize(system, rng):
    x, u = random_points(system, rng, 3)
    A, B = system.linearize(x, u)
    assert A.shape == (3, system.n_x, system.n_x) and B.shape == (3, system.n_x, system.n_u)
    for i in range(3):
        jx, ju = torch.autograd.functional.jacobian(
            system.dynamics, (torch.tensor(x[i]), torch.tensor(u[i]))
        )
        np.testing.assert_allclose(jx.numpy(), A[i], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ju.numpy(), B[i], rtol=1e-10, atol=1e-10)
    # and against central finite differences of the torch dynamics
    h = 1e-6
    fd = np.stack([(system.dynamics(x[0] + h * e, u[0]) - system.dynamics(x[0] - h * e, u[0])).numpy() / (2 * h)
                   for e in np.eye(system.n_x)], axis=1)
    np.testing.assert_allclose(fd, A[0], rtol=1e-5, atol=1e-5)


def test_manutec_mass_matrix_derivatives_match_autograd(rng):
    robot = ManutecR3(load_mass=7.0)
    from torchtraj.systems import ops

    def mass(q):
        M, _ = robot.mass_matrix_terms(list(q), ops.TORCH)
        return torch.stack([torch.stack([torch.as_tensor(c, dtype=q.dtype) for c in row]) for row in M])

    for q in rng.uniform(-2, 2, (5, 3)):
        q = torch.tensor(q)
        M = mass(q)
        torch.testing.assert_close(M, M.T)
        assert bool((torch.linalg.eigvalsh(M) > 0).all())
        dM_auto = torch.autograd.functional.jacobian(mass, q)  # (3, 3, i)
        _, dM = robot.mass_matrix_terms(list(q), ops.TORCH)
        for i in range(3):
            hand = torch.stack([torch.stack([torch.as_tensor(c, dtype=q.dtype) for c in row]) for row in dM[i]])
            torch.testing.assert_close(hand, dM_auto[..., i], rtol=1e-12, atol=1e-12)


def test_manutec_goal_is_held_by_u_goal():
    robot = ManutecR3()
    xdot = robot.dynamics(robot.x_goal, robot.u_goal)
    assert float(xdot.abs().max()) < 1e-12
    assert bool(robot.control_box.contains(robot.u_goal))
    problem = robot.point_to_point()
    np.testing.assert_array_equal(problem.x_start, [0, -1.5, 0, 0, 0, 0])
    np.testing.assert_array_equal(problem.x_goal, [1, -1.95, 1, 0, 0, 0])
    np.testing.assert_array_equal(robot.state_box.upper, [2.97, 2.01, 2.86, 3.1, 1.5, 5.2])
    assert problem.time_weight == 1.0 and np.allclose(problem.R, 1e-3 * np.eye(3))


def test_pendulum_closed_form():
    p = make_system("pendulum", damping=0.0)
    xdot = p.dynamics([np.pi / 2, 0.3], [1.0])
    np.testing.assert_allclose(xdot.numpy(), [0.3, 1.0 - 9.81], rtol=1e-14)
    np.testing.assert_allclose(p.dynamics(p.point_to_point().x_goal, p.point_to_point().u_goal).numpy(), 0,
                               atol=1e-12)


def test_cartpole_upright_equilibrium_and_energy_free_swing():
    cp = make_system("cartpole")
    np.testing.assert_allclose(cp.dynamics([0, 0, 0, 0], [0]).numpy(), 0)
    # lagrangian check: the pole angular acceleration with the cart held (huge cart mass) is g/l sin(theta)
    heavy = make_system("cartpole", cart_mass=1e12)
    out = heavy.dynamics([0, 0.4, 0, 0], [0]).numpy()
    np.testing.assert_allclose(out[3], 9.81 / 0.5 * np.sin(0.4), rtol=1e-9)


@pytest.mark.parametrize("system", ALL)
def test_dtype_and_device_follow_input(system):
    x32 = torch.zeros(4, system.n_x, dtype=torch.float32)
    u32 = torch.zeros(4, system.n_u, dtype=torch.float32)
    assert system.dynamics(x32, u32).dtype == torch.float32
    assert system.dynamics(np.zeros(system.n_x), [0.0] * system.n_u).dtype == torch.float64
    assert system.dynamics(x32, u32).device == x32.device


def test_bad_input_raises_typed_errors():
    robot = ManutecR3()
    with pytest.raises(ShapeError, match=r"\(\.\.\., 6\)"):
        robot.dynamics(torch.zeros(5), torch.zeros(3))
    with pytest.raises(ShapeError, match="u"):
        robot.dynamics(torch.zeros(6), torch.zeros(2))
    with pytest.raises(ShapeError, match="broadcast"):
        robot.dynamics(torch.zeros(4, 6), torch.zeros(3, 3))
    with pytest.raises(DTypeError, match="complex"):
        robot.dynamics(torch.zeros(6, dtype=torch.complex128), torch.zeros(3))
    with pytest.raises(NonFiniteError):
        robot.dynamics(torch.full((6,), float("nan")), torch.zeros(3))
    with pytest.raises(DTypeError):
        robot.dynamics("abc", torch.zeros(3))
    with pytest.raises(TorchTrajError):
        make_system("no_such_robot")
    with pytest.raises(ValueError, match="load_mass"):
        ManutecR3(load_mass=20)


def test_registry_round_trip_and_pickle():
    import pickle

    for name in SYSTEMS:
        system = make_system(name)
        assert system_name(system) == name
        system.casadi_dynamics()  # populate the cache; must not break pickling
        clone = pickle.loads(pickle.dumps(system))
        x = torch.ones(system.n_x) * 0.1
        u = torch.ones(system.n_u) * 0.2
        torch.testing.assert_close(clone.dynamics(x, u), system.dynamics(x, u))
        assert type(make_system(name, **system.config())) is type(system)
