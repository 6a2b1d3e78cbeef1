"""Direct-collocation transcriptions of a :class:`PointToPointProblem` into an SX NLP.

Time is normalised, ``t = t_f * tau`` with ``tau in [0, 1]`` split into ``N`` equal
intervals of length ``h = t_f / N`` (``t_f`` is a decision variable when the final
time is free).  Every transcription writes its defects in the form
``x_next - x - h (...)`` (or the differential form ``sum_r D_rj X_r - h f_j`` for
Radau), so with CasADi's sign convention (``grad f + J_g' lam_g + lam_x = 0``) the
co-state at a collocation point is ``-lam / w`` with ``w`` the point's quadrature
weight in ``tau`` (1 for an interval's integral-form defect).  The start state is
the NLP parameter ``p``; ``x(0) - p = 0`` is a constraint whose multiplier ``mu``
gives ``lambda(0) = dJ*/dx_start = -mu`` exactly.

Methods, each a :class:`Scheme` owning its grid, defects, co-state recovery, control grid and
interpolation: ``trapezoidal`` (grid = nodes), ``hermite_simpson`` (separated form, grid = nodes
and midpoints) and ``radau`` (Legendre-Gauss-Radau collocation of degree ``d``, grid = node 0 then
the ``d`` collocation points of each interval).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.ocp import interpolation
from torchtraj.problem import PointToPointProblem


def radau_points(degree: int) -> np.ndarray:
    """``tau_0 = 0`` followed by the ``degree`` Radau collocation points in ``(0, 1]``: ``(degree + 1,)``."""
    return np.concatenate([[0.0], np.asarray(ca.collocation_points(degree, "radau"), dtype=float)])


def _lagrange_coefficients(nodes: np.ndarray) -> np.ndarray:
    """Coefficient rows ``(m, m)`` of the Lagrange basis on ``nodes`` (highest power first)."""
    m = len(nodes)
    coeffs = np.zeros((m, m))
    for i in range(m):
        poly = np.poly1d([1.0])
        for j in range(m):
            if j != i:
                poly *= np.poly1d([1.0, -nodes[j]]) / (nodes[i] - nodes[j])
        coeffs[i] = poly.coeffs
    return coeffs


def radau_matrices(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """``D (d+1, d)`` with ``D[r, j] = l_r'(tau_j)`` on ``tau_0..tau_d`` at collocation point ``j``,
    and Radau quadrature weights ``w (d,)`` (sum 1) of the collocation points."""
    tau = radau_points(degree)
    basis = _lagrange_coefficients(tau)
    D = np.array([[np.polyval(np.polyder(basis[r]), tau[j]) for j in range(1, degree + 1)]
                  for r in range(degree + 1)])
    colloc = _lagrange_coefficients(tau[1:])
    w = np.array([np.polyval(np.polyint(colloc[j]), 1.0) for j in range(degree)])
    return D, w


class Scheme:
    """One transcription method: its grid, defects and quadrature, co-state recovery, control grid
    and interpolation.  Look one up by name with :func:`scheme_for` (the only place a method name is
    compared)."""

    name: str = ""

    def __init__(self, degree: int = 3):
        self.degree = int(degree)

    # --- grid ------------------------------------------------------------------------
    @property
    def points_per_interval(self) -> int:
        """Grid points each interval adds."""
        raise NotImplementedError

    def tau(self, intervals: int) -> np.ndarray:
        """Normalised times ``(N * points_per_interval + 1,)`` of the state grid."""
        return np.linspace(0.0, 1.0, intervals * self.points_per_interval + 1)

    def n_controls(self, n_states: int) -> int:
        """Control points of a grid of ``n_states`` state points (a control on every state point)."""
        return n_states

    def control_tau(self, tau: np.ndarray) -> np.ndarray:
        """Normalised times of the control points, from the state grid's ``tau``."""
        return tau

    def controls_on_grid(self, tau: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Controls ``(T, n_u)`` on the state grid from the NLP's control points."""
        return u

    @property
    def needs_slopes(self) -> bool:
        """Whether the state interpolation uses the slopes ``xdot`` at the grid points."""
        return True

    # --- transcription and co-states ---------------------------------------------------
    def transcribe(self, b, X, U, dynamics, lagrange, h, N: int):
        """Add the defects of every interval to the builder ``b``; returns ``(rows (N, r), running cost)``."""
        raise NotImplementedError

    def interior_costates(self, out: np.ndarray, lam_def: np.ndarray, N: int) -> None:
        """Fill the co-states ``out (T, n_x)`` at the interior points from the defect multipliers."""
        raise NotImplementedError

    def finish_costates(self, out: np.ndarray, lam_def: np.ndarray) -> None:  # noqa: B027 - optional
        """Co-states that need both ends first (Hermite-Simpson midpoints)."""

    # --- interpolation -----------------------------------------------------------------
    def state_at(self, t_grid, x, xdot, t) -> np.ndarray:
        """States ``(q, n_x)`` at times ``t (q,)`` from grid data ``t_grid (T,)``, ``x``, ``xdot (T, n_x)``."""
        raise NotImplementedError

    def control_at(self, t_grid, u, t) -> np.ndarray:
        """Controls ``(q, n_u)`` at times ``t (q,)`` from grid data ``t_grid (T,)``, ``u (T, n_u)``."""
        stride = self.points_per_interval
        _, i0 = interpolation.locate(t, t_grid, stride)
        return interpolation.polynomial_at(t_grid, u, t, i0, 0, stride + 1)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(degree={self.degree})"


def _point_terms(X, U, dynamics, lagrange) -> tuple[list, list]:
    """The dynamics ``F`` and the Lagrange integrand ``L`` at every grid point (lists of length ``T``)."""
    return [dynamics(x, u) for x, u in zip(X, U)], [lagrange(x, u) for x, u in zip(X, U)]


class TrapezoidalScheme(Scheme):
    """Trapezoidal collocation: grid = nodes; controls piecewise linear, states piecewise quadratic."""

    name = "trapezoidal"

    @property
    def points_per_interval(self) -> int:
        return 1

    def transcribe(self, b, X, U, dynamics, lagrange, h, N):
        F, L = _point_terms(X, U, dynamics, lagrange)
        running = ca.SX(0)
        defects = []
        for k in range(N):
            defects.append([b.eq(X[k + 1] - X[k] - h / 2 * (F[k] + F[k + 1]))])
            running += h / 2 * (L[k] + L[k + 1])
        return defects, running

    def interior_costates(self, out, lam_def, N):
        mid = -lam_def[:, 0]  # lambda at interval midpoints
        out[1:-1] = (mid[:-1] + mid[1:]) / 2

    def state_at(self, t_grid, x, xdot, t):
        h, s, x0, _, f0, f1 = interpolation.end_point_data(1, t_grid, x, xdot, t)
        return x0 + h * (f0 * s + (f1 - f0) * s**2 / 2)


class HermiteSimpsonScheme(Scheme):
    """Hermite-Simpson collocation (separated form): grid = nodes and midpoints; controls piecewise
    quadratic, states cubic Hermite."""

    name = "hermite_simpson"

    @property
    def points_per_interval(self) -> int:
        return 2

    def transcribe(self, b, X, U, dynamics, lagrange, h, N):
        F, L = _point_terms(X, U, dynamics, lagrange)
        running = ca.SX(0)
        defects = []
        for k in range(N):
            a, m, e = 2 * k, 2 * k + 1, 2 * k + 2
            interp = b.eq(X[m] - (X[a] + X[e]) / 2 - h / 8 * (F[a] - F[e]))
            simpson = b.eq(X[e] - X[a] - h / 6 * (F[a] + 4 * F[m] + F[e]))
            defects.append([interp, simpson])
            running += h / 6 * (L[a] + 4 * L[m] + L[e])
        return defects, running

    def interior_costates(self, out, lam_def, N):
        # -beta_k is the Simpson mean of lambda over interval k, alpha_k = (2h/3) lambda'(midpoint);
        # nodes and midpoints below are 4th-order accurate on LQ problems
        alpha, beta = lam_def[:, 0], lam_def[:, 1]
        out[2:-1:2] = -(beta[:-1] + beta[1:]) / 2 + (alpha[:-1] - alpha[1:]) / 4

    def finish_costates(self, out, lam_def):
        out[1::2] = (-6 * lam_def[:, 1] - out[:-1:2] - out[2::2]) / 4

    def state_at(self, t_grid, x, xdot, t):
        return interpolation.cubic_hermite(*interpolation.end_point_data(2, t_grid, x, xdot, t))


class RadauScheme(Scheme):
    """Legendre-Gauss-Radau collocation of ``degree`` points per interval: grid = node 0, then the
    collocation points of each interval; controls on the collocation points only."""

    name = "radau"

    def __init__(self, degree: int = 3):
        super().__init__(degree)
        if not 1 <= self.degree <= 9:
            raise ConfigError(f"radau degree must lie in 1..9, got {degree}")

    @property
    def points_per_interval(self) -> int:
        return self.degree

    def tau(self, intervals):
        local = radau_points(self.degree)
        return np.concatenate([[0.0]] + [(k + local[1:]) / intervals for k in range(intervals)])

    def n_controls(self, n_states):
        return n_states - 1

    def control_tau(self, tau):
        return tau[1:]

    def controls_on_grid(self, tau, u):
        d = self.degree  # controls live on collocation points: extrapolate to t = 0
        u0 = interpolation.lagrange_eval(tau[1:d + 1], u[:d], np.array([0.0]))[0]
        return np.concatenate([u0[None], u])

    @property
    def needs_slopes(self) -> bool:
        return False

    def transcribe(self, b, X, U, dynamics, lagrange, h, N):
        d = self.degree
        D, wq = radau_matrices(d)
        running = ca.SX(0)
        rows = []
        for k in range(N):
            pts = [X[k * d + r] for r in range(d + 1)]
            interval_rows = []
            for j in range(d):
                xj, uj = pts[j + 1], U[k * d + j]
                slope = sum(float(D[r, j]) * pts[r] for r in range(d + 1))
                interval_rows.append(b.eq(slope - h * dynamics(xj, uj)))
                running += h * float(wq[j]) * lagrange(xj, uj)
            rows.append(interval_rows)
        return rows, running

    def interior_costates(self, out, lam_def, N):
        _, wq = radau_matrices(self.degree)
        out[1:] = (-lam_def / wq[None, :, None]).reshape(N * self.degree, out.shape[1])

    def state_at(self, t_grid, x, xdot, t):
        stride = self.degree
        _, i0 = interpolation.locate(t, t_grid, stride)
        return interpolation.polynomial_at(t_grid, x, t, i0, 0, stride + 1)

    def control_at(self, t_grid, u, t):
        stride = self.degree
        _, i0 = interpolation.locate(t, t_grid, stride)
        return interpolation.polynomial_at(t_grid, u, t, i0, 1, stride)


#: the transcription methods by name
SCHEMES: dict[str, type[Scheme]] = {cls.name: cls for cls in (TrapezoidalScheme, HermiteSimpsonScheme, RadauScheme)}
METHODS = tuple(SCHEMES)


def scheme_for(method: str | Scheme, degree: int = 3) -> Scheme:
    """The :class:`Scheme` of ``method`` (``"trapezoidal"``, ``"hermite_simpson"``, ``"radau"``)."""
    if isinstance(method, Scheme):
        return method
    if method not in SCHEMES:
        raise ConfigError(f"unknown collocation method {method!r}; choose one of {list(METHODS)}")
    return SCHEMES[method](degree) if method == RadauScheme.name else SCHEMES[method]()


def points_per_interval(method: str, degree: int) -> int:
    """Grid points each interval adds: 1 (trapezoidal), 2 (Hermite-Simpson), ``degree`` (Radau)."""
    return scheme_for(method, degree).points_per_interval


@dataclass
class NLP:
    """The symbolic NLP and the index maps that read a solution back.

    ``x_idx (T, n_x)`` and ``u_idx (T_u, n_u)`` index ``w``; ``tau (T,)`` is the
    normalised time of each state grid point; ``tf_idx`` is ``None`` for a fixed
    final time.  ``g_init (n_x,)`` / ``g_goal (k,)`` index the start and goal rows of ``g``.
    """

    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x_idx: np.ndarray
    u_idx: np.ndarray
    tau: np.ndarray
    tf_idx: int | None
    g_init: np.ndarray
    g_goal: np.ndarray
    g_defects: np.ndarray  # (N, rows per interval, n_x)
    goal_mask: np.ndarray  # (n_x,) bool
    mayer: ca.SX
    mayer_grad: ca.SX  # d(Mayer)/dx(t_f), (n_x,)
    method: str
    intervals: int
    degree: int
    scheme: Scheme | None = None


class _Builder:
    """Accumulates decision variables and constraints with their bounds."""

    def __init__(self):
        self.w, self.lbw, self.ubw = [], [], []
        self.g, self.lbg, self.ubg = [], [], []
        self.nw = self.ng = 0

    def var(self, name: str, size: int, lower, upper) -> tuple[ca.SX, np.ndarray]:
        sym = ca.SX.sym(name, size)
        self.w.append(sym)
        self.lbw.append(np.broadcast_to(np.asarray(lower, float), (size,)))
        self.ubw.append(np.broadcast_to(np.asarray(upper, float), (size,)))
        idx = np.arange(self.nw, self.nw + size)
        self.nw += size
        return sym, idx

    def eq(self, expr: ca.SX, value=0.0) -> np.ndarray:
        size = expr.shape[0]
        self.g.append(expr)
        self.lbg.append(np.broadcast_to(np.asarray(value, float), (size,)))
        self.ubg.append(np.broadcast_to(np.asarray(value, float), (size,)))
        idx = np.arange(self.ng, self.ng + size)
        self.ng += size
        return idx


def build_nlp(dynamics: ca.Function, problem: PointToPointProblem, method: str,
              intervals: int, degree: int = 3) -> NLP:
    """Transcribe ``problem`` with ``dynamics (x, u) -> xdot`` into an :class:`NLP`."""
    scheme = scheme_for(method, degree)
    if int(intervals) < 1:
        raise ConfigError(f"intervals must be a positive integer, got {intervals}")
    N, d = int(intervals), int(degree)
    n_x, n_u = problem.n_x, problem.n_u
    b = _Builder()
    sx_lo, sx_hi = problem.state_box.lower, problem.state_box.upper
    su_lo, su_hi = problem.control_box.lower, problem.control_box.upper

    if problem.free_final_time:
        tf, tf_i = b.var("tf", 1, *problem.final_time_bounds)
        tf_idx = int(tf_i[0])
    else:
        tf, tf_idx = ca.SX(problem.final_time), None
    h = tf / N
    p = ca.SX.sym("x_start", n_x)
    x_ref, u_ref = ca.DM(problem.x_ref), ca.DM(problem.u_ref)
    Q, R = ca.DM(problem.Q), ca.DM(problem.R)
    use_q, use_r = bool(np.any(problem.Q)), bool(np.any(problem.R))

    def lagrange(x, u):
        out = ca.SX(0)
        if use_q:
            out += ca.bilin(Q, x - x_ref, x - x_ref)
        if use_r:
            out += ca.bilin(R, u - u_ref, u - u_ref)
        return out

    stride = scheme.points_per_interval
    T = N * stride + 1
    # state grid: x_0 unbounded (it equals the parameter), the rest in the box
    X, x_idx = [], []
    for i in range(T):
        lo, hi = (-np.inf, np.inf) if i == 0 else (sx_lo, sx_hi)
        sym, idx = b.var(f"x{i}", n_x, lo, hi)
        X.append(sym)
        x_idx.append(idx)
    n_u_points = scheme.n_controls(T)
    U, u_idx = [], []
    for i in range(n_u_points):
        sym, idx = b.var(f"u{i}", n_u, su_lo, su_hi)
        U.append(sym)
        u_idx.append(idx)

    g_init = b.eq(X[0] - p)
    tau = scheme.tau(N)
    defects, running = scheme.transcribe(b, X, U, dynamics, lagrange, h, N)

    x_f = X[-1]
    fixed = problem.goal_fixed
    g_goal = b.eq(x_f[np.flatnonzero(fixed).tolist()], problem.x_goal[fixed]) if fixed.any() \
        else np.zeros(0, dtype=int)
    mayer = problem.time_weight * tf
    if np.any(problem.Q_f):
        dx = x_f - ca.DM(np.nan_to_num(problem.x_goal))
        mayer = mayer + ca.bilin(ca.DM(problem.Q_f), dx, dx)
    return NLP(
        w=ca.vertcat(*b.w), p=p, f=mayer + running, g=ca.vertcat(*b.g),
        lbw=np.concatenate(b.lbw), ubw=np.concatenate(b.ubw),
        lbg=np.concatenate(b.lbg), ubg=np.concatenate(b.ubg),
        x_idx=np.stack(x_idx), u_idx=np.stack(u_idx), tau=tau, tf_idx=tf_idx,
        g_init=g_init, g_goal=g_goal, g_defects=np.array(defects, dtype=int), goal_mask=fixed.copy(),
        mayer=mayer, mayer_grad=ca.gradient(mayer, x_f),
        method=scheme.name, intervals=N, degree=d, scheme=scheme,
    )


def costates(nlp: NLP, lam_g: np.ndarray, lam_x: np.ndarray, terminal_grad: np.ndarray) -> np.ndarray:
    """Co-state estimates ``(T, n_x)`` on the state grid from the NLP multipliers.

    ``terminal_grad (n_x,)`` is ``d(Mayer)/dx(t_f)``.
    ``lambda(0) = -mu_init``; the final point uses the KKT identity
    ``lambda(t_f) = dPhi/dx + nu_goal + lam_x`` (multipliers of goal and bounds).
    """
    n_x = nlp.x_idx.shape[1]
    T = nlp.x_idx.shape[0]
    N = nlp.intervals
    out = np.empty((T, n_x))
    lam_def = lam_g[nlp.g_defects]  # (N, rows, n_x)
    scheme = nlp.scheme or scheme_for(nlp.method, nlp.degree)
    scheme.interior_costates(out, lam_def, N)
    out[0] = -lam_g[nlp.g_init]
    nu = np.zeros(n_x)
    nu[nlp.goal_mask] = lam_g[nlp.g_goal]
    out[-1] = terminal_grad + nu + lam_x[nlp.x_idx[-1]]
    scheme.finish_costates(out, lam_def)
    return out
