"""Small systems for fast tests and quick starts: double integrator, pendulum, cart-pole."""

from __future__ import annotations

import numpy as np

from torchtraj.box import Box
from torchtraj.problem import PointToPointProblem
from torchtraj.systems.base import ControlSystem


class DoubleIntegrator(ControlSystem):
    """``x = (p, v)``, ``u = (a,)``: ``pdot = v``, ``vdot = a``.  Linear; closed forms exist."""

    state_names = ("p", "v")
    state_units = ("m", "m/s")
    control_names = ("a",)
    position_indices, velocity_indices = (0,), (1,)

    def __init__(self, u_max: float = 1.0, x_max: tuple[float, float] = (5.0, 3.0)):
        self.u_max, self.x_max = float(u_max), tuple(float(v) for v in x_max)
        self.state_box = Box.symmetric(self.x_max)
        self.control_box = Box.symmetric([self.u_max])

    def config(self) -> dict:
        return {"u_max": self.u_max, "x_max": self.x_max}

    def rhs(self, x, u, ops):
        return [x[1], u[0] + 0 * x[1]]

    def point_to_point(self) -> PointToPointProblem:
        """From ``(1, 0)`` to rest at the origin, cost ``t_f + 0.1 int a^2``."""
        return PointToPointProblem(
            x_start=[1.0, 0.0], x_goal=[0.0, 0.0], state_box=self.state_box,
            control_box=self.control_box, final_time_bounds=(0.1, 10.0), time_weight=1.0, R=0.1,
            name="double_integrator_rest_to_rest",
        )


class Pendulum(ControlSystem):
    """Damped pendulum, ``x = (theta, omega)`` with ``theta = 0`` hanging down, ``u = (torque,)``.

    ``m l^2 omegadot = u - b omega - m g l sin(theta)``.
    """

    state_names = ("theta", "omega")
    state_units = ("rad", "rad/s")
    control_names = ("torque",)
    position_indices, velocity_indices = (0,), (1,)

    def __init__(self, mass: float = 1.0, length: float = 1.0, damping: float = 0.1,
                 gravity: float = 9.81, u_max: float = 8.0, x_max: tuple[float, float] = (6.0, 8.0)):
        self.mass, self.length, self.damping = float(mass), float(length), float(damping)
        self.gravity, self.u_max = float(gravity), float(u_max)
        self.x_max = tuple(float(v) for v in x_max)
        self.state_box = Box.symmetric(self.x_max)
        self.control_box = Box.symmetric([self.u_max])

    def config(self) -> dict:
        return {"mass": self.mass, "length": self.length, "damping": self.damping,
                "gravity": self.gravity, "u_max": self.u_max, "x_max": self.x_max}

    def rhs(self, x, u, ops):
        theta, omega = x
        inertia = self.mass * self.length**2
        accel = (u[0] - self.damping * omega - self.mass * self.gravity * self.length * ops.sin(theta)) / inertia
        return [omega, accel]

    def holding_control(self, x) -> np.ndarray:
        return np.array([self.mass * self.gravity * self.length * np.sin(np.asarray(x)[0])])

    def point_to_point(self) -> PointToPointProblem:
        """Swing up from hanging at rest to upright at rest, cost ``t_f + 0.01 int u^2``."""
        goal = np.array([np.pi, 0.0])
        return PointToPointProblem(
            x_start=[0.0, 0.0], x_goal=goal, state_box=self.state_box, control_box=self.control_box,
            u_goal=self.holding_control(goal), final_time_bounds=(0.5, 10.0), time_weight=1.0,
            R=0.01, name="pendulum_swing_up",
        )


class CartPole(ControlSystem):
    """Cart-pole, ``x = (p, theta, v, omega)`` with ``theta = 0`` upright, ``u = (force,)``.

    Point-mass pole of mass ``pole_mass`` at distance ``length`` from the pivot; underactuated.
    """

    state_names = ("p", "theta", "v", "omega")
    control_names = ("force",)
    position_indices, velocity_indices = (0, 1), (2, 3)

    def __init__(self, cart_mass: float = 1.0, pole_mass: float = 0.3, length: float = 0.5,
                 gravity: float = 9.81, u_max: float = 20.0,
                 x_max: tuple[float, ...] = (2.0, 7.0, 5.0, 15.0)):
        self.cart_mass, self.pole_mass = float(cart_mass), float(pole_mass)
        self.length, self.gravity, self.u_max = float(length), float(gravity), float(u_max)
        self.x_max = tuple(float(v) for v in x_max)
        self.state_box = Box.symmetric(self.x_max)
        self.control_box = Box.symmetric([self.u_max])

    def config(self) -> dict:
        return {"cart_mass": self.cart_mass, "pole_mass": self.pole_mass, "length": self.length,
                "gravity": self.gravity, "u_max": self.u_max, "x_max": self.x_max}

    def rhs(self, x, u, ops):
        _, theta, v, omega = x
        mc, mp, l, g = self.cart_mass, self.pole_mass, self.length, self.gravity
        s, c = ops.sin(theta), ops.cos(theta)
        # point-mass pole: (mc + mp) a - mp l c alpha = F - mp l s omega^2 ... solved in closed form
        denom = mc + mp * s * s
        accel = (u[0] + mp * s * (l * omega * omega - g * c)) / denom
        alpha = (g * s * (mc + mp) - c * (u[0] + mp * l * omega * omega * s)) / (l * denom)
        return [v, omega, accel, alpha]

    def point_to_point(self) -> PointToPointProblem:
        """Swing up from hanging at rest (``theta = pi``) to upright at rest at the origin."""
        return PointToPointProblem(
            x_start=[0.0, np.pi, 0.0, 0.0], x_goal=[0.0, 0.0, 0.0, 0.0], state_box=self.state_box,
            control_box=self.control_box, final_time_bounds=(0.5, 8.0), time_weight=1.0, R=0.01,
            name="cartpole_swing_up",
        )
