"""Plants that differ from the model: wrappers around any :class:`ControlSystem`.

A robustness study simulates a policy on a *plant* other than the model it was designed on.  Besides
a system's own parameters (the Manutec r3's ``load_mass`` and ``link_scale``), these wrappers
perturb any system and are named by class path like every system:

    plant = Friction(ManutecR3(load_mass=5), viscous=0.05, coulomb=0.02)
    plant = as_system({"class_path": "torchtraj.systems.perturbed.InputGain",
                       "init_args": {"system": "manutec_r3", "gain": 0.9}})

- :class:`InputGain`: ``xdot = f(x, gain * u)``, scaled actuator constants (for the Manutec r3 the
  motor constants: the torque is ``GEAR * gain * u``);
- :class:`Friction`: joint friction the model does not have, viscous plus smooth Coulomb
  ``tau_f = viscous * v + coulomb * tanh(v / width)``, acting through the actuator channels:
  ``xdot = f(x, u - tau_f(v))`` with ``v`` the system's velocities (one per control; coefficients
  in control units per velocity unit, for the Manutec r3 volts: the joint torque is ``GEAR * tau_f``).

Both keep the wrapped system's states, controls, boxes, positions and default problem; their
dynamics work in torch (batched) and CasADi like any system's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from torchtraj.errors import ConfigError
from torchtraj.systems.base import ControlSystem

__all__ = ["Friction", "InputGain", "PerturbedSystem"]


def _per_channel(value, n: int, name: str) -> tuple[float, ...]:
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if array.size == 1:
        array = np.full(n, float(array[0]))
    if array.size != n:
        raise ConfigError(f"{name}: expected a scalar or {n} values, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{name} must be finite, got {array.tolist()}")
    return tuple(float(v) for v in array)


class PerturbedSystem(ControlSystem):
    """Base of the wrappers: the wrapped ``system`` (an instance, an alias, a class path or a
    ``class_path``/``init_args`` dict) with its names, boxes, positions and default problem."""

    def __init__(self, system):
        from torchtraj.systems import as_system

        self.system = as_system(system)
        inner = self.system
        self.state_names, self.control_names = inner.state_names, inner.control_names
        self.state_units = inner.state_units
        self.state_box, self.control_box = inner.state_box, inner.control_box
        self.position_indices, self.velocity_indices = inner.position_indices, inner.velocity_indices

    def point_to_point(self):
        return self.system.point_to_point()

    def _inner_config(self) -> dict:
        from torchtraj.systems import system_spec

        return system_spec(self.system)

    def __getattr__(self, name):  # holding_control, end_effector, ... of the wrapped system
        if name.startswith("_") or name == "system":
            raise AttributeError(name)
        return getattr(self.system, name)


class InputGain(PerturbedSystem):
    """``xdot = f(x, gain * u)``: actuator constants off by ``gain`` (a scalar or one per control)."""

    def __init__(self, system, gain: float | Sequence[float] = 1.0):
        super().__init__(system)
        self.gain = _per_channel(gain, self.n_u, "gain")

    def config(self) -> dict:
        return {"system": self._inner_config(), "gain": list(self.gain)}

    def rhs(self, x, u, ops):
        return self.system.rhs(x, [g * uj for g, uj in zip(self.gain, u)], ops)

    def _torch_dynamics(self, x, u):  # the wrapped system's own (possibly fused) torch dynamics
        return self.system._torch_dynamics(x, u * torch.as_tensor(self.gain, dtype=u.dtype, device=u.device))


class Friction(PerturbedSystem):
    """Unmodelled joint friction ``tau_f(v) = viscous * v + coulomb * tanh(v / width)`` subtracted from
    the controls: ``xdot = f(x, u - tau_f(v))``.

    ``v`` are the system's :attr:`velocity_indices` (it must declare one velocity per control, the
    channel ``j`` driving velocity ``j``); ``viscous``, ``coulomb`` are scalars or one value per
    control (control units per velocity unit, and control units), ``width`` [velocity units] the
    smoothing of the Coulomb term (smooth for the integrator; ``tanh`` tends to the sign function
    as ``width -> 0``).
    """

    def __init__(self, system, viscous: float | Sequence[float] = 0.0, coulomb: float | Sequence[float] = 0.0,
                 width: float = 0.01):
        super().__init__(system)
        velocities = self.velocity_indices
        if velocities is None or len(velocities) != self.n_u:
            raise ConfigError(f"Friction needs {self.system.name} to declare one velocity per control "
                              f"(velocity_indices {velocities}, {self.n_u} controls)")
        self.viscous = _per_channel(viscous, self.n_u, "viscous")
        self.coulomb = _per_channel(coulomb, self.n_u, "coulomb")
        if not (isinstance(width, (int, float)) and 0 < float(width) < np.inf):
            raise ConfigError(f"width must be positive and finite, got {width!r}")
        self.width = float(width)

    def config(self) -> dict:
        return {"system": self._inner_config(), "viscous": list(self.viscous), "coulomb": list(self.coulomb),
                "width": self.width}

    def friction(self, v: list, ops) -> list:
        """``tau_f`` per control channel for the velocities ``v`` (components)."""
        return [b * vj + c * ops.tanh(vj / self.width) for b, c, vj in zip(self.viscous, self.coulomb, v)]

    def rhs(self, x, u, ops):
        tau = self.friction([x[i] for i in self.velocity_indices], ops)
        return self.system.rhs(x, [uj - tj for uj, tj in zip(u, tau)], ops)

    def _torch_dynamics(self, x, u):  # the wrapped system's own (possibly fused) torch dynamics
        kw = {"dtype": u.dtype, "device": u.device}
        v = x[..., list(self.velocity_indices)]
        tau = torch.as_tensor(self.viscous, **kw) * v + torch.as_tensor(self.coulomb, **kw) * torch.tanh(v / self.width)
        return self.system._torch_dynamics(x, u - tau)
