"""The contract every control system must pass (pytest; import it only from tests).

Subclass :class:`SystemContract` in a ``Test*`` class and supply ``make_system()``; pytest then
runs the whole suite for that system::

    class TestMyArm(SystemContract):
        def make_system(self):
            return MyArm(link_mass=2.0)   # preferably with arguments other than the defaults

It checks the declarations (names, boxes, units, positions and velocities against the state
dimension and the dynamics), torch/CasADi parity of the one ``rhs`` (values and Jacobians), batch
handling (batched equals one at a time, broadcasting), dtype and device following the inputs,
typed errors on bad input, pickling, and the ``config()`` round trip: ``type(s)(**s.config())``
rebuilds an equal system, here and in a spawned worker process that rebuilds it from its class
path and config as the library's workers and ``run.json`` readers do.
"""

from __future__ import annotations

import atexit
import json
import multiprocessing as mp
import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
import torch

from torchtraj.errors import DTypeError, NonFiniteError, ShapeError
from torchtraj.systems import ControlSystem, as_system, checked_config, system_spec

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
_POOL: list[ProcessPoolExecutor] = []


def worker_pool() -> ProcessPoolExecutor:
    """One spawned worker process, shared by every system of the test session."""
    if not _POOL:
        _POOL.append(ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")))
        atexit.register(_POOL[0].shutdown)
    return _POOL[0]


def rebuilt_dynamics(spec: dict, x: np.ndarray, u: np.ndarray) -> tuple[dict, np.ndarray]:
    """In a worker: the system of ``spec`` (class path and init arguments) rebuilt; its spec and
    ``xdot (n, n_x)`` at ``x (n, n_x)``, ``u (n, n_u)``."""
    system = as_system(spec)
    return system_spec(system), system.dynamics(x, u).numpy()


def sample(system: ControlSystem, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``x (n, n_x)``, ``u (n, n_u)`` uniform in the system's boxes (float64; an unbounded side at +-1)."""
    rng = np.random.default_rng(seed)

    def draw(box, dim):
        lo = np.where(np.isfinite(box.lower), box.lower, -1.0)
        hi = np.where(np.isfinite(box.upper), box.upper, 1.0)
        return rng.uniform(lo, hi, (n, dim))

    return draw(system.state_box, system.n_x), draw(system.control_box, system.n_u)


class SystemContract:
    """System-independent tests; subclasses implement :meth:`make_system`."""

    #: sample states and controls per check
    n_samples: int = 24
    #: torch against CasADi (values and Jacobians), float64
    parity_rtol: float = 1e-10
    parity_atol: float = 1e-10
    #: batched against one at a time (0: bitwise equal)
    batch_atol: float = 0.0
    #: float32 against float64, relative to the largest float64 magnitude of each component
    float32_rtol: float = 1e-3

    def make_system(self) -> ControlSystem:
        raise NotImplementedError

    def samples(self, n: int | None = None, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        return sample(self.make_system(), n or self.n_samples, seed)

    # ------------------------------------------------------------------ declarations
    def test_names_boxes_and_units_match_the_dimensions(self):
        system = self.make_system()
        assert system.n_x >= 1 and system.n_u >= 1
        for names in (system.state_names, system.control_names):
            assert all(isinstance(n, str) and n for n in names) and len(set(names)) == len(names)
        assert system.state_box.dim == system.n_x and system.control_box.dim == system.n_u
        assert system.state_units is None or len(system.state_units) == system.n_x
        problem = system.point_to_point()
        assert (problem.n_x, problem.n_u) == (system.n_x, system.n_u)
        assert bool(problem.state_box.contains(problem.x_start))

    def test_positions_and_velocities_are_consistent(self):
        system = self.make_system()
        pos, vel = system.position_indices, system.velocity_indices
        assert (pos is None) == (vel is None), "declare both position_indices and velocity_indices, or neither"
        if pos is None:
            return
        assert len(pos) == len(vel) >= 1 and len(set(pos) | set(vel)) == 2 * len(pos)
        assert all(isinstance(i, int) and 0 <= i < system.n_x for i in (*pos, *vel))
        x, u = self.samples(seed=1)
        xdot = system.dynamics(x, u).numpy()
        # the velocity of x[pos[k]] is x[vel[k]]
        np.testing.assert_allclose(xdot[:, list(pos)], x[:, list(vel)], rtol=1e-12, atol=1e-12)

    # ------------------------------------------------------------------ one definition, two backends
    def test_torch_and_casadi_agree(self):
        system = self.make_system()
        x, u = self.samples(seed=2)
        f = system.casadi_dynamics()
        casadi = np.array(f.map(len(x))(x.T, u.T)).T
        np.testing.assert_allclose(system.dynamics(x, u).numpy(), casadi, rtol=self.parity_rtol,
                                   atol=self.parity_atol)

    def test_autograd_jacobians_match_casadi(self):
        system = self.make_system()
        x, u = self.samples(3, seed=3)
        A, B = system.linearize(x, u)
        assert A.shape == (3, system.n_x, system.n_x) and B.shape == (3, system.n_x, system.n_u)
        for i in range(3):
            jx, ju = torch.autograd.functional.jacobian(system.dynamics, (torch.tensor(x[i]), torch.tensor(u[i])))
            np.testing.assert_allclose(jx.numpy(), A[i], rtol=self.parity_rtol, atol=self.parity_atol)
            np.testing.assert_allclose(ju.numpy(), B[i], rtol=self.parity_rtol, atol=self.parity_atol)

    # ------------------------------------------------------------------ batches, dtypes, devices
    def test_batched_equals_one_at_a_time(self):
        system = self.make_system()
        x, u = self.samples(12, seed=4)
        batched = system.dynamics(torch.tensor(x).reshape(3, 4, -1), torch.tensor(u).reshape(3, 4, -1))
        assert batched.shape == (3, 4, system.n_x)
        single = torch.stack([system.dynamics(x[i], u[i]) for i in range(12)])
        assert single.shape == (12, system.n_x)
        torch.testing.assert_close(batched.reshape(12, -1), single, rtol=0, atol=self.batch_atol)
        rows = torch.cat([system.dynamics(x[i : i + 1], u[i : i + 1]) for i in range(12)])
        torch.testing.assert_close(rows, single, rtol=0, atol=self.batch_atol)
        broadcast = system.dynamics(torch.tensor(x), torch.tensor(u[0]))  # one control, many states
        torch.testing.assert_close(broadcast[5], system.dynamics(x[5], u[0]), rtol=0, atol=self.batch_atol)

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_dtype_follows_input(self, dtype):
        system = self.make_system()
        x, u = self.samples(seed=5)
        ref = system.dynamics(x, u)
        assert ref.dtype == torch.float64  # numpy input
        out = system.dynamics(torch.tensor(x, dtype=dtype), torch.tensor(u, dtype=dtype))
        assert out.dtype == dtype and out.shape == ref.shape and bool(torch.isfinite(out).all())
        rtol = self.float32_rtol if dtype == torch.float32 else 1e-12
        scale = ref.abs().amax(0).clamp_min(1.0)
        assert float(((out.double() - ref).abs() / scale).max()) <= rtol

    @pytest.mark.parametrize("device", DEVICES)
    def test_device_follows_input(self, device):
        system = self.make_system()
        x, u = self.samples(seed=6)
        out = system.dynamics(torch.tensor(x, device=device), torch.tensor(u, device=device))
        assert out.device.type == device
        torch.testing.assert_close(out.cpu(), system.dynamics(x, u), rtol=1e-12, atol=1e-12)

    def test_bad_input_raises_typed_errors(self):
        system = self.make_system()
        x, u = self.samples(4, seed=7)
        with pytest.raises(ShapeError):
            system.dynamics(x[:, :-1] if system.n_x > 1 else np.zeros((4, 2)), u)
        with pytest.raises(ShapeError):
            system.dynamics(x, np.zeros((4, system.n_u + 1)))
        with pytest.raises(ShapeError):
            system.dynamics(np.zeros((4, system.n_x)), np.zeros((3, system.n_u)))
        bad = x.copy()
        bad[1, 0] = np.nan
        with pytest.raises(NonFiniteError):
            system.dynamics(bad, u)
        with pytest.raises(DTypeError):
            system.dynamics(torch.zeros(system.n_x, dtype=torch.complex128), torch.zeros(system.n_u))

    # ------------------------------------------------------------------ rebuilding
    def test_config_rebuilds_an_equal_system(self):
        system = self.make_system()
        config = checked_config(system)  # refuses a config() that loses an init argument
        rebuilt = type(system)(**config)
        assert rebuilt.config() == config and repr(rebuilt) == repr(system)
        spec = system_spec(system)
        assert json.loads(json.dumps(spec)) == spec  # plain data, as run.json holds it
        assert system_spec(as_system(spec)) == spec
        x, u = self.samples(seed=8)
        assert torch.equal(rebuilt.dynamics(x, u), system.dynamics(x, u))

    def test_config_rebuilds_it_in_a_worker_process(self):
        system = self.make_system()
        x, u = self.samples(seed=9)
        spec = system_spec(system)
        worker_spec, xdot = worker_pool().submit(rebuilt_dynamics, spec, x, u).result(timeout=300)
        assert worker_spec == spec
        np.testing.assert_array_equal(xdot, system.dynamics(x, u).numpy())

    def test_pickles_with_its_casadi_functions_built(self):
        system = self.make_system()
        system.casadi_dynamics()
        system.casadi_jacobians()
        clone = pickle.loads(pickle.dumps(system))
        x, u = self.samples(seed=10)
        assert torch.equal(clone.dynamics(x, u), system.dynamics(x, u))
        np.testing.assert_array_equal(np.array(clone.casadi_dynamics()(x[0], u[0])),
                                      np.array(system.casadi_dynamics()(x[0], u[0])))
