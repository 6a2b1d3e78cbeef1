"""Direct collocation with IPOPT: build the NLP once, solve it from many start states.

    solver = DirectCollocation(robot, robot.point_to_point(), method="hermite_simpson", intervals=50)
    traj = solver.solve(robot.x0)                  # cold start from a linear guess
    again = solver.solve(x_near, warm_start=traj)  # primal + dual warm start

A failed solve is a value: ``traj.success`` is false and ``traj.status`` names the
reason (start outside the box or non-finite, IPOPT's status, a solver exception,
a non-finite solution).  Only bad arguments (wrong shapes, unknown options) raise.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import casadi as ca
import numpy as np

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.ocp.trajectory import Trajectory
from torchtraj.ocp.transcription import build_nlp, costates
from torchtraj.problem import PointToPointProblem
from torchtraj.systems import ControlSystem, checked_config, make_system, system_name
from torchtraj.validation import jsonable as _jsonable

#: IPOPT options used unless overridden (console output off)
DEFAULT_IPOPT = {"print_level": 0, "sb": "yes", "tol": 1e-8, "max_iter": 1000}
#: extra IPOPT options of the warm-start solver (primal + dual warm start)
WARM_IPOPT = {
    "warm_start_init_point": "yes", "mu_init": 1e-5,
    "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: the most collocation intervals a transcription may have (the NLP grows linearly with them; the
#: paper uses 50, far beyond 10 000 building it alone takes minutes and gigabytes)
MAX_INTERVALS = 10_000


@dataclass
class SolverSpec:
    """Plain data that rebuilds a :class:`DirectCollocation` (e.g. inside a worker process);
    ``system`` is an alias of :data:`torchtraj.systems.SYSTEMS` or a class path."""

    system: str
    system_config: dict = field(default_factory=dict)
    problem: dict | None = None
    method: str = "hermite_simpson"
    intervals: int = 50
    degree: int = 3
    ipopt_options: dict | None = None
    warm_start_options: dict | None = None
    final_time_guess: float | None = None

    def build(self) -> DirectCollocation:
        system = make_system(self.system, **self.system_config)
        problem = system.point_to_point() if self.problem is None else PointToPointProblem.from_dict(self.problem)
        return DirectCollocation(system, problem, method=self.method, intervals=self.intervals,
                                 degree=self.degree, ipopt_options=self.ipopt_options,
                                 warm_start_options=self.warm_start_options,
                                 final_time_guess=self.final_time_guess)

    def to_dict(self) -> dict:
        return _jsonable(asdict(self))


class DirectCollocation:
    """Transcribe ``problem`` for ``system`` once; :meth:`solve` it from any start state.

    ``method`` is ``"trapezoidal"``, ``"hermite_simpson"`` or ``"radau"`` (of ``degree``);
    ``intervals`` equal intervals in time.  ``ipopt_options`` override :data:`DEFAULT_IPOPT`;
    ``warm_start_options`` override :data:`WARM_IPOPT` for warm-started solves.
    ``final_time_guess`` defaults to the geometric mean of the final-time bounds.
    """

    def __init__(self, system: ControlSystem, problem: PointToPointProblem | None = None,
                 method: str = "hermite_simpson", intervals: int = 50, degree: int = 3,
                 ipopt_options: dict | None = None, warm_start_options: dict | None = None,
                 final_time_guess: float | None = None):
        problem = system.point_to_point() if problem is None else problem
        if (problem.n_x, problem.n_u) != (system.n_x, system.n_u):
            raise ShapeError(f"problem has n_x={problem.n_x}, n_u={problem.n_u} but {system.name} "
                             f"has n_x={system.n_x}, n_u={system.n_u}")
        self.system, self.problem = system, problem
        self.method, self.intervals, self.degree = method, int(intervals), int(degree)
        self.ipopt_options = {**DEFAULT_IPOPT, **(ipopt_options or {})}
        self.warm_start_options = {**WARM_IPOPT, **(warm_start_options or {})}
        lo, hi = problem.final_time_bounds
        self.final_time_guess = float(final_time_guess or (problem.final_time or np.sqrt(lo * hi)))
        self.nlp = build_nlp(system.casadi_dynamics(), problem, method, self.intervals, self.degree)
        self.scheme = self.nlp.scheme
        self._solver = self._make_solver(self.ipopt_options)
        self._warm_solver = None
        nlp = self.nlp
        self._mayer = ca.Function("mayer", [nlp.w], [nlp.mayer, nlp.mayer_grad])
        self._f_map = system.casadi_dynamics().map(nlp.x_idx.shape[0])

    # --- construction ----------------------------------------------------------------
    def _make_solver(self, options: dict) -> ca.Function:
        nlp = self.nlp
        try:
            return ca.nlpsol("collocation", "ipopt", {"x": nlp.w, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                             {"ipopt": dict(options), "print_time": False, "error_on_fail": False,
                              "show_eval_warnings": False})
        except RuntimeError as exc:
            raise ConfigError(f"IPOPT rejected the options {options}: {exc}") from exc

    def spec(self) -> SolverSpec:
        """Plain data rebuilding this solver (system alias or class path + config, problem dict, settings);
        refuses a system whose ``config()`` would not rebuild it in a worker (:func:`checked_config`)."""
        return SolverSpec(system=system_name(self.system), system_config=_jsonable(checked_config(self.system)),
                          problem=self.problem.to_dict(), method=self.method, intervals=self.intervals,
                          degree=self.degree, ipopt_options=dict(self.ipopt_options),
                          warm_start_options=dict(self.warm_start_options),
                          final_time_guess=self.final_time_guess)

    @property
    def settings(self) -> dict:
        """JSON-ready settings recorded in every trajectory (provenance)."""
        return _jsonable({
            "method": self.method, "intervals": self.intervals, "degree": self.degree,
            "ipopt_options": self.ipopt_options, "system": self.system.name,
            "system_config": self.system.config(), "problem": self.problem.name,
        })

    # --- initial guesses -------------------------------------------------------------
    def initial_guess(self, x_start: np.ndarray) -> np.ndarray:
        """Linear interpolation ``x_start -> x_goal`` (free goal components stay), ``u = u_goal``,
        ``t_f = final_time_guess``; returns the NLP vector ``w``."""
        nlp, prob = self.nlp, self.problem
        goal = np.where(prob.goal_fixed, np.nan_to_num(prob.x_goal), x_start)
        x = x_start[None] + nlp.tau[:, None] * (goal - x_start)[None]
        w = np.zeros(nlp.w.shape[0])
        w[nlp.x_idx] = x
        w[nlp.u_idx] = prob.control_box.clip(prob.u_goal)[None]
        if nlp.tf_idx is not None:
            lo, hi = prob.final_time_bounds
            w[nlp.tf_idx] = np.clip(self.final_time_guess, lo, hi)
        return w

    def _guess_from(self, traj: Trajectory, x_start: np.ndarray) -> np.ndarray:
        """Primal guess resampled from another trajectory (any grid or method)."""
        nlp = self.nlp
        w = self.initial_guess(x_start)
        tf = traj.final_time
        w[nlp.x_idx] = traj.state_at(nlp.tau * tf)
        w[nlp.u_idx] = traj.control_at(self.scheme.control_tau(nlp.tau) * tf)
        w[nlp.x_idx[0]] = x_start
        if nlp.tf_idx is not None:
            w[nlp.tf_idx] = tf
        return w

    def _compatible(self, traj: Trajectory) -> bool:
        state = traj.solver_state or {}
        return (traj.method == self.method and state.get("w") is not None
                and np.shape(state["w"]) == (self.nlp.w.shape[0],)
                and np.shape(state.get("lam_g")) == (self.nlp.g.shape[0],)
                and all(np.all(np.isfinite(state[k])) for k in ("w", "lam_x", "lam_g")))

    # --- solving ---------------------------------------------------------------------
    def _failed(self, x_start: np.ndarray, status: str, settings: dict) -> Trajectory:
        return Trajectory.failed(x_start, self.system.n_u, status, self.method, settings, self.degree)

    def solve(self, x_start=None, warm_start: Trajectory | None = None) -> Trajectory:
        """Solve from ``x_start (n_x,)`` (default: the problem's); returns a :class:`Trajectory`.

        With ``warm_start`` from the same solver settings, its primal and dual values
        seed IPOPT (with :data:`WARM_IPOPT`); from another grid or method, its
        resampled primal values do.  Never raises for a failed solve.
        """
        x_start = self.problem.x_start if x_start is None else x_start
        x_start = np.asarray(x_start, dtype=np.float64)
        if x_start.shape != (self.system.n_x,):
            raise ShapeError(f"x_start: expected shape ({self.system.n_x},), got {x_start.shape}")
        x_start = x_start.copy()
        settings = self.settings
        settings["warm_start"] = False
        if not np.all(np.isfinite(x_start)):
            return self._failed(x_start, "start state is not finite (NaN or inf)", settings)
        box = self.problem.state_box
        outside = np.flatnonzero((x_start < box.lower) | (x_start > box.upper))
        if outside.size:
            names = [self.system.state_names[i] for i in outside]
            return self._failed(x_start, f"start state outside the state box in {names}", settings)

        nlp = self.nlp
        args = {"p": x_start, "lbx": nlp.lbw, "ubx": nlp.ubw, "lbg": nlp.lbg, "ubg": nlp.ubg}
        solver = self._solver
        if warm_start is not None and self._compatible(warm_start):
            if self._warm_solver is None:
                self._warm_solver = self._make_solver({**self.ipopt_options, **self.warm_start_options})
            solver = self._warm_solver
            state = warm_start.solver_state
            args.update(x0=state["w"], lam_x0=state["lam_x"], lam_g0=state["lam_g"])
            settings["warm_start"] = True
        elif warm_start is not None and warm_start.t.size:
            args["x0"] = self._guess_from(warm_start, x_start)
        else:
            args["x0"] = self.initial_guess(x_start)
        start = time.perf_counter()
        try:
            sol = solver(**args)
        except RuntimeError as exc:  # evaluation errors inside CasADi/IPOPT
            return self._failed(x_start, f"solver error: {exc}", settings)
        wall = time.perf_counter() - start
        stats = solver.stats()
        return self._trajectory(x_start, sol, stats, wall, settings)

    def _trajectory(self, x_start, sol, stats, wall, settings) -> Trajectory:
        nlp = self.nlp
        w = np.asarray(sol["x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        status = str(stats.get("return_status", "unknown"))
        tf = float(w[nlp.tf_idx]) if nlp.tf_idx is not None else float(self.problem.final_time)
        x = w[nlp.x_idx]
        u = self.scheme.controls_on_grid(nlp.tau, w[nlp.u_idx])
        mayer, mayer_grad = (np.asarray(v).ravel() for v in self._mayer(w))
        costate = costates(nlp, lam_g, lam_x, mayer_grad)
        xdot = np.asarray(self._f_map(x.T, u.T)).T
        cost = float(np.asarray(sol["f"]).ravel()[0])
        finite = all(np.all(np.isfinite(a)) for a in (w, lam_g, lam_x, xdot)) and np.isfinite(cost)
        success = status in SUCCESS_STATUSES and finite
        if not finite:
            status = f"non-finite solution ({status})"
        return Trajectory(
            t=nlp.tau * tf, x=x, u=u, costate=costate, x_start=x_start, final_time=tf, cost=cost,
            success=bool(success), status=status, iterations=int(stats.get("iter_count", 0)),
            wall_time=float(wall), method=self.method, settings=settings, xdot=xdot,
            degree=self.degree, lagrange_cost=float(cost - mayer[0]),
            solver_state={"w": w, "lam_x": lam_x, "lam_g": lam_g},
        )
