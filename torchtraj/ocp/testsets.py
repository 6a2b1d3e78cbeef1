"""The paper's test sets (``docs/method.md``): seeded start states, solved into a store.

- ``distance_groups``: ``n_per_group`` starts at each Euclidean distance 0.05, 0.1, ..., 0.3
  from ``x_0`` (uniform random directions in the full state space; a start outside the
  state box is redrawn), 300 in the paper;
- ``previous_work``: ``n_total`` starts at distances uniform in [0.1, 0.3] (200 in the paper).

Keys are ``<name>-<index:04d>``; each entry's manifest metadata holds the start, its
distance and group.  Generation is resumable: keys already in the store are skipped.
The settings are checked before the output directory is touched; while generating, the
directory is locked (one writer) and a kill at any point loses nothing that was stored
(see :class:`~torchtraj.ocp.store.TrajectoryStore`).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from torchtraj.box import Box
from torchtraj.dirlock import DirectoryLock
from torchtraj.errors import ConfigError, NoSuccessError
from torchtraj.io import remove_stray_tmp
from torchtraj.ocp.collocation import MAX_INTERVALS, SolverSpec
from torchtraj.ocp.ipopt import check_ipopt_options
from torchtraj.ocp.parallel import solve_many
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.parallel import ExecutorSpec
from torchtraj.systems import ControlSystem, as_system, checked_config, system_name

TESTSETS = ("distance_groups", "previous_work")
DISTANCES = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)


def sample_starts(center: np.ndarray, distances: np.ndarray, box: Box, rng: np.random.Generator,
                  max_draws: int = 10_000) -> np.ndarray:
    """Starts ``(B, n)`` at ``distances (B,)`` from ``center (n,)`` in uniform random directions,
    each redrawn until it lies in ``box``."""
    out = np.empty((len(distances), center.shape[0]))
    for i, dist in enumerate(distances):
        for _ in range(max_draws):
            direction = rng.standard_normal(center.shape[0])
            x = center + dist * direction / np.linalg.norm(direction)
            if box.contains(x):
                out[i] = x
                break
        else:
            raise ConfigError(f"no start at distance {dist} inside the state box after {max_draws} draws")
    return out


def starts_for_testset(name: str, center, box: Box, n_per_group: int = 50, n_total: int = 200,
                   seed: int = 0, distances=DISTANCES) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Start states ``(B, n)``, their distances ``(B,)`` and group labels of test set ``name``."""
    rng = np.random.default_rng(seed)
    center = np.asarray(center, dtype=np.float64)
    if name == "distance_groups":
        dist = np.repeat(np.asarray(distances, dtype=np.float64), int(n_per_group))
        groups = [f"d{d:g}" for d in dist]
    elif name == "previous_work":
        dist = rng.uniform(0.1, 0.3, size=int(n_total))
        groups = ["uniform_0.1_0.3"] * int(n_total)
    else:
        raise ConfigError(f"unknown test-set design {name!r}; choose one of {list(TESTSETS)}")
    return sample_starts(center, dist, box, rng), dist, groups


