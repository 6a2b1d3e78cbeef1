"""LQR design of the PI controller near the goal (paper eqs. 16-17, ``docs/method.md``).

Linearise ``xdot = f(x, u)`` at ``(x_goal, u_goal)`` to ``A (n_x, n_x)``, ``B (n_x, n_u)``,
augment with the integrals ``z (n_i,)`` of the position errors
(``zdot = S (x - x_goal)``, ``S`` selecting ``joint_indices``, by default the positions the
system declares, :attr:`ControlSystem.position_indices`), and solve the CARE

    A_a' P + P A_a - P B_a R^-1 B_a' P + blkdiag(Q_x, Q_i) = 0,   R = Q_u,

with :func:`scipy.linalg.solve_continuous_are`; ``[K, K_i] = R^-1 B_a' P``.

Weights not given scale to the system (Bryson's rule, :func:`default_weights`): ``1 / h^2`` with
``h`` the half-widths of the state box (``Q_x``), of the control box (``Q_u``) and of the position
components of the state box (``Q_i``).  The paper's Manutec r3 weights are configuration
(``configs/handover/manutec_r3_paper.yaml``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.problem import weight_matrix
from torchtraj.simulation.policies import LQRPIController

__all__ = ["LQRDesign", "default_weights", "design_lqr_pi", "position_indices"]


def position_indices(system) -> tuple[int, ...]:
    """The position states ``system`` declares (:attr:`ControlSystem.position_indices`), checked
    against its velocities; raises :class:`ConfigError` when it declares none."""
    positions = getattr(system, "position_indices", None)
    velocities = getattr(system, "velocity_indices", None)
    if positions is None:
        raise ConfigError(f"{type(system).__name__} declares no position_indices (which states are positions): "
                          "set the class attributes position_indices and velocity_indices, or pass joint_indices")
    positions = tuple(int(i) for i in positions)
    if velocities is not None:
        velocities = tuple(int(i) for i in velocities)
        if len(velocities) != len(positions) or set(velocities) & set(positions):
            raise ConfigError(f"{type(system).__name__}: velocity_indices {velocities} must pair one-to-one with "
                              f"position_indices {positions} and be other states")
    return positions


def _half_widths(box, indices=None) -> np.ndarray:
    lower, upper = np.asarray(box.lower, dtype=np.float64), np.asarray(box.upper, dtype=np.float64)
    half = (upper - lower) / 2.0
    half = half if indices is None else half[list(indices)]
    return np.where(np.isfinite(half) & (half > 0), half, 1.0)


def default_weights(system, joint_indices: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Q_x (n_x,), Q_u (n_u,), Q_i (n_i,))`` scaled to ``system`` by Bryson's rule: ``1 / h^2``
    with ``h`` the half-widths of its state box, control box, and the state box at the positions."""
    joints = position_indices(system) if joint_indices is None else tuple(int(i) for i in joint_indices)
    return (1.0 / _half_widths(system.state_box) ** 2, 1.0 / _half_widths(system.control_box) ** 2,
            1.0 / _half_widths(system.state_box, joints) ** 2)


@dataclass(frozen=True, eq=False)
class LQRDesign:
    """Everything the design computed (float64 numpy).

    ``A (n_x, n_x)``, ``B (n_x, n_u)``; augmented ``A_aug (n_x+n_i, n_x+n_i)``,
    ``B_aug (n_x+n_i, n_u)``, ``Q_aug``, ``R (n_u, n_u)``; CARE solution ``P``;
    gains ``K (n_u, n_x)``, ``K_i (n_u, n_i)``; ``eigenvalues`` of ``A_aug - B_aug [K, K_i]``.
    """

    A: np.ndarray
    B: np.ndarray
    A_aug: np.ndarray
    B_aug: np.ndarray
    Q_aug: np.ndarray
    R: np.ndarray
    P: np.ndarray
    K: np.ndarray
    K_i: np.ndarray
    eigenvalues: np.ndarray

    @property
    def slowest_pole(self) -> float:
        """Largest real part among the closed-loop eigenvalues [1/s]."""
        return float(np.max(self.eigenvalues.real))

    def care_residual(self) -> float:
        """Max-abs residual of the Riccati equation at ``P``."""
        A, B, P, R = self.A_aug, self.B_aug, self.P, self.R
        res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + self.Q_aug
        return float(np.max(np.abs(res)))


