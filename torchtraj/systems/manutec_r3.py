"""The Manutec r3 robot arm, DFVLR model 2, first three joints (``docs/manutec_r3.md``)."""

from __future__ import annotations

from functools import cached_property

import numpy as np
import torch

from torchtraj.box import Box
from torchtraj.problem import PointToPointProblem
from torchtraj.systems.base import ControlSystem
from torchtraj.systems.ops import solve_sym3

#: torque at the gear outputs per volt: F = GEAR * u  [N m / V]
GEAR = (-126.0, 252.0, 72.0)
X_MAX = (2.97, 2.01, 2.86, 3.1, 1.5, 5.2)
U_MAX = (7.5, 7.5, 7.5)
X0 = (0.0, -1.5, 0.0, 0.0, 0.0, 0.0)
X_GOAL = (1.0, -1.95, 1.0, 0.0, 0.0, 0.0)
RHO = 1e-3


def _is_zero(value) -> bool:
    return isinstance(value, float) and value == 0.0


def christoffel_term(dM, qd, k: int):
    """``c_k = sum_ij 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qd_i qd_j`` with
    ``dM[i][k][j] = dM_kj / dq_i``; summed over ``i <= j`` (the symbol is symmetric in i, j)
    and skipping structural zeros."""
    total = 0.0
    for i in range(3):
        for j in range(i, 3):
            parts = [(dM[i][k][j], 1.0), (dM[j][k][i], 1.0), (dM[k][i][j], -1.0)]
            gamma = 0.0
            for value, sign in parts:
                if not _is_zero(value):
                    gamma = gamma + sign * value
            if _is_zero(gamma):
                continue
            weight = 0.5 if i == j else 1.0
            total = total + weight * gamma * (qd[i] * qd[j])
    return total


