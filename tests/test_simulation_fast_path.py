"""The simulator's inner loop (issue 25): less overhead, the same floating-point results, bit for bit.

Closed loops of the double integrator, the Manutec r3 and a system that blows up in finite time
(learned-like kernel policies, linear feedback, the hand-over, constant controls; goals, box exits,
horizons, rejected steps, overflow, ``max_steps``; float32 and float64) are compared with the
results of the simulator as it was before the overhead was cut, stored in
``tests/data/simulation_reference.npz``: every array byte for byte (NaN after the events, signs of
zeros), the events and the counters exactly.  On a platform other than the one that wrote the file
(another torch, CPU capability or machine) the float arrays are compared to round-off instead, the
step counters not at all, the rest exactly.

Rewrite the references only from the code *before* a change that should keep them, e.g.::

    git worktree add /tmp/before <commit>
    PYTHONPATH=/tmp/before .venv/bin/python tests/test_simulation_fast_path.py --write
"""

from __future__ import annotations

import math
import platform
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from torchtraj.box import Box
from torchtraj.errors import NonFiniteError
from torchtraj.simulation import (
    CallablePolicy,
    ConstantControl,
    Handover,
    LearnedPolicy,
    LinearFeedback,
    LQRPIController,
    Policy,
    SwitchedPolicy,
    design_lqr_pi,
    simulate,
)
from torchtraj.systems import ControlSystem, DoubleIntegrator, ManutecR3, ops
from torchtraj.systems.manutec_r3 import GEAR

REFERENCE = Path(__file__).resolve().parent / "data" / "simulation_reference.npz"
F64 = torch.float64
COUNTERS = ("n_steps", "n_rejected", "n_fev", "n_calls")
FIELDS = ("t", "x", "u", "aux", "mode", "cost", "event_time", "x_final", "u_final", "aux_final", "mode_final",
          "cost_final", "switch_time", "closest_distance", "closest_time", "n_steps", "n_rejected", "n_fev")


def platform_key() -> str:
    """What the bits of a float result may depend on: torch, its CPU kernels, the machine."""
    return f"torch {torch.__version__}; cpu {torch.backends.cpu.get_cpu_capability()}; {platform.machine()}"


class KernelMean:
    """A GP-like policy mean for the Manutec r3 (fixed, seeded): gravity compensation and a joint PD law in
    volts plus an RBF expansion on 40 centres, ``k(x, C) @ W`` (a matrix product, as a GP mean's)."""

    def __init__(self, system: ManutecR3, seed: int = 0):
        gen = torch.Generator().manual_seed(seed)
        x0, xg = torch.as_tensor(system.x0, dtype=F64), torch.as_tensor(system.x_goal, dtype=F64)
        s = torch.rand(40, 1, generator=gen, dtype=F64)
        self.centres = (1 - s) * x0 + s * xg + 0.2 * torch.randn(40, 6, generator=gen, dtype=F64)
        self.weights = 0.02 * torch.randn(40, 3, generator=gen, dtype=F64)
        self.system, self.q_goal = system, xg[:3]

    def predict_mean(self, x: torch.Tensor) -> torch.Tensor:
        q, qd = x[:, :3], x[:, 3:]
        g = torch.stack(self.system.gravity_terms(list(q.unbind(-1)), ops.TORCH), -1)
        pd = (g - 300.0 * (q - self.q_goal) - 300.0 * qd) / torch.tensor(GEAR, dtype=F64)
        d2 = (x.unsqueeze(1) - self.centres).square().sum(-1)
        return pd + torch.exp(-0.5 * d2) @ self.weights


class Blowup(ControlSystem):
    """``xdot = x^8 + u``: from ``x(0) = c > 0`` with ``u = 0`` the state is infinite at ``t = 1 / (7 c^7)``;
    a long first step overflows its stages."""

    state_names, control_names = ("x",), ("u",)
    state_box, control_box = Box([-10.0], [10.0]), Box([-1.0], [1.0])

    def rhs(self, x, u, ops):
        x2 = x[0] * x[0]
        return [(x2 * x2) * (x2 * x2) + u[0]]

    def point_to_point(self):
        raise NotImplementedError


