"""The iterative learning loop of the paper's Fig. 1.

One iteration: solve the OCP from the current start (warm-started from the nearest
stored trajectory), store the trajectory, offer its data points to the approximator
(through the filter) and refit, let every strategy observe the trajectory, and ask
the combination for the next start.  A failed solve is logged and adds no data.

After each iteration the loop state is saved atomically, so a killed run started
again with the same settings continues from the last completed iteration; a
trajectory already in the store is read back instead of solved again.

Every setting is checked when the loop is built, and an existing run directory is
checked (fingerprint, checksums) before anything is written to it, so a refused run
changes nothing on disk.  One process at a time writes a run directory (a lock);
a run that ends without a single successful trajectory raises :class:`NoSuccessError`
after saving what it computed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import random
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from torchtraj.errors import ConfigError, NoSuccessError, OutOfBoundsError, ShapeError, StoreError
from torchtraj.io import atomic_write_bytes
from torchtraj.learning.callbacks import IterationEnd, LoopCallback
from torchtraj.learning.context import StrategySimulation, make_flow, make_rollout
from torchtraj.learning.loggers import make_logger
from torchtraj.learning.settings import HermiteSimpson, Transcription
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.problem import PointToPointProblem
from torchtraj.run import RunDirectory, RunInfo
from torchtraj.simulation.handover import Handover
from torchtraj.strategies import Candidate, RoundRobin, Strategy, StrategyContext
from torchtraj.strategies.config import plain
from torchtraj.systems import ControlSystem, checked_config, system_name
from torchtraj.threads import pinned_threads

log = logging.getLogger("torchtraj.learning")


@dataclass
class LoopResult:
    """What a finished (or stopped) run produced."""

    run_dir: Path
    successes: int
    attempts: int
    records: list[dict] = field(default_factory=list)
    stopped_because: str = ""


def _rng_state() -> dict:
    """The global RNG states as tensors and plain data (a checkpoint holds nothing else)."""
    name, key, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": {"name": str(name), "key": torch.from_numpy(np.asarray(key, dtype=np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
            "python": {"version": int(version), "state": torch.tensor(internal, dtype=torch.int64),
                       "gauss_next": None if gauss_next is None else float(gauss_next)}}


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    npy, py = state["numpy"], state["python"]
    np.random.set_state((npy["name"], npy["key"].numpy().astype(np.uint32), npy["pos"], npy["has_gauss"],
                         npy["cached_gaussian"]))
    random.setstate((py["version"], tuple(int(v) for v in py["state"].tolist()), py["gauss_next"]))


def nearest(trajectories: dict, x_start: np.ndarray):
    """The stored successful trajectory whose start is nearest to ``x_start (n_x,)`` (or None)."""
    best, best_d = None, np.inf
    for traj in trajectories.values():
        if traj.success:
            d = float(np.linalg.norm(traj.x_start - x_start))
            if d < best_d:
                best, best_d = traj, d
    return best


class LearningLoop:
    """Learn a policy for ``system`` from optimal trajectories (see the module docstring).

    ``strategy`` is one strategy or a list (combined with :class:`RoundRobin`).
    ``budget`` successful trajectories; at most ``max_failures`` failed solves (default:
    ``budget``).  ``points_per_trajectory`` data points per trajectory, evenly spaced in
    time (``point_spacing="control"``: denser where the control changes fast; see
    :meth:`Trajectory.sample`).  ``data_filter`` overrides the approximator's default filter.
    ``seed`` is the run's seed, seen by strategies that draw random numbers without a seed of
    their own (scrambled Halton, uniform ball, Latin hypercube, DAgger).  ``threads``: torch and
    BLAS threads for the run (default 1, so that a run stores the same data whatever the
    machine's thread setting; ``None`` leaves the process's setting).  ``handover`` (a
    :class:`~torchtraj.simulation.Handover` or its dict) is recorded for :func:`torchtraj.load_policy`
    and the evaluation; it does not change what the run learns.

    ``logger``: a shorthand (``"csv"``, ``"tensorboard"``, ``"none"``), a ``{class_path, init_args}``
    mapping of any Lightning logger or an instance (:func:`~torchtraj.learning.loggers.make_logger`);
    it gets the run's settings as hyperparameters and every attempt's numbers.  ``callbacks``
    (:class:`~torchtraj.learning.callbacks.LoopCallback`) are called after every iteration and add
    their numbers to its record, e.g. the validation on a few test starts that
    :func:`torchtraj.experiment.fit` builds from its ``validation`` settings.

    :meth:`run` writes ``run.json`` (:class:`~torchtraj.run.RunInfo`, with its checksum) once the
    directory is checked and locked, before the first iteration, so a run
    started from Python loads like one started by the CLI or a study.
    """

    def __init__(self, system: ControlSystem, approximator, strategy: Strategy | list[Strategy],
                 run_dir: str | Path, problem: PointToPointProblem | None = None,
                 solver: Transcription | None = None, data_filter=None, budget: int = 30,
                 points_per_trajectory: int = 40, max_failures: int | None = None,
                 simulation: StrategySimulation | None = None, progress: bool = True,
                 logger="csv", fingerprint: dict | None = None, handover=None, seed: int = 0,
                 threads: int | None = 1, point_spacing: str = "uniform",
                 callbacks: Sequence[LoopCallback] = ()):
        _check_count("budget", budget, 1)
        _check_count("points_per_trajectory", points_per_trajectory, 2, MAX_POINTS_PER_TRAJECTORY)
        if max_failures is not None:
            _check_count("max_failures", max_failures, 0)
        self.system = system
        self.problem = system.point_to_point() if problem is None else problem
        self.approximator = approximator
        self.strategy = RoundRobin(list(strategy)) if isinstance(strategy, (list, tuple)) else strategy
        self.solver_settings = solver or HermiteSimpson()
        self.data_filter = data_filter
        self.budget, self.points = int(budget), int(points_per_trajectory)
        self.max_failures = int(budget if max_failures is None else max_failures)
        self.simulation = simulation or StrategySimulation()
        self.progress, self.logger_name = progress, logger
        self.callbacks = list(callbacks)
        for callback in self.callbacks:
            if not callable(getattr(callback, "on_iteration_end", None)):
                raise ConfigError(f"callbacks: {callback!r} has no on_iteration_end(state) (a LoopCallback)")
        self.seed = int(seed)
        if point_spacing not in ("uniform", "control"):
            raise ConfigError(f"point_spacing must be 'uniform' or 'control', got {point_spacing!r}")
        self.point_spacing = point_spacing
        if threads is not None and int(threads) < 1:
            raise ConfigError(f"threads must be at least 1 or None, got {threads}")
        self.threads = None if threads is None else int(threads)
        self.dir = RunDirectory(run_dir)
        self.handover = None if handover is None else Handover.from_dict(handover)
        _check_problem(self.system, self.problem)
        _check_simulation(self.simulation)
        if self.handover is not None:  # against the system now, not first in a later evaluation
            self.handover.check(self.system, self.problem.x_goal, self.problem.u_goal)
        self.fingerprint = self._fingerprint(fingerprint)
        self._legacy_fingerprint = self._fingerprint(fingerprint, legacy=True)
        self.run_files: dict[str, bytes] = {}  # further files (e.g. config.yaml) written at the same point

    def run_info(self) -> RunInfo:
        """The record of this run (what ``run.json`` holds)."""
        return RunInfo.of_run(self.system, self.problem, self.fingerprint, solver=self.solver_settings,
                              approximator=self.approximator,
                              strategies=list(getattr(self.strategy, "strategies", [self.strategy])),
                              data_filter=self.data_filter, points_per_trajectory=self.points,
                              handover=self.handover)

    # --- identity of a run -------------------------------------------------------------
    def _fingerprint(self, extra: dict | None, legacy: bool = False) -> str:
        """Hash of what determines the run's data; resuming with other settings is refused.

        The budget is not part of it: a finished run can be continued with a larger one.  Strategies
        enter by class path and settings (:meth:`Strategy.spec`; a setting that is not plain data is an
        :class:`~torchtraj.errors.UnfaithfulConfigError`), the system by its checked config.
        ``legacy=True``: strategies by ``repr``, as torchtraj 0.2.0 and earlier hashed them (a repr with
        an object address made every resume refuse); run directories they wrote resume under it
        (:meth:`_check_existing`)."""
        strategies = getattr(self.strategy, "strategies", self.strategy)
        data = {
            "system": [system_name(self.system), checked_config(self.system)], "problem": self.problem.to_dict(),
            "solver": self.solver_settings.to_dict(), "points": self.points, "spacing": self.point_spacing,
            "approximator": [type(self.approximator).__name__, getattr(self.approximator, "config", dict)()],
            "strategy": repr(strategies) if legacy else plain(strategies, "strategy"),
            "filter": repr(self.data_filter), "seed": self.seed, "extra": extra or {},
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]

    # --- pieces ------------------------------------------------------------------------
    def _context(self) -> StrategyContext:
        return StrategyContext(
            x0=self.problem.x_start, state_box=self.problem.state_box, approximator=self.approximator,
            x_goal=self.problem.x_goal,
            flow=make_flow(self.system, self.simulation),
            rollout=make_rollout(self.system, self.approximator, self.problem.control_box, self.simulation),
            seed=self.seed,
        )

    def _make_logger(self):
        logger = make_logger(self.logger_name, self.dir.root)
        if logger is not None:
            hparams = {**self.run_info().to_dict(), "budget": self.budget, "max_failures": self.max_failures,
                       "seed": self.seed, "point_spacing": self.point_spacing, "fingerprint": self.fingerprint}
            for callback in self.callbacks:
                hparams.update(getattr(callback, "hparams", dict)())
            with warnings.catch_warnings():  # a resumed run appends to its own log directory
                warnings.filterwarnings("ignore", message=".*exists and is not empty.*")
                logger.log_hyperparams(json.loads(json.dumps(hparams, default=str)))
        return logger

    def _check_existing(self) -> dict | None:
        """Read-only checks of the run directory; returns the verified checkpoint (None if new)."""
        state = self.dir.load_checkpoint()
        stored = state["fingerprint"] if state is not None else None
        manifest = self.dir.read_store_manifest() if state is None else None
        if manifest is not None:  # at most killed in its first iteration
            stored, keys = manifest
            later = [k for k in keys if k != "attempt_0000"] + [p.name for p in self.dir.approximator_files()
                                                                 if p.name != "attempt_0000.pt"]
            if later:
                raise StoreError(f"{self.dir.checkpoint} is missing but the run has gone past its first iteration "
                                 f"({', '.join(later[:3])}, ...): restore checkpoint.pt from a backup or start a "
                                 "new run directory")
        if stored is not None and stored not in (self.fingerprint, self._legacy_fingerprint):
            raise ConfigError(f"{self.dir.root} holds a run with other settings (fingerprint "
                              f"{stored} != {self.fingerprint}); use another run_dir")
        if stored is not None and stored != self.fingerprint:  # written by torchtraj <= 0.2.0, same settings
            log.info("%s: fingerprinted by strategy repr (torchtraj <= 0.2.0); it continues under %s",
                     self.dir.root, stored)
            self.fingerprint = stored  # checkpoint, store manifest and run.json keep the one they hold
        return state

    def _load_state(self) -> dict:
        state = self._check_existing()
        if state is None:
            first = Candidate(self.problem.x_start.copy(), self.problem.x_start.copy(), "initial")
            return {"attempt": 0, "successes": 0, "failures": 0, "candidate": first.to_dict(), "records": [],
                    "fingerprint": self.fingerprint, "files": {}}
        rebuild = self.dir.verify_approximators(state.get("files", {}), state["attempt"])
        self.strategy.load_state_dict(state["strategy"])
        if state.get("approximator_state") is not None:
            self.approximator.load_state_dict(state["approximator_state"])
        for rel in rebuild:  # approximator.pt: the checkpoint holds exactly what it must contain
            log.info("%s was written by an interrupted iteration (or damaged); rewriting it from checkpoint.pt", rel)
            state["files"][rel] = self.dir.save_approximator(self.approximator, self.dir.root / rel)
        _set_rng_state(state["rng"])
        log.info("resuming %s at attempt %d (%d successful trajectories)", self.dir.root, state["attempt"],
                 state["successes"])
        return state

    # --- the loop ----------------------------------------------------------------------
    def run(self) -> LoopResult:
        """Run (or resume) until ``budget`` successful trajectories; returns a :class:`LoopResult`.

        Raises :class:`ConfigError` if the directory holds a run with other settings,
        :class:`StoreError` if a stored file fails its checksum, :class:`LockedError` if
        another process writes the directory (all before anything is written) and
        :class:`NoSuccessError` if the run ends without a successful trajectory."""
        self._check_existing()  # refuse before the lock file (or anything else) is written
        with self.dir.lock, pinned_threads(self.threads):
            self.dir.remove_stray_tmp()
            state = self._load_state()
            store = TrajectoryStore(self.dir.trajectories, provenance={"fingerprint": self.fingerprint})
            trajectories = {key: store.read(key) for key in store.keys()}  # verifies every checksum
            info = self.run_info()
            if self.dir.info.is_file():  # a resume keeps where the run came from and adds itself
                info = info.resumed_from(self.dir.read_info())
            self.dir.write_info(info)  # with its checksum, once the directory is checked
            for name, data in self.run_files.items():
                atomic_write_bytes(self.dir.root / name, data)
            result = self._iterate(state, store, trajectories)
        if result.successes == 0:
            raise NoSuccessError(f"{self.dir.root}: no successful trajectory in {result.attempts} attempt(s) "
                                 f"({result.stopped_because}); see {self.dir.log} for the solver status of each",
                                 result)
        return result

    def _iterate(self, state: dict, store: TrajectoryStore, trajectories: dict) -> LoopResult:
        solver = self.solver_settings.build(self.system, self.problem)
        ctx = self._context()
        logger = self._make_logger()
        bar = tqdm(total=self.budget, initial=state["successes"], desc="trajectories", disable=not self.progress,
                   dynamic_ncols=True)
        stopped = "budget reached"
        try:
            while state["successes"] < self.budget:
                if state["failures"] > self.max_failures:
                    stopped = f"more than {self.max_failures} failed solves"
                    break
                if state["candidate"] is None:
                    stopped = "no candidate start states left"
                    break
                record = self._iteration(state, Candidate.from_dict(state["candidate"]), solver, store,
                                         trajectories, ctx)
                self._call_back(record, last=state["successes"] >= self.budget)
                state["records"].append(record)
                self._save(state)
                if logger is not None:
                    logger.log_metrics({k: v for k, v in record.items() if isinstance(v, (int, float))},
                                       step=record["attempt"])
                    logger.save()
                bar.update(int(record["success"]))
                bar.set_postfix(strategy=record["strategy"], points=record["n_train"], refresh=False)
                log.info("attempt %d [%s] %s: %s", record["attempt"], record["strategy"], record["status"],
                         record["filter"])
        finally:
            bar.close()
            if logger is not None:
                logger.finalize("success")
        self.dir.write_log(state["records"])  # also repairs a log a kill left one record behind
        return LoopResult(self.dir.root, state["successes"], state["attempt"], state["records"], stopped)

    def _call_back(self, record: dict, last: bool) -> None:
        """Every callback's numbers into ``record``, each with the random-number state restored after it."""
        for callback in self.callbacks:
            state = IterationEnd(attempt=record["attempt"], last=last, record=dict(record),
                                 approximator=self.approximator, system=self.system, problem=self.problem,
                                 handover=self.handover, run_dir=self.dir.root)
            rng = _rng_state()
            try:
                with torch.random.fork_rng(devices=[]):
                    metrics = callback.on_iteration_end(state)
            finally:
                _set_rng_state(rng)
            record.update(metrics or {})

    def _iteration(self, state: dict, candidate: Candidate, solver, store, trajectories, ctx) -> dict:
        attempt = state["attempt"]
        key = f"attempt_{attempt:04d}"
        t0 = time.perf_counter()
        if key in store:  # solved before an interruption: never solve (or store) twice
            traj = store.read(key)
        else:
            traj = solver.solve(candidate.x, warm_start=nearest(trajectories, candidate.x))
            store.write(key, traj, meta={"attempt": attempt, "strategy": candidate.strategy,
                                         "correction": candidate.correction})
        trajectories[key] = traj
        t_solve = time.perf_counter() - t0
        record = {"attempt": attempt, "strategy": candidate.strategy, "correction": candidate.correction,
                  "x_start": json.dumps([round(float(v), 12) for v in candidate.x]), "status": traj.status,
                  "success": int(traj.success), "solve_time": t_solve, "ipopt_iterations": traj.iterations,
                  "cost": traj.cost, "final_time": traj.final_time, "offered": 0, "kept": 0,
                  "filter": "no data (failed solve)", "fit_loss": float("nan"), "fit_time": 0.0}
        t1 = time.perf_counter()
        if traj.success:
            _, x, u = traj.sample(self.points, self.point_spacing)
            update = self.approximator.add_data(torch.as_tensor(x), torch.as_tensor(u), self.data_filter)
            record.update(offered=update.filter.n_offered, kept=update.filter.n_kept, filter=update.filter.summary(),
                          fit_loss=float(update.fit.loss))
            if getattr(self.approximator, "fit_history", None):  # a neural approximator's epoch losses
                self.dir.write_fit_history(attempt, self.approximator.fit_history)
            state["successes"] += 1
        else:
            state["failures"] += 1
            log.warning("attempt %d from %s failed: %s", attempt, candidate.x.round(4).tolist(), traj.status)
        t2 = time.perf_counter()
        added = self.strategy.observe(traj, ctx) if traj.success else 0
        nxt = self.strategy.propose(ctx)
        t3 = time.perf_counter()
        state["candidate"] = None if nxt is None else nxt.to_dict()
        state["attempt"] = attempt + 1
        record.update(fit_time=t2 - t1, strategy_time=t3 - t2, candidates_added=added, n_train=self.n_train,
                      pool_size=len(self.strategy), successes=state["successes"])
        return record

    @property
    def n_train(self) -> int:
        return int(getattr(self.approximator, "n_train", 0) or 0)

    def _save(self, state: dict) -> None:
        t0 = time.perf_counter()
        attempt = state["attempt"] - 1
        if getattr(self.approximator, "is_fitted", False):
            approx_state = self.approximator.state_dict()
            for path in (self.dir.approximator_at(attempt), self.dir.latest_approximator):
                state["files"][self.dir.relative(path)] = self.dir.save_approximator(self.approximator, path)
            state["approximator_state"] = approx_state  # the checkpoint alone suffices to resume
        state["strategy"] = self.strategy.state_dict()
        state["rng"] = _rng_state()
        state["records"][-1]["bookkeeping_time"] = time.perf_counter() - t0
        self.dir.save_checkpoint(state)  # the commit point of the iteration
        self.dir.write_log(state["records"])