class ManutecR3(ControlSystem):
    """Manutec r3, ``x = (q1, q2, q3, qd1, qd2, qd3)`` [rad, rad/s], ``u`` motor voltages [V].

    ``M(q) qdd + c(q, qd) + g(q) = F(u)`` with a point load ``load_mass`` [kg] (0 to 15)
    at the tip; Coriolis terms from the Christoffel symbols of ``M``.
    """

    state_names = ("q1", "q2", "q3", "qd1", "qd2", "qd3")
    state_units = ("rad", "rad", "rad", "rad/s", "rad/s", "rad/s")
    control_names = ("u1", "u2", "u3")
    position_indices, velocity_indices = (0, 1, 2), (3, 4, 5)
    state_box = Box.symmetric(X_MAX)
    control_box = Box.symmetric(U_MAX)

    def __init__(self, load_mass: float = 0.0):
        load_mass = float(load_mass)
        if not 0.0 <= load_mass <= 15.0:
            raise ValueError(f"load_mass must lie in [0, 15] kg, got {load_mass}")
        self.load_mass = load_mass

    def config(self) -> dict:
        return {"load_mass": self.load_mass}

    # --- model terms, component-wise in any namespace ---------------------------------
    def _coefficients(self):
        m = self.load_mass
        return dict(
            a0=31.84621805 + 0.6052 * m, a1=9.76970625 + 0.125 * m, a2=6.0903 + 0.49 * m,
            a3=3.8352406 + 0.4802 * m, b1=3.29639, b2=0.0110568,
            c0=85.2298937 + 1.2104 * m, c1=12.1806 + 0.98 * m,
            d0=7.9484812 + 0.9604 * m, e0=12.5504812 + 0.9604 * m,
            g2=409.395825 + 4.905 * m, g3=119.491686 + 9.6138 * m,
        )

    def mass_matrix_terms(self, q, ops):
        """``M`` (3x3 nested list) and ``dM[i][k][j] = dM_kj / dq_i`` for joint angles ``q``."""
        k = self._coefficients()
        _, q2, q3 = q
        s2, c2 = ops.sin(q2), ops.cos(q2)
        s3, c3 = ops.sin(q3), ops.cos(q3)
        s23, c23 = ops.sin(q2 + q3), ops.cos(q2 + q3)
        s22, c22 = ops.sin(2 * q2), ops.cos(2 * q2)
        s223, c223 = ops.sin(2 * q2 + q3), ops.cos(2 * q2 + q3)
        s2233, c2233 = ops.sin(2 * q2 + 2 * q3), ops.cos(2 * q2 + 2 * q3)
        a0, a1, a2, a3 = k["a0"], k["a1"], k["a2"], k["a3"]
        b1, b2 = k["b1"], k["b2"]
        m11 = a0 - a1 * c22 + a2 * c3 - a2 * c223 - a3 * c2233
        m12 = -b1 * c2 - b2 * c23
        m13 = -b2 * c23
        m22 = k["c0"] + k["c1"] * c3
        m23 = k["d0"] + a2 * c3
        m33 = k["e0"]
        M = [[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]]
        zero = 0.0  # structural zeros stay Python floats so the Coriolis sum can skip them
        # derivatives with respect to q2 and q3 (q1 does not enter)
        d11_2 = 2 * a1 * s22 + 2 * a2 * s223 + 2 * a3 * s2233
        d11_3 = -a2 * s3 + a2 * s223 + 2 * a3 * s2233
        d12_2, d12_3 = b1 * s2 + b2 * s23, b2 * s23
        d13_2 = d13_3 = b2 * s23
        d22_3 = -k["c1"] * s3
        d23_3 = -a2 * s3
        dM1 = [[zero] * 3 for _ in range(3)]
        dM2 = [[d11_2, d12_2, d13_2], [d12_2, zero, zero], [d13_2, zero, zero]]
        dM3 = [[d11_3, d12_3, d13_3], [d12_3, d22_3, d23_3], [d13_3, d23_3, zero]]
        return M, [dM1, dM2, dM3]

    def gravity_terms(self, q, ops):
        """``g(q)`` as a list of 3 components (g = 9.81 folded in)."""
        k = self._coefficients()
        _, q2, q3 = q
        s23 = ops.sin(q2 + q3)
        return [0 * s23, -k["g2"] * ops.sin(q2) - k["g3"] * s23, -k["g3"] * s23]

    def rhs(self, x, u, ops):
        q, qd = x[:3], x[3:]
        M, dM = self.mass_matrix_terms(q, ops)
        g = self.gravity_terms(q, ops)
        coriolis = [christoffel_term(dM, qd, k) for k in range(3)]
        torque = [GEAR[i] * u[i] for i in range(3)]
        qdd = solve_sym3(M, [torque[i] - coriolis[i] - g[i] for i in range(3)])
        return [qd[0], qd[1], qd[2], *qdd]

    # --- problem data -----------------------------------------------------------------
    def holding_control(self, x) -> np.ndarray:
        """Voltages whose torque balances gravity at state ``x (n_x,)``: ``F(u) = g(q)``."""
        q = torch.as_tensor(np.asarray(x, dtype=np.float64)[:3])
        from torchtraj.systems import ops

        g = torch.stack([torch.as_tensor(c, dtype=torch.float64) for c in self.gravity_terms(list(q), ops.TORCH)])
        return (g / torch.tensor(GEAR, dtype=torch.float64)).numpy()

    @cached_property
    def x0(self) -> np.ndarray:
        return np.array(X0)

    @cached_property
    def x_goal(self) -> np.ndarray:
        return np.array(X_GOAL)

    @cached_property
    def u_goal(self) -> np.ndarray:
        return self.holding_control(self.x_goal)

    def point_to_point(self) -> PointToPointProblem:
        """The paper's problem: ``t_f + 1e-3 int |u|^2``, from ``x0`` to ``x_goal``, ``t_f`` free."""
        return PointToPointProblem(
            x_start=self.x0, x_goal=self.x_goal, state_box=self.state_box,
            control_box=self.control_box, u_goal=self.u_goal, final_time_bounds=(0.05, 5.0),
            time_weight=1.0, R=RHO, name="manutec_r3_point_to_point",
        )

    # --- kinematics -------------------------------------------------------------------
    def end_effector(self, q) -> torch.Tensor:
        """Cartesian tip positions [m] for joint angles ``q (..., 3)`` (or states ``(..., 6)``).

        Returns ``(..., 3)``; uses the pytorch-kinematics chain in ``data/manutec_r3.urdf``.
        """
        from torchtraj.systems.kinematics import manutec_r3_tip

        return manutec_r3_tip(q)