class VectorControl(Policy):
    """One control ``(n_u,)`` for every row (broadcast by the dynamics), a policy outside the library's."""

    n_u = 1

    def control(self, t, x, aux, mode):
        return torch.tensor([0.25], dtype=x.dtype)


def _di_feedback(system):
    return LinearFeedback([[2.0, 2.5]], [0.0, 0.0], [0.0], system.control_box)


def _di_switched(system, c_out: float):
    pi = design_lqr_pi(system, [0.0, 0.0], [0.0], Q_x=(1.0, 0.0), Q_u=1.0, Q_i=(1.0,), joint_indices=(0,))
    learned = CallablePolicy(lambda t, x: torch.full((x.shape[0], 1), -0.5, dtype=x.dtype), n_u=1)
    return SwitchedPolicy(learned, pi, c_in=0.15, c_out=c_out)


def _cost(x, u):
    return x.square().sum(-1) + 0.1 * u.square().sum(-1)


def case_di_events():
    """Reaching the goal, leaving the box, horizons (per-row end times), starts at the goal and outside."""
    system = DoubleIntegrator(u_max=2.0, x_max=(5.0, 3.0))
    x0 = torch.tensor([[1.0, 0.0], [4.0, 2.9], [-2.0, 1.0], [0.3, -0.2], [0.001, 0.0], [6.0, 0.0]], dtype=F64)
    return simulate(system, _di_feedback(system), x0, torch.tensor([10.0, 10.0, 0.7, 10.0, 10.0, 10.0]),
                    torch.linspace(0, 10, 41, dtype=F64), goal=[0.0, 0.0], reach_tol=1e-2, running_cost=_cost,
                    max_step=0.2)


def case_di_rk4():
    system = DoubleIntegrator(u_max=2.0, x_max=(5.0, 3.0))
    x0 = torch.tensor([[1.0, 0.0], [4.0, 2.9], [-2.0, 1.0]], dtype=F64)
    return simulate(system, _di_feedback(system), x0, 3.0, torch.linspace(0, 3, 31, dtype=F64), method="rk4",
                    step_size=0.02, goal=[0.0, 0.0])


def case_di_float32():
    system = DoubleIntegrator(u_max=2.0, x_max=(5.0, 3.0))
    x0 = torch.tensor([[1.0, 0.0], [-2.0, 1.0]], dtype=torch.float32)
    return simulate(system, _di_feedback(system), x0, 4.0, [0.0, 1.0, 2.5, 4.0], rtol=1e-5, atol=1e-6)


def case_di_handover():
    """Hand-over at a located time, then the goal (or, for the faster start, the PI region's exit)."""
    system = DoubleIntegrator(u_max=5.0, x_max=(5.0, 3.0))
    x0 = torch.tensor([[1.0, 0.0], [1.2, 0.1], [0.1, 0.0]], dtype=F64)
    return simulate(system, _di_switched(system, 0.9), x0, 40.0, torch.linspace(0, 20, 101, dtype=F64),
                    goal=[0.0, 0.0], max_step=0.1)


def case_di_switch_back():
    """A destabilising "PI" part: out of its region (by the joint distance) and back to the learned feedback."""
    system = DoubleIntegrator(u_max=5.0, x_max=(5.0, 3.0))
    pi = design_lqr_pi(system, [0.0, 0.0], [0.0], Q_x=(1.0, 0.0), Q_u=1.0, Q_i=(1.0,), joint_indices=(0,))
    bad = LQRPIController(-pi.K, -pi.K_i, [0.0, 0.0], [0.0], (0,))
    policy = SwitchedPolicy(_di_feedback(system), bad, c_in=0.15, c_out=0.6, on_exit="switch_back",
                            exit_distance="joints")
    x0 = torch.tensor([[1.0, 0.0], [-2.0, 0.5]], dtype=F64)
    return simulate(system, policy, x0, 8.0, torch.linspace(0, 8, 33, dtype=F64), max_step=0.1)


