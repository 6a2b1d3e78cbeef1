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
#: largest batch (rows) for the fused torch right-hand side; larger batches go component-wise
FUSED_MAX_BATCH = 512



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
    at the tip; Coriolis terms from the Christoffel symbols of ``M``.  ``link_scale`` scales the
    arm's own (load-free) part of every inertia and gravity coefficient: link masses and inertias
    off by that factor, for plants that differ from the model (1: the DFVLR model).
    """

    state_names = ("q1", "q2", "q3", "qd1", "qd2", "qd3")
    state_units = ("rad", "rad", "rad", "rad/s", "rad/s", "rad/s")
    control_names = ("u1", "u2", "u3")
    position_indices, velocity_indices = (0, 1, 2), (3, 4, 5)
    state_box = Box.symmetric(X_MAX)
    control_box = Box.symmetric(U_MAX)

    def __init__(self, load_mass: float = 0.0, link_scale: float = 1.0):
        load_mass, link_scale = float(load_mass), float(link_scale)
        if not 0.0 <= load_mass <= 15.0:
            raise ValueError(f"load_mass must lie in [0, 15] kg, got {load_mass}")
        if not 0.0 < link_scale < np.inf:
            raise ValueError(f"link_scale must be positive and finite, got {link_scale}")
        self.load_mass, self.link_scale = load_mass, link_scale

    def config(self) -> dict:
        # link_scale only when it is not the model's, so that the nominal arm's records stay as they were
        return {"load_mass": self.load_mass, **({"link_scale": self.link_scale} if self.link_scale != 1.0 else {})}

    # --- model terms, component-wise in any namespace ---------------------------------
    def _coefficients(self):
        m, s = self.load_mass, getattr(self, "link_scale", 1.0)
        return dict(
            a0=31.84621805 * s + 0.6052 * m, a1=9.76970625 * s + 0.125 * m, a2=6.0903 * s + 0.49 * m,
            a3=3.8352406 * s + 0.4802 * m, b1=3.29639 * s, b2=0.0110568 * s,
            c0=85.2298937 * s + 1.2104 * m, c1=12.1806 * s + 0.98 * m,
            d0=7.9484812 * s + 0.9604 * m, e0=12.5504812 * s + 0.9604 * m,
            g2=409.395825 * s + 4.905 * m, g3=119.491686 * s + 9.6138 * m,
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

    # --- fused torch formulation ------------------------------------------------------
    def _fused_tables(self) -> dict[str, np.ndarray]:
        """Coefficient tables of the fused torch right-hand side (float64 numpy, built once).

        With the angles ``A = (q2, q3, q2+q3, 2q2, 2q2+q3, 2q2+2q3) = q_23 @ angles``, ``S = sin A``,
        ``C = cos A``: the six distinct mass-matrix entries ``m = (m11, m12, m13, m22, m23, m33) =
        m_const + C @ m_cos.T``; gravity ``g = S @ grav.T``; Coriolis ``c = (qd qd^T (x) S) @ cor.T``
        (all products ``qd_i qd_j S_f``); Cramer's rule: cofactors ``(c11, c12, c13, c22, c23, c33) =
        (m m^T) @ cof.T`` and ``M^-1 b = ((cofactors b^T) @ adj.T) / det``.  The same equations as
        :meth:`mass_matrix_terms`, :meth:`gravity_terms`, :func:`christoffel_term` and
        :func:`~torchtraj.systems.ops.solve_sym3`; every table entry is a model coefficient, a
        Christoffel weight or +-1.
        """
        cached = self.__dict__.get("_fused")
        if cached is not None:
            return cached
        k = self._coefficients()
        a0, a1, a2, a3, b1, b2 = k["a0"], k["a1"], k["a2"], k["a3"], k["b1"], k["b2"]
        c0, c1, d0, e0, g2, g3 = k["c0"], k["c1"], k["d0"], k["e0"], k["g2"], k["g3"]
        # trigonometric features 0..5: the angles q2, q3, q2+q3, 2q2, 2q2+q3, 2q2+2q3
        angles = np.array([[1.0, 0.0, 1.0, 2.0, 2.0, 2.0], [0.0, 1.0, 1.0, 0.0, 1.0, 2.0]])
        m_const = np.array([a0, 0.0, 0.0, c0, d0, e0])
        m_cos = np.array([
            [0.0, a2, 0.0, -a1, -a2, -a3],   # m11
            [-b1, 0.0, -b2, 0.0, 0.0, 0.0],  # m12
            [0.0, 0.0, -b2, 0.0, 0.0, 0.0],  # m13
            [0.0, c1, 0.0, 0.0, 0.0, 0.0],   # m22
            [0.0, a2, 0.0, 0.0, 0.0, 0.0],   # m23
            np.zeros(6),                     # m33
        ])
        zero = np.zeros(6)
        d11_2 = np.array([0.0, 0.0, 0.0, 2 * a1, 2 * a2, 2 * a3])
        d11_3 = np.array([0.0, -a2, 0.0, 0.0, a2, 2 * a3])
        d12_2 = np.array([b1, 0.0, b2, 0.0, 0.0, 0.0])
        d_b2 = np.array([0.0, 0.0, b2, 0.0, 0.0, 0.0])  # d12_3 = d13_2 = d13_3 = b2 s23
        d22_3 = np.array([0.0, -c1, 0.0, 0.0, 0.0, 0.0])
        d23_3 = np.array([0.0, -a2, 0.0, 0.0, 0.0, 0.0])
        dM = np.array([  # dM[i][k][j] = dM_kj / dq_i, as sine coefficients
            [[zero] * 3] * 3,
            [[d11_2, d12_2, d_b2], [d12_2, zero, zero], [d_b2, zero, zero]],
            [[d11_3, d_b2, d_b2], [d_b2, d22_3, d23_3], [d_b2, d23_3, zero]],
        ])
        # c_k + g_k = sum_{p, f} cg[k, p, f] P_p S_f with P = (1, qd_i qd_j for all i, j): gravity at p = 0,
        # the Coriolis coefficients at the pairs i <= j (the pairs i > j stay zero)
        cg = np.zeros((3, 10, 6))
        cg[1, 0] = [-g2, 0.0, -g3, 0.0, 0.0, 0.0]
        cg[2, 0] = [0.0, 0.0, -g3, 0.0, 0.0, 0.0]
        for kk in range(3):
            for i in range(3):
                for j in range(i, 3):
                    weight = 0.5 if i == j else 1.0
                    cg[kk, 1 + 3 * i + j] = weight * (dM[i][kk][j] + dM[j][kk][i] - dM[kk][i][j])
        # the full symmetric cofactor matrix, entry (k, j) = m[a] m[b] - m[c] m[d], from the products m_p m_q
        # (index 6 p + q); each column has one +1 and one -1, so the product with it is exact
        cofactor = {(0, 0): (3, 5, 4, 4), (0, 1): (2, 4, 1, 5), (0, 2): (1, 4, 2, 3),
                    (1, 1): (0, 5, 2, 2), (1, 2): (1, 2, 0, 4), (2, 2): (0, 3, 1, 1)}
        cof_t = np.zeros((36, 9))
        for kk in range(3):
            for j in range(3):
                a, b, c, d = cofactor[(min(kk, j), max(kk, j))]
                cof_t[6 * a + b, 3 * kk + j] += 1.0
                cof_t[6 * c + d, 3 * kk + j] -= 1.0
        cached = {"angles": angles, "m_const": m_const, "m_cos": m_cos, "cg": cg.reshape(3, 60), "cof_t": cof_t,
                  "gear": np.array(GEAR)}
        self.__dict__["_fused"] = cached
        return cached

    def _fused_tensors(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`_fused_tables` as tensors in ``like``'s dtype and device (cached per dtype/device)."""
        key = (like.dtype, like.device)
        store = self.__dict__.setdefault("_fused_torch", {})
        if key not in store:
            store[key] = {name: torch.as_tensor(v, dtype=like.dtype, device=like.device)
                          for name, v in self._fused_tables().items()}
        return store[key]

    def __getstate__(self):  # the tensor caches are rebuilt lazily (they may live on a GPU)
        return {k: v for k, v in super().__getstate__().items() if not k.startswith("_fused")}

    def _torch_dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Fused torch right-hand side: about 20 kernels on ``(B, k)`` blocks (the component-wise :meth:`rhs`
        costs about 150 kernels on ``(B,)``, dispatch-bound at the simulator's batch sizes).

        Multi-term sums are row-wise reductions, so a row's result does not depend on the batch it is
        in; the two matrix products (angles, cofactors) are exact.  Equations: :meth:`_fused_tables`.
        Batches above :data:`FUSED_MAX_BATCH` rows use the component-wise formulation (the two agree to
        round-off).
        """
        batch = x.shape[:-1]
        x, u = x.reshape(-1, 6), u.reshape(-1, 3)
        n = x.shape[0]
        if n > FUSED_MAX_BATCH:  # the fused blocks do ~10x the arithmetic: wasteful once dispatch is amortised
            return super()._torch_dynamics(x, u).reshape(*batch, 6)
        tb = self._fused_tensors(x)
        qd = x[:, 3:]
        ang = x[:, 1:3] @ tb["angles"]  # (B, 6), exact: sums of two multiples by 0, 1 or 2
        S, C = torch.sin(ang), torch.cos(ang)
        m = (C.unsqueeze(-2) * tb["m_cos"]).sum(-1) + tb["m_const"]  # (B, 6) distinct entries of M
        P = torch.cat([torch.ones_like(qd[:, :1]), (qd.unsqueeze(-1) * qd.unsqueeze(-2)).reshape(n, 9)], -1)
        PS = (P.unsqueeze(-1) * S.unsqueeze(-2)).reshape(n, 1, 60)
        b = tb["gear"] * u - (PS * tb["cg"]).sum(-1)  # F(u) - c - g, (B, 3)
        cof = ((m.unsqueeze(-1) * m.unsqueeze(-2)).reshape(n, 36) @ tb["cof_t"]).reshape(n, 3, 3)
        det = (m[:, :3] * cof[:, 0]).sum(-1, keepdim=True)
        qdd = (cof * b.unsqueeze(-2)).sum(-1) / det  # M^-1 b by Cramer's rule
        return torch.cat([qd, qdd], -1).reshape(*batch, 6)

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