#: the most data points a trajectory may give (a run's training set holds budget times as many)
MAX_POINTS_PER_TRAJECTORY = 10_000


def _check_count(name: str, value, minimum: int, maximum: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{name} must be an integer of at least {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{name} must be an integer in [{minimum}, {maximum}], got {value!r}")


def _check_problem(system: ControlSystem, problem: PointToPointProblem) -> None:
    """Dimensions against the system (boxes first), then a finite start inside the state box."""
    for name, box, n in (("state_box", problem.state_box, system.n_x), ("control_box", problem.control_box,
                                                                       system.n_u)):
        if box.dim != n:
            raise ShapeError(f"problem.{name} has {box.dim} dimension(s) but {system_name(system)} has "
                             f"{'n_x' if name == 'state_box' else 'n_u'}={n}")
    if not np.all(np.isfinite(problem.x_start)):
        raise ConfigError(f"problem.x_start must be finite, got {problem.x_start.tolist()}")
    if not problem.state_box.contains(problem.x_start):
        outside = np.flatnonzero((problem.x_start < problem.state_box.lower)
                                 | (problem.x_start > problem.state_box.upper)).tolist()
        raise OutOfBoundsError(f"problem.x_start {problem.x_start.tolist()} lies outside the state box in "
                               f"component(s) {outside}")
    fixed = problem.goal_fixed
    goal, lo, hi = problem.x_goal[fixed], problem.state_box.lower[fixed], problem.state_box.upper[fixed]
    if not np.all(np.isfinite(goal)) or np.any(goal < lo) or np.any(goal > hi):
        raise OutOfBoundsError(f"problem.x_goal {problem.x_goal.tolist()} must be finite and inside the state box "
                               "(NaN marks a free component)")


def _check_simulation(sim: StrategySimulation) -> None:
    sim.check()  # again: the settings may have been changed since they were built