def case_di_broadcast_control():
    """A policy whose controls broadcast over the rows goes through the checked dynamics."""
    system = DoubleIntegrator(u_max=2.0, x_max=(5.0, 3.0))
    return simulate(system, VectorControl(), torch.tensor([[0.0, 0.0], [1.0, -1.0]], dtype=F64), 2.0,
                    torch.linspace(0, 2, 5, dtype=F64))


def _manutec_starts(system, n: int, scale: float, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.as_tensor(system.x0, dtype=F64) + scale * torch.randn(n, 6, generator=gen, dtype=F64)


def case_manutec_rollout_single():
    """The learning loop's rollout: one start, a grid of 200 points, the strategy's tolerances."""
    system = ManutecR3()
    policy = LearnedPolicy(KernelMean(system), system.control_box)
    grid = torch.linspace(0, 1.2, 200, dtype=F64)
    return simulate(system, policy, _manutec_starts(system, 1, 0.05, 1), 1.2, grid, rtol=1e-6, atol=1e-8)


def case_manutec_rollout_batch():
    """A batch of rollouts, one of which leaves the state box."""
    system = ManutecR3()
    policy = LearnedPolicy(KernelMean(system), system.control_box)
    x0 = _manutec_starts(system, 4, 0.1, 2)
    x0[3] = torch.tensor([2.8, -1.9, 2.7, 3.0, -1.4, 5.0], dtype=F64)
    return simulate(system, policy, x0, 1.2, torch.linspace(0, 1.2, 200, dtype=F64), rtol=1e-6, atol=1e-8)


def case_manutec_handover():
    """The hand-over near the goal with the PI integrals as auxiliary states, a goal and a running cost."""
    system = ManutecR3()
    policy = Handover().build(system, LearnedPolicy(KernelMean(system), system.control_box))
    gen = torch.Generator().manual_seed(3)
    x0 = torch.as_tensor(system.x_goal, dtype=F64) + 0.15 * torch.randn(3, 6, generator=gen, dtype=F64)
    return simulate(system, policy, x0, 2.0, torch.linspace(0, 2, 61, dtype=F64), goal=system.x_goal,
                    running_cost=_cost, stop_at_goal=False)


def case_manutec_flow():
    """The sensitivity strategy's flow: per-row constant controls, tight tolerances, no box."""
    system = ManutecR3()
    x0 = _manutec_starts(system, 3, 0.1, 4)
    u = torch.tensor([[1.0, -2.0, 0.5], [0.0, 0.0, 0.0], [-3.0, 4.0, 2.0]], dtype=F64)
    return simulate(system, ConstantControl(u), x0, 0.05, rtol=1e-12, atol=1e-13, check_box=False)


def case_blowup():
    """Overflowing stage states (NaN derivatives, rejected steps), step-size underflow, a stable row."""
    x0 = torch.tensor([[1.0], [0.8], [-1.0]], dtype=F64)
    return simulate(Blowup(), ConstantControl([0.0]), x0, 1.0, torch.linspace(0, 1, 11, dtype=F64), rtol=1e-4,
                    atol=1e-6, first_step=0.5, check_box=False)


def case_blowup_rk4():
    x0 = torch.tensor([[1.0], [-1.0]], dtype=F64)
    return simulate(Blowup(), ConstantControl([0.0]), x0, 1.0, method="rk4", step_size=0.01, check_box=False)


def case_max_steps():
    system = ManutecR3()
    policy = LearnedPolicy(KernelMean(system), system.control_box)
    return simulate(system, policy, _manutec_starts(system, 2, 0.05, 5), 1.0, torch.linspace(0, 1, 11, dtype=F64),
                    max_steps=7)


CASES = {name[len("case_"):]: fn for name, fn in sorted(globals().items()) if name.startswith("case_")}


def arrays(result) -> dict[str, np.ndarray]:
    """Every field of a :class:`SimulationResult` as a numpy array."""
    out = {name: getattr(result, name).detach().cpu().numpy() for name in FIELDS}
    out["event"] = np.asarray(result.event, dtype=str)
    out["n_calls"] = np.asarray(result.n_calls)
    out["method"] = np.asarray(result.method, dtype=str)
    return out


def write(path: Path) -> None:
    data = {f"{case}.{key}": value for case, fn in CASES.items() for key, value in arrays(fn()).items()}
    data["platform"] = np.asarray(platform_key(), dtype=str)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE, allow_pickle=False) as npz:
        return {key: npz[key] for key in npz.files}