def design_lqr_pi(
    system,
    x_goal: Sequence[float] | np.ndarray | None = None,
    u_goal: Sequence[float] | np.ndarray | None = None,
    Q_x: Sequence[float] | np.ndarray | float | None = None,
    Q_u: Sequence[float] | np.ndarray | float | None = None,
    Q_i: Sequence[float] | np.ndarray | float | None = None,
    joint_indices: Sequence[int] | None = None,
    clip: bool = True,
) -> LQRPIController:
    """The LQR-designed PI controller for ``system`` at its goal.

    ``x_goal (n_x,)``, ``u_goal (n_u,)`` default to the system's point-to-point
    problem.  Weights are scalars, diagonals or full matrices: ``Q_x (n_x)``,
    ``Q_u (n_u)``, ``Q_i (n_i)`` with ``n_i = len(joint_indices)``; ``joint_indices`` defaults to
    the positions the system declares, missing weights to :func:`default_weights`.  The
    returned controller clips to the system's control box (``clip=True``) and carries the design
    as ``.design`` (:class:`LQRDesign`).
    Raises :class:`ConfigError` if the augmented pair is not stabilisable/detectable.
    """
    problem = system.point_to_point() if (x_goal is None or u_goal is None) else None
    x_goal = np.asarray(problem.x_goal if x_goal is None else x_goal, dtype=np.float64).reshape(-1)
    u_goal = np.asarray(problem.u_goal if u_goal is None else u_goal, dtype=np.float64).reshape(-1)
    n_x, n_u = system.n_x, system.n_u
    if x_goal.shape != (n_x,) or u_goal.shape != (n_u,):
        raise ShapeError(f"x_goal {x_goal.shape} / u_goal {u_goal.shape}: expected ({n_x},) / ({n_u},)")
    if not (np.all(np.isfinite(x_goal)) and np.all(np.isfinite(u_goal))):
        raise ConfigError("x_goal and u_goal must be fully specified (no NaN) for the LQR design")
    joints = list(position_indices(system) if joint_indices is None else (int(i) for i in joint_indices))
    if joint_indices is None and len(joints) > n_u:
        raise ConfigError(f"{type(system).__name__} has {len(joints)} positions but {n_u} control(s): integral "
                          "action on every position is not stabilisable; choose joint_indices (at most n_u)")
    if not joints or min(joints) < 0 or max(joints) >= n_x or len(set(joints)) != len(joints):
        raise ConfigError(f"joint_indices {joints} must be distinct indices into the {n_x} states")
    n_i = len(joints)
    default_x, default_u, default_i = default_weights(system, joints)
    Q_x, Q_u, Q_i = (default_x if Q_x is None else Q_x, default_u if Q_u is None else Q_u,
                     default_i if Q_i is None else Q_i)
    Qx, R, Qi = weight_matrix(Q_x, n_x, "Q_x"), weight_matrix(Q_u, n_u, "Q_u"), weight_matrix(Q_i, n_i, "Q_i")

    A, B = system.linearize(x_goal, u_goal)
    S = np.zeros((n_i, n_x))
    S[np.arange(n_i), joints] = 1.0
    A_aug = np.block([[A, np.zeros((n_x, n_i))], [S, np.zeros((n_i, n_i))]])
    B_aug = np.vstack([B, np.zeros((n_i, n_u))])
    Q_aug = scipy.linalg.block_diag(Qx, Qi)
    try:
        P = scipy.linalg.solve_continuous_are(A_aug, B_aug, Q_aug, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ConfigError(f"the CARE of the augmented system has no stabilising solution: {exc}") from exc
    K_aug = np.linalg.solve(R, B_aug.T @ P)
    eig = np.linalg.eigvals(A_aug - B_aug @ K_aug)
    if not (np.all(np.isfinite(P)) and np.all(eig.real < 0)):
        raise ConfigError(
            "the CARE of the augmented system has no stabilising solution (closed-loop eigenvalues "
            f"with real parts up to {np.max(eig.real):.3g}); is the augmented pair stabilisable?")
    design = LQRDesign(A=A, B=B, A_aug=A_aug, B_aug=B_aug, Q_aug=Q_aug, R=R, P=P,
                       K=K_aug[:, :n_x], K_i=K_aug[:, n_x:], eigenvalues=eig)
    controller = LQRPIController(design.K, design.K_i, x_goal, u_goal, joints,
                                 control_box=system.control_box if clip else None)
    controller.design = design
    return controller