def generate_testset(
    name: str = "distance_groups",
    out: Path = Path("data/cache/testsets/distance_groups"),
    n_per_group: int = 50,
    n_total: int = 200,
    seed: int = 0,
    system: ControlSystem | str = "manutec_r3",
    system_config: dict | None = None,
    method: str = "hermite_simpson",
    intervals: int = 50,
    degree: int = 3,
    ipopt_options: dict | None = None,
    executor: ExecutorSpec = "process",
    workers: int | None = None,
    progress: bool = True,
    design: str | None = None,
) -> TrajectoryStore:
    """Solve test set ``name`` into the store at ``out``; keys already stored are skipped.

    Failed solves are stored too (``success=False`` with the reason), so a rerun does
    not repeat them; the evaluator filters on ``success``.  Returns the store.

    Args:
        name: the set's name (the prefix of its keys); also its design unless ``design`` is given.
        design: how the starts are drawn: ``distance_groups`` (starts at distances 0.05, ..., 0.3
            from the problem's start) or ``previous_work`` (starts drawn as in the previous work);
            default: ``name``.  A report set is the same design under another name and seed.
        out: the trajectory-store directory.
        n_per_group: starts per distance group (``distance_groups``).
        n_total: number of starts (``previous_work``).
        seed: seed of the start states' draw.
        system: a system instance, an alias (``manutec_r3``) or a class path (``mypkg.MyArm``,
            importable in the worker processes too).
        system_config: the system's constructor arguments.
        method: the transcription: ``trapezoidal``, ``hermite_simpson`` or ``radau``.
        intervals: collocation intervals.
        degree: collocation degree (``radau``).
        ipopt_options: options passed to IPOPT.
        executor: how solves run side by side: ``serial``, ``process`` or ``ray`` (or class_path/init_args).
        workers: worker processes (default: one per CPU).
        progress: show a progress bar.
    """
    for label, value, minimum in (("n_per_group", n_per_group, 1), ("n_total", n_total, 1),
                                  ("intervals", intervals, 1), ("degree", degree, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            raise ConfigError(f"{label} must be an integer of at least {minimum}, got {value!r}")
    if intervals > MAX_INTERVALS:
        raise ConfigError(f"intervals must be an integer in [1, {MAX_INTERVALS}], got {intervals!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers must be a positive integer or None, got {workers!r}")
    check_ipopt_options(ipopt_options)  # by IPOPT itself, before the store is written (the value stays as given)
    model = as_system(system, **dict(system_config or {}))
    # a named system keeps the arguments as given (the provenance of existing stores stays the same)
    config = checked_config(model) if isinstance(system, ControlSystem) else dict(system_config or {})
    spec = SolverSpec(system=system if isinstance(system, str) else system_name(model), system_config=config,
                      method=method,
                      intervals=intervals, degree=degree, ipopt_options=ipopt_options)
    problem = model.point_to_point()
    spec.problem = problem.to_dict()
    design = name if design is None else design
    starts, dist, groups = starts_for_testset(design, problem.x_start, problem.state_box, n_per_group,
                                              n_total, seed)
    provenance = {"testset": name, "seed": seed,
                  "n_per_group": n_per_group if design == "distance_groups" else None,
                  "n_total": n_total if design == "previous_work" else None, "solver": spec.to_dict()}
    if design != name:
        provenance["design"] = design
    with DirectoryLock(out):
        remove_stray_tmp(out)
        store = TrajectoryStore(out, provenance=provenance)
        _solve_missing(store, spec, name, starts, dist, groups, executor, workers, progress)
    statuses = [store.status(key) for key in store.keys()]
    if not any(ok for ok, _ in statuses):
        common = Counter(status for _, status in statuses).most_common(1)
        raise NoSuccessError(f"{out}: none of the {len(statuses)} solves of test set {name!r} succeeded (most "
                             f"often: {common[0][0] if common else 'no solve'}); the failed solves are stored, so "
                             "check the problem and solver settings")
    return store


def _solve_missing(store: TrajectoryStore, spec: SolverSpec, name: str, starts: np.ndarray, dist: np.ndarray,
                   groups: list[str], executor: ExecutorSpec, workers: int | None, progress: bool) -> None:
    keys = [f"{name}-{i:04d}" for i in range(len(starts))]
    todo = [i for i, key in enumerate(keys) if key not in store]
    if not todo:
        return

    def save(j: int, traj) -> None:
        i = todo[j]
        store.write(keys[i], traj, meta={"index": i, "distance": float(dist[i]), "group": groups[i],
                                         "x_start": starts[i].tolist()})

    solve_many(spec, starts[todo], executor=executor, workers=workers, progress=progress, on_result=save,
               desc=f"{name} ({len(keys) - len(todo)} cached)")