@pytest.mark.parametrize("case", sorted(CASES))
def test_results_equal_the_stored_ones(case, reference):
    got = arrays(CASES[case]())
    same_platform = str(reference["platform"]) == platform_key()
    for key, value in got.items():
        ref = reference[f"{case}.{key}"]
        assert value.dtype == ref.dtype and value.shape == ref.shape, (case, key)
        if same_platform:
            assert value.tobytes() == ref.tobytes(), (case, key, value, ref)
        elif value.dtype.kind == "f":  # other kernels round otherwise (and may take a step more or less)
            tol = 1e-4 if value.dtype == np.float32 else 1e-6
            np.testing.assert_allclose(value, ref, rtol=tol, atol=tol * 1e-2, equal_nan=True, err_msg=f"{case}.{key}")
        elif key not in COUNTERS:
            assert value.tobytes() == ref.tobytes(), (case, key, value, ref)


def test_the_cases_cover_the_events():
    events = {e for case in ("di_events", "di_handover", "di_switch_back", "blowup", "blowup_rk4", "max_steps",
                             "manutec_rollout_batch") for e in CASES[case]().event}
    assert {"reached_goal", "left_box", "horizon", "left_pi_region", "non_finite", "max_steps"} <= events
    assert events & {"step_size_underflow", "non_finite"}


class CountingIntegrator(DoubleIntegrator):
    """A system that overrides :meth:`dynamics`: the simulator must call it, not the unchecked formulation."""

    def __init__(self):
        super().__init__(u_max=2.0, x_max=(5.0, 3.0))
        self.calls = 0

    def dynamics(self, x, u):
        self.calls += 1
        return super().dynamics(x, u)


def test_an_overridden_dynamics_is_called_and_gives_the_same_bits():
    system = CountingIntegrator()
    x0 = torch.tensor([[1.0, 0.0], [-2.0, 1.0]], dtype=F64)
    grid = torch.linspace(0, 4, 9, dtype=F64)
    res = simulate(system, _di_feedback(system), x0, 4.0, grid, goal=[0.0, 0.0])
    assert system.calls == res.n_calls > 0
    plain = DoubleIntegrator(u_max=2.0, x_max=(5.0, 3.0))
    ref = simulate(plain, _di_feedback(plain), x0, 4.0, grid, goal=[0.0, 0.0])
    for key, value in arrays(res).items():
        assert value.tobytes() == arrays(ref)[key].tobytes(), key


def test_non_finite_controls_still_raise_the_dynamics_error():
    system = DoubleIntegrator()
    policy = CallablePolicy(lambda t, x: torch.where(x[:, :1] > 0.5, math.nan, 0.0), n_u=1)
    with pytest.raises(NonFiniteError, match=r"^u: 1 non-finite value\(s\) \(NaN or inf\)$"):
        simulate(system, policy, torch.tensor([[0.0, 0.0], [1.0, 0.0]], dtype=F64), 1.0)


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit(f"usage: {sys.argv[0]} --write   (rewrites {REFERENCE} from the torchtraj on the path)")
    write(REFERENCE)
    print(f"wrote {REFERENCE} ({platform_key()})")
