"""Batched feedback policies ``u = policy(t, x)`` for closed-loop simulation.

Shapes: ``x (B, n_x)``, ``t`` a scalar tensor or ``(B,)``, ``u (B, n_u)``.

A policy whose output needs memory keeps it in the *simulated* state, never in
hidden Python state, so that batched adaptive steps (and rejected steps) stay
correct:

- ``n_aux`` auxiliary states ``aux (B, n_aux)`` are integrated with the system
  state; :meth:`Policy.aux_derivative` gives their derivatives (the PI
  controller's joint-error integrals; a :class:`ConstantControl` keeps its
  per-trajectory controls there with zero derivative);
- a discrete ``mode (B,)`` (int64) is changed only between accepted steps: the
  simulator watches :meth:`Policy.guard` and, at the located time where it
  becomes non-negative, calls :meth:`Policy.transition` (the switched
  controller's hand-over and its exit from the PI region).

Calling ``policy(t, x)`` evaluates the policy with its initial auxiliary states
and mode (what a stateless policy needs; the simulator uses :meth:`control`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError, ShapeError
from torchtraj.validation import as_tensor, check_finite, check_matrix

__all__ = [
    "CallablePolicy", "ConstantControl", "LQRPIController", "LearnedPolicy", "LinearFeedback",
    "Policy", "SwitchedPolicy",
]

#: modes of :class:`SwitchedPolicy`
LEARNED, PI = 0, 1


def _kw(x: torch.Tensor) -> dict:
    return {"dtype": x.dtype, "device": x.device}


def _clip(u: torch.Tensor, box: Box | None) -> torch.Tensor:
    return u if box is None else box.clip(u)


class Policy:
    """Base class: a batched state-feedback law, optionally with auxiliary states and a mode.

    Subclasses set ``n_u`` and implement :meth:`control`; stateful ones also set
    ``n_aux`` and override :meth:`aux_derivative`, :meth:`initial_aux`,
    :meth:`guard` and :meth:`transition`.
    """

    n_u: int
    n_aux: int = 0
    #: whether the auxiliary states take part in the integrator's error control
    aux_error_control: bool = True
    #: event name reported when :meth:`transition` ends a trajectory as failed
    failure_event: str = "policy_failure"

    def control(self, t: torch.Tensor, x: torch.Tensor, aux: torch.Tensor, mode: torch.Tensor) -> torch.Tensor:
        """``u (B, n_u)`` for ``t (B,)``, ``x (B, n_x)``, ``aux (B, n_aux)``, ``mode (B,)``."""
        raise NotImplementedError

    def aux_derivative(self, t, x, aux, mode) -> torch.Tensor:
        """Derivatives of the auxiliary states, ``(B, n_aux)`` (none by default)."""
        return x.new_zeros(x.shape[0], self.n_aux)

    def initial_aux(self, x0: torch.Tensor) -> torch.Tensor:
        """Auxiliary states at the start, ``(B, n_aux)`` (zeros by default)."""
        return x0.new_zeros(x0.shape[0], self.n_aux)

    def initial_mode(self, x0: torch.Tensor) -> torch.Tensor:
        """Discrete mode at the start, ``(B,)`` int64 (zeros by default)."""
        return torch.zeros(x0.shape[0], dtype=torch.long, device=x0.device)

    def guard(self, t, x, aux, mode) -> torch.Tensor | None:
        """``(B,)`` values; where one becomes ``>= 0`` the simulator calls :meth:`transition`.

        ``None`` (the default) means the policy never switches.
        """
        return None

    def transition(self, t, x, aux, mode, fired: torch.Tensor):
        """Discrete update for the rows where ``fired (B,)`` is true.

        Returns ``(aux, mode, failed)``; ``failed (B,)`` ends those trajectories
        with :attr:`failure_event`.
        """
        raise NotImplementedError

    def __call__(self, t, x) -> torch.Tensor:
        x = as_tensor(x, "x")
        if x.ndim != 2:
            raise ShapeError(f"x: expected shape (B, n_x), got {tuple(x.shape)}")
        t = torch.as_tensor(t, **_kw(x)).expand(x.shape[0])
        return self.control(t, x, self.initial_aux(x), self.initial_mode(x))


class CallablePolicy(Policy):
    """Wraps any batched function ``fn(t (B,), x (B, n_x)) -> u (B, n_u)``, clipped to ``control_box``."""

    def __init__(self, fn: Callable, n_u: int, control_box: Box | None = None):
        self.fn, self.n_u, self.control_box = fn, int(n_u), control_box

    def control(self, t, x, aux, mode):
        u = as_tensor(self.fn(t, x), "u", **_kw(x))
        if u.shape != (x.shape[0], self.n_u):
            raise ShapeError(f"policy function returned shape {tuple(u.shape)}, expected {(x.shape[0], self.n_u)}")
        return _clip(u, self.control_box)


class LearnedPolicy(Policy):
    """An approximator's predictive mean, clipped to the control box.

    ``approximator.predict_mean(x (n, n_x)) -> (n, n_u)`` (tensor or array); its
    output is moved to ``x``'s dtype and device.
    """

    def __init__(self, approximator, control_box: Box, n_u: int | None = None):
        if not callable(getattr(approximator, "predict_mean", None)):
            raise ConfigError(f"{type(approximator).__name__} has no predict_mean(x) method")
        self.approximator, self.control_box = approximator, control_box
        self.n_u = int(n_u if n_u is not None else control_box.dim)

    def control(self, t, x, aux, mode):
        with torch.no_grad():
            u = self.approximator.predict_mean(x)
        u = as_tensor(u, "predict_mean(x)", **_kw(x))
        if u.shape != (x.shape[0], self.n_u):
            raise ShapeError(f"predict_mean returned shape {tuple(u.shape)}, expected {(x.shape[0], self.n_u)}")
        return _clip(u, self.control_box)


class LinearFeedback(Policy):
    """``u = u_ref - K (x - x_ref)``, clipped; ``K (n_u, n_x)``, ``x_ref (n_x,)``, ``u_ref (n_u,)``."""

    def __init__(self, K, x_ref, u_ref, control_box: Box | None = None):
        K = as_tensor(K, "K")
        if K.ndim != 2:
            raise ShapeError(f"K: expected shape (n_u, n_x), got {tuple(K.shape)}")
        self.K, self.n_u = K, K.shape[0]
        self.x_ref = as_tensor(x_ref, "x_ref").reshape(-1)
        self.u_ref = as_tensor(u_ref, "u_ref").reshape(-1)
        if self.x_ref.shape != (K.shape[1],) or self.u_ref.shape != (K.shape[0],):
            raise ShapeError(f"x_ref {tuple(self.x_ref.shape)} / u_ref {tuple(self.u_ref.shape)} "
                             f"do not match K {tuple(K.shape)}")
        self.control_box = control_box

    def control(self, t, x, aux, mode):
        kw = _kw(x)
        dx = x - self.x_ref.to(**kw)
        return _clip(self.u_ref.to(**kw) - dx @ self.K.to(**kw).T, self.control_box)


class ConstantControl(Policy):
    """A fixed control per trajectory, ``u (B, n_u)`` or ``(n_u,)`` for all (zero-order hold).

    Per-row controls live in the auxiliary states (zero derivative, outside the
    error control), so the simulator may drop finished rows freely.
    """

    aux_error_control = False

    def __init__(self, u):
        u = as_tensor(u, "u")
        if u.ndim not in (1, 2):
            raise ShapeError(f"u: expected shape (n_u,) or (B, n_u), got {tuple(u.shape)}")
        check_finite(u, "u")
        self.u = u
        self.n_u = self.n_aux = u.shape[-1]

    def initial_aux(self, x0):
        u = self.u.to(**_kw(x0))
        if u.ndim == 2 and u.shape[0] != x0.shape[0]:
            raise ShapeError(f"ConstantControl holds {u.shape[0]} controls but x has {x0.shape[0]} rows")
        return u.expand(x0.shape[0], self.n_u).clone()

    def control(self, t, x, aux, mode):
        return aux

    def aux_derivative(self, t, x, aux, mode):
        return torch.zeros_like(aux)


class LQRPIController(Policy):
    """PI state feedback (paper eq. 17): ``u = u_goal - K (x - x_goal) - K_i z``, clipped.

    ``z (B, n_i)`` integrates the joint-position errors ``x[:, joint_indices] - x_goal[joint_indices]``
    and is carried as the auxiliary states.  ``K (n_u, n_x)``, ``K_i (n_u, n_i)``.
    Build it with :func:`torchtraj.simulation.lqr.design_lqr_pi`.
    """

    def __init__(self, K, K_i, x_goal, u_goal, joint_indices: Sequence[int], control_box: Box | None = None):
        self.K, self.K_i = as_tensor(K, "K"), as_tensor(K_i, "K_i")
        self.x_goal = as_tensor(x_goal, "x_goal").reshape(-1)
        self.u_goal = as_tensor(u_goal, "u_goal").reshape(-1)
        self.joint_indices = tuple(int(i) for i in joint_indices)
        self.n_u, self.n_aux = self.K.shape[0], len(self.joint_indices)
        check_matrix(self.K, self.x_goal.shape[0], "K")
        check_matrix(self.K_i, self.n_aux, "K_i")
        if self.K_i.shape[0] != self.n_u or self.u_goal.shape[0] != self.n_u:
            raise ShapeError(f"K {tuple(self.K.shape)}, K_i {tuple(self.K_i.shape)} and u_goal "
                             f"{tuple(self.u_goal.shape)} disagree in n_u")
        self.control_box = control_box

    def _joint_error(self, x):
        return x[:, list(self.joint_indices)] - self.x_goal.to(**_kw(x))[list(self.joint_indices)]

    def control(self, t, x, aux, mode):
        kw = _kw(x)
        dx = x - self.x_goal.to(**kw)
        u = self.u_goal.to(**kw) - dx @ self.K.to(**kw).T - aux @ self.K_i.to(**kw).T
        return _clip(u, self.control_box)

    def aux_derivative(self, t, x, aux, mode):
        return self._joint_error(x)


class SwitchedPolicy(Policy):
    """The paper's hand-over (Sec. III-C): ``learned`` far from the goal, ``pi`` near it.

    Per trajectory: switch to the PI controller when ``||q - q_goal|| <= c_in``
    (joint positions, ``pi.joint_indices``), starting its integral states at
    zero; while in PI mode, ``||x - x_goal|| > c_out`` ends the run as
    ``"left_pi_region"`` (``on_exit="fail"``, the paper) or switches back to the
    learned policy (``on_exit="switch_back"``).  Modes: 0 learned, 1 PI.

    ``exit_distance="state"`` (the paper, ``docs/method.md``) measures the exit by the full
    state; ``"joints"`` by ``||q - q_goal||`` like the entry.  With the state norm, a fast
    approach (an optimal Manutec r3 movement passes ``||q - q_goal|| = 0.15`` at
    ``||x - x_goal|| ~ 2.4``) leaves the PI region at the very moment it enters it.
    """

    failure_event = "left_pi_region"

    def __init__(self, learned: Policy, pi: LQRPIController, c_in: float = 0.15, c_out: float = 0.6,
                 on_exit: str = "fail", exit_distance: str = "state"):
        if not 0 < c_in < c_out:
            raise ConfigError(f"need 0 < c_in < c_out, got c_in={c_in}, c_out={c_out}")
        if on_exit not in ("fail", "switch_back"):
            raise ConfigError(f"on_exit must be 'fail' or 'switch_back', got {on_exit!r}")
        if exit_distance not in ("state", "joints"):
            raise ConfigError(f"exit_distance must be 'state' or 'joints', got {exit_distance!r}")
        self.exit_distance = exit_distance
        if learned.n_u != pi.n_u:
            raise ShapeError(f"learned policy has n_u={learned.n_u} but the PI controller {pi.n_u}")
        self.learned, self.pi = learned, pi
        self.c_in, self.c_out, self.on_exit = float(c_in), float(c_out), on_exit
        self.n_u = pi.n_u
        self.n_aux = learned.n_aux + pi.n_aux
        self.aux_error_control = learned.aux_error_control and pi.aux_error_control

    def _split(self, aux):
        return aux[:, : self.learned.n_aux], aux[:, self.learned.n_aux:]

    def distances(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(||q - q_goal||, ||x - x_goal||)``, each ``(B,)``."""
        g = self.pi.x_goal.to(**_kw(x))
        return self.pi._joint_error(x).norm(dim=-1), (x - g).norm(dim=-1)

    def initial_aux(self, x0):
        return torch.cat([self.learned.initial_aux(x0), self.pi.initial_aux(x0)], -1)

    def initial_mode(self, x0):
        d_q, _ = self.distances(x0)
        return (d_q <= self.c_in).long()

    def control(self, t, x, aux, mode):
        a_l, a_p = self._split(aux)
        is_pi = mode == PI
        u = x.new_empty(x.shape[0], self.n_u)
        if bool((~is_pi).any()):
            m = ~is_pi
            u[m] = self.learned.control(t[m], x[m], a_l[m], mode[m])
        if bool(is_pi.any()):
            u[is_pi] = self.pi.control(t[is_pi], x[is_pi], a_p[is_pi], mode[is_pi])
        return u

    def aux_derivative(self, t, x, aux, mode):
        a_l, a_p = self._split(aux)
        d_l = self.learned.aux_derivative(t, x, a_l, mode)
        d_p = self.pi.aux_derivative(t, x, a_p, mode) * (mode == PI).unsqueeze(-1).to(x.dtype)
        return torch.cat([d_l, d_p], -1)

    def guard(self, t, x, aux, mode):
        d_q, d_x = self.distances(x)
        d_exit = d_x if self.exit_distance == "state" else d_q
        return torch.where(mode == PI, d_exit - self.c_out, self.c_in - d_q)

    def transition(self, t, x, aux, mode, fired):
        entering = fired & (mode == LEARNED)
        leaving = fired & (mode == PI)
        aux = aux.clone()
        aux[entering, self.learned.n_aux:] = 0.0  # z(0) = 0 at the hand-over
        mode = torch.where(entering, torch.full_like(mode, PI), mode)
        if self.on_exit == "fail":
            return aux, mode, leaving
        mode = torch.where(leaving, torch.full_like(mode, LEARNED), mode)
        return aux, mode, torch.zeros_like(fired)
