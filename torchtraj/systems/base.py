"""The :class:`ControlSystem` abstraction: dynamics written once, evaluated in torch and CasADi.

A subclass implements :meth:`ControlSystem.rhs` component-wise against an
``ops`` namespace (:mod:`torchtraj.systems.ops`).  From that one definition:

- :meth:`dynamics` evaluates batched in torch, ``(..., n_x), (..., n_u) -> (..., n_x)``,
  differentiable, dtype and device following the input (float64 for non-tensors);
- :meth:`casadi_dynamics` returns an SX ``casadi.Function`` ``(x, u) -> xdot``;
- :meth:`linearize` returns the Jacobians ``(A, B)`` as float64 numpy arrays.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import casadi as ca
import numpy as np
import torch

from torchtraj.box import Box
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import ops as _ops
from torchtraj.validation import (
    as_tensor,
    broadcast_batch,
    check_finite,
    check_last_dim,
    check_state_control,
)


class ControlSystem(ABC):
    """A continuous-time control system ``xdot = f(x, u)`` with box bounds.

    Subclasses set :attr:`state_names`, :attr:`control_names`, :attr:`state_box`,
    :attr:`control_box` and implement :meth:`rhs` and :meth:`point_to_point`.  A mechanical
    system also declares :attr:`position_indices` and :attr:`velocity_indices` (the velocity of
    ``x[position_indices[k]]`` is ``x[velocity_indices[k]]``): the LQR-PI hand-over integrates the
    position errors and switches on their distance to the goal.
    """

    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    #: the unit of each state component, for figure axes (``None``: not declared)
    state_units: tuple[str, ...] | None = None
    state_box: Box
    control_box: Box
    #: which states are positions and which their velocities (``None``: not declared)
    position_indices: tuple[int, ...] | None = None
    velocity_indices: tuple[int, ...] | None = None

    # --- to implement ---------------------------------------------------------------
    @abstractmethod
    def rhs(self, x: Sequence, u: Sequence, ops) -> list:
        """Right-hand side, component-wise: lists of ``n_x`` / ``n_u`` components in,
        a list of ``n_x`` components out.  Use arithmetic and ``ops.sin`` etc. only."""

    @abstractmethod
    def point_to_point(self) -> PointToPointProblem:
        """The system's default point-to-point problem (start, goal, bounds, cost)."""

    # --- sizes ----------------------------------------------------------------------
    @property
    def n_x(self) -> int:
        return len(self.state_names)

    @property
    def n_u(self) -> int:
        return len(self.control_names)

    @property
    def name(self) -> str:
        return type(self).__name__

    def config(self) -> dict:
        """Constructor arguments that rebuild this system: ``type(self)(**config())`` (provenance, workers).

        The default ``{}`` suits a system without init arguments; a system with some returns them
        (one at its default may be left out), else recording it or sending it to a worker process
        is refused (:func:`~torchtraj.systems.faithful.checked_config`)."""
        return {}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.config().items())
        return f"{self.name}({args})"

    # --- torch ----------------------------------------------------------------------
    def dynamics(self, x, u) -> torch.Tensor:
        """``xdot`` for ``x (..., n_x)``, ``u (..., n_u)``; returns ``(..., n_x)``.

        Batch shapes broadcast; dtype/device follow the tensors (float64 otherwise).
        Raises ShapeError / DTypeError / DeviceError / NonFiniteError on bad input.
        """
        x, u = check_state_control(x, u, self.n_x, self.n_u)
        batch = broadcast_batch(x.shape[:-1], u.shape[:-1])
        if x.shape[:-1] != batch:
            x = x.expand(*batch, self.n_x)
        if u.shape[:-1] != batch:
            u = u.expand(*batch, self.n_u)
        return self._torch_dynamics(x, u)

    def _torch_dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``xdot (..., n_x)`` for checked ``x (..., n_x)``, ``u (..., n_u)`` of one batch shape.

        Default: :meth:`rhs` component-wise in torch.  A system may override this with a fused
        formulation of the same equations (fewer, wider kernels); the torch/CasADi parity tests
        then check it against :meth:`rhs`.
        """
        batch = x.shape[:-1]
        out = self.rhs(list(x.unbind(-1)), list(u.unbind(-1)), _ops.TORCH)
        return torch.stack([c if isinstance(c, torch.Tensor) and c.shape == batch else
                            torch.as_tensor(c, dtype=x.dtype, device=x.device).expand(batch) for c in out], -1)

    # --- CasADi ---------------------------------------------------------------------
    def casadi_dynamics(self) -> ca.Function:
        """SX function ``f(x (n_x,), u (n_u,)) -> xdot (n_x,)``, built once per instance."""
        cached = self.__dict__.get("_casadi_f")
        if cached is None:
            x = ca.SX.sym("x", self.n_x)
            u = ca.SX.sym("u", self.n_u)
            xs = [x[i] for i in range(self.n_x)]
            us = [u[i] for i in range(self.n_u)]
            xdot = ca.vertcat(*self.rhs(xs, us, _ops.CASADI))
            cached = ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])
            self.__dict__["_casadi_f"] = cached
        return cached

    def casadi_jacobians(self) -> ca.Function:
        """SX function ``(x, u) -> (A, B)`` with ``A = df/dx (n_x, n_x)``, ``B = df/du (n_x, n_u)``."""
        cached = self.__dict__.get("_casadi_jac")
        if cached is None:
            f = self.casadi_dynamics()
            x = ca.SX.sym("x", self.n_x)
            u = ca.SX.sym("u", self.n_u)
            xdot = f(x, u)
            cached = ca.Function("jac_f", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)],
                                 ["x", "u"], ["A", "B"])
            self.__dict__["_casadi_jac"] = cached
        return cached

    def __getstate__(self):  # CasADi functions do not pickle; rebuild them lazily
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_casadi")}

    def linearize(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians at ``x (..., n_x)``, ``u (..., n_u)``.

        Returns float64 numpy arrays ``A (..., n_x, n_x)`` and ``B (..., n_x, n_u)``
        (from the symbolic CasADi Jacobian, so no finite-difference error).
        """
        x, u = check_state_control(x, u, self.n_x, self.n_u)
        batch = broadcast_batch(x.shape[:-1], u.shape[:-1])
        xs = x.detach().expand(*batch, self.n_x).reshape(-1, self.n_x).cpu().double().numpy()
        us = u.detach().expand(*batch, self.n_u).reshape(-1, self.n_u).cpu().double().numpy()
        jac = self.casadi_jacobians().map(xs.shape[0])
        A, B = jac(xs.T, us.T)
        A = np.asarray(A).reshape(self.n_x, -1, self.n_x).transpose(1, 0, 2)
        B = np.asarray(B).reshape(self.n_x, -1, self.n_u).transpose(1, 0, 2)
        return A.reshape(*batch, self.n_x, self.n_x), B.reshape(*batch, self.n_x, self.n_u)

    # --- helpers --------------------------------------------------------------------
    def check_state(self, x, name: str = "x") -> torch.Tensor:
        """Validate ``x (..., n_x)`` (shape and finiteness) and return it as a tensor."""
        x = as_tensor(x, name)
        check_last_dim(x, self.n_x, name)
        check_finite(x, name)
        return x
