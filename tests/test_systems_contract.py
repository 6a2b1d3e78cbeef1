"""Every built-in system against the shared system contract (torchtraj/systems/testing.py), with
arguments other than the defaults; and a system whose ``config()`` would lose an init argument is
refused where it would be lost (run.json, worker processes, a run's fingerprint)."""

import numpy as np
import pytest

from approximators import ExactGP
from torchtraj.box import Box
from torchtraj.errors import ConfigError, UnfaithfulConfigError
from torchtraj.learning import LearningLoop
from torchtraj.ocp.collocation import DirectCollocation
from torchtraj.problem import PointToPointProblem
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import (
    CartPole,
    ControlSystem,
    DoubleIntegrator,
    ManutecR3,
    Pendulum,
    checked_config,
    system_spec,
)
from torchtraj.systems.perturbed import Friction, InputGain
from torchtraj.systems.testing import SystemContract


class TestDoubleIntegratorContract(SystemContract):
    def make_system(self):
        return DoubleIntegrator(u_max=2.0, x_max=(4.0, 2.5))


class TestPendulumContract(SystemContract):
    def make_system(self):
        return Pendulum(mass=1.5, length=0.8, damping=0.2)


class TestCartPoleContract(SystemContract):
    def make_system(self):
        return CartPole(pole_mass=0.4, length=0.6)


class TestManutecR3Contract(SystemContract):
    def make_system(self):
        return ManutecR3()


class TestLoadedManutecR3Contract(SystemContract):
    def make_system(self):
        return ManutecR3(load_mass=7.5, link_scale=1.2)


class TestInputGainContract(SystemContract):
    def make_system(self):
        return InputGain(ManutecR3(load_mass=2.0), gain=[0.9, 1.0, 1.1])


class TestFrictionContract(SystemContract):
    def make_system(self):
        return Friction(Pendulum(damping=0.05), viscous=0.05, coulomb=0.02, width=0.05)


# --- a config() that loses an init argument is refused ------------------------------------------
class Spring(ControlSystem):
    """A mass on a spring of ``stiffness``, without a config() of its own (the default ``{}``)."""

    state_names, control_names = ("p", "v"), ("f",)
    position_indices, velocity_indices = (0,), (1,)
    state_box, control_box = Box.symmetric([5.0, 3.0]), Box.symmetric([1.0])

    def __init__(self, stiffness: float = 1.0):
        self.stiffness = float(stiffness)

    def rhs(self, x, u, ops):
        return [x[1], u[0] - self.stiffness * x[0]]

    def point_to_point(self):
        return PointToPointProblem(x_start=[1.0, 0.0], x_goal=[0.0, 0.0], state_box=self.state_box,
                                   control_box=self.control_box, final_time_bounds=(0.1, 10.0), name="spring")


class HiddenSpring(Spring):
    """Holds its argument under another name: nobody can tell whether it is the default."""

    def __init__(self, stiffness: float = 1.0):
        self.k = float(stiffness)

    def rhs(self, x, u, ops):
        return [x[1], u[0] - self.k * x[0]]


class ExtraSpring(Spring):
    def config(self):
        return {"stiffness": self.stiffness, "mass": 1.0}


def test_a_system_that_holds_its_defaults_needs_no_config():
    assert checked_config(Spring()) == {} and system_spec(Spring())["init_args"] == {}
    assert checked_config(ManutecR3()) == {"load_mass": 0.0}  # link_scale at its default is left out


@pytest.mark.parametrize("system, match", [
    (Spring(stiffness=3.0), r"leaves out the init argument 'stiffness' \(default 1.0; the system's stiffness is 3.0\)"),
    (HiddenSpring(), "'stiffness'.*is not held under that name"),
    (ExtraSpring(), r"returns \['mass'\], which ExtraSpring.__init__ does not take"),
])
def test_a_config_that_loses_an_argument_is_refused_where_it_would_be_lost(system, match, tmp_path):
    with pytest.raises(UnfaithfulConfigError, match=match) as info:
        system_spec(system)  # run.json, an evaluation's summary
    assert isinstance(info.value, ConfigError) and "config()" in str(info.value)
    solver = DirectCollocation(system, intervals=5)  # solving here loses nothing ...
    with pytest.raises(UnfaithfulConfigError, match=match):
        solver.spec()  # ... rebuilding it in a worker process would
    with pytest.raises(UnfaithfulConfigError, match=match):  # before the run directory is touched
        LearningLoop(system, ExactGP(), [HaltonStrategy()], tmp_path / "run", progress=False, logger="none")
    assert not (tmp_path / "run").exists()


def test_the_contract_catches_a_lossy_config():
    class TestSpring(SystemContract):
        def make_system(self):
            return Spring(stiffness=2.0)

    contract = TestSpring()
    contract.test_torch_and_casadi_agree()
    with pytest.raises(UnfaithfulConfigError):
        contract.test_config_rebuilds_an_equal_system()
    with pytest.raises(UnfaithfulConfigError):
        contract.test_config_rebuilds_it_in_a_worker_process()


def test_the_contract_catches_undeclared_velocities():
    class Swapped(Spring):
        position_indices, velocity_indices = (1,), (0,)

    class TestSwapped(SystemContract):
        def make_system(self):
            return Swapped()

    with pytest.raises(AssertionError):
        TestSwapped().test_positions_and_velocities_are_consistent()
    np.testing.assert_equal(Swapped().dynamics([1.0, 0.0], [0.0]).numpy(), [0.0, -1.0])
