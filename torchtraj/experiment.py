"""The composition root: torchtraj's stages as plain functions over typed objects.

    from torchtraj import experiment
    store = experiment.make_testset(system, "data/testsets/mine", n_per_group=5)
    result = experiment.fit(system, ExactGP(), [AdjointStrategy(), HaltonStrategy()], "runs/mine", budget=20)
    summary = experiment.evaluate_run("runs/mine", store.root, "runs/mine/evaluation", handover=True)

The ``torchtraj`` command (:mod:`torchtraj.cli`) and the study (:mod:`torchtraj.study.sweep`) are
thin shells over these functions: the command parses a config into the objects, the study turns
its config files into the same objects with :func:`load_fit_config` and calls :func:`fit_config`.
Every run directory gets its ``run.json`` from :class:`~torchtraj.learning.LearningLoop`, whoever
started it.
"""

from __future__ import annotations

import copy
import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from approximators import Approximator, DataFilter
from torchtraj.errors import ConfigError
from torchtraj.learning.loop import LearningLoop, LoopResult
from torchtraj.learning.progress import ValidationSettings
from torchtraj.learning.settings import HermiteSimpson, StrategySimulation, Transcription
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.parallel import ExecutorSpec
from torchtraj.problem import PointToPointProblem
from torchtraj.simulation import Policy
from torchtraj.simulation.handover import Handover
from torchtraj.strategies import Strategy
from torchtraj.strict_yaml import read_yaml
from torchtraj.systems import ControlSystem, as_system
from torchtraj.validation import import_subclass

__all__ = ["FitConfig", "evaluate_run", "fit", "fit_config", "fit_settings", "load_fit_config", "make_testset"]


def resolve_problem(system: ControlSystem, problem: PointToPointProblem | dict | None) -> PointToPointProblem:
    """``problem`` as given, the system's default problem with the overrides of a dict, or the default."""
    base = system.point_to_point()
    if problem is None:
        return base
    if isinstance(problem, PointToPointProblem):
        return problem
    return PointToPointProblem.from_dict(dict(problem), base=base) if problem else base


def fit(
    system: ControlSystem | str | dict,
    approximator: Approximator,
    strategies: list[Strategy],
    run_dir: str | Path,
    *,
    problem: PointToPointProblem | dict | None = None,
    solver: Transcription | None = None,
    data_filter: DataFilter | None = None,
    budget: int = 30,
    points_per_trajectory: int = 40,
    point_spacing: str = "uniform",
    max_failures: int | None = None,
    simulation: StrategySimulation | None = None,
    handover: Handover | dict | str | None = None,
    validation: ValidationSettings | dict | None = None,
    progress: bool = True,
    logger: str | dict | None = "csv",
    seed: int = 0,
    threads: int | None = 1,
    config_text: str | None = None,
) -> LoopResult:
    """Run (or resume) the learning loop of the paper's Fig. 1 into ``run_dir``.

    Args:
        system: the control system (an instance, an alias, a class path or ``{class_path, init_args}``).
        approximator: the approximator to train (``approximators.ExactGP``, ``MCDropoutMLP``, ...).
        strategies: start-state strategies, taking turns in this order.
        run_dir: the run directory (``run.json``, trajectories, approximators, checkpoint, log).
        problem: a problem, or overrides of the system's default problem (keys of ``PointToPointProblem``).
        solver: the transcription (default :class:`HermiteSimpson`).
        data_filter: training-data filter (default: the approximator's own).
        budget: number of successful trajectories.
        points_per_trajectory: data points per trajectory.
        point_spacing: ``"uniform"`` in time (the paper) or ``"control"`` (denser where the control changes).
        max_failures: failed solves tolerated before stopping (default: ``budget``).
        simulation: integrator settings of the simulation and sensitivity strategies.
        handover: hand-over settings recorded for evaluation and ``load_policy`` (a dict or a YAML file).
        validation: evaluate the current policy on a few test starts every ``every`` attempts (a
            :class:`~torchtraj.learning.progress.ValidationSettings` or its dict; off by default).
        progress: a progress bar.
        logger: the run's Lightning logger: ``"csv"``, ``"tensorboard"``, ``"none"`` or a
            ``{class_path, init_args}`` mapping of any Lightning logger (``MLFlowLogger``, ...).
        seed: the run's seed, used by strategies that draw random numbers (scrambled Halton, ...).
        threads: torch / BLAS threads of the run (default 1: the same data whatever the machine).
        config_text: the resolved configuration, written as ``config.yaml`` once the run directory
            is checked and locked (a refused run changes nothing on disk).
    """
    if approximator is None:
        raise ConfigError("fit needs an approximator: set model.class_path (e.g. approximators.ExactGP)")
    if system is None:
        raise ConfigError("fit needs a system: set system.class_path (e.g. torchtraj.systems.ManutecR3)")
    if not strategies:
        raise ConfigError("fit needs at least one entry in strategies")
    if run_dir is None or not str(run_dir).strip():
        raise ConfigError(f"run_dir must name a directory, got {run_dir!r} (an empty path is the working directory)")
    system = as_system(system)
    problem = resolve_problem(system, problem)
    # what only the machine or the disk can tell, checked before the run directory is touched too
    approximator.check_environment()
    from torchtraj.evaluation.progress import ValidationCallback  # not at import: the evaluation loads matplotlib

    validation = ValidationCallback.for_run(validation, system, problem)  # the test set checked now
    loop = LearningLoop(system, approximator, list(strategies), run_dir, problem=problem,
                        solver=solver or HermiteSimpson(), data_filter=data_filter, budget=budget,
                        points_per_trajectory=points_per_trajectory, max_failures=max_failures,
                        simulation=simulation, progress=progress, logger=logger,
                        handover=None if handover is None else Handover.from_dict(handover),
                        seed=seed, threads=threads, point_spacing=point_spacing,
                        callbacks=[] if validation is None else [validation])
    if config_text is not None:
        loop.run_files = {"config.yaml": config_text.encode()}
    return loop.run()


def make_testset(
    system: ControlSystem | str | dict = "manutec_r3",
    out: str | Path = Path("data/cache/testsets/distance_groups"),
    name: str = "distance_groups",
    *,
    design: str | None = None,
    n_per_group: int = 50,
    n_total: int = 200,
    seed: int = 0,
    system_config: dict | None = None,
    solver: Transcription | None = None,
    executor: ExecutorSpec = "process",
    workers: int | None = None,
    progress: bool = True,
    **transcription,
) -> TrajectoryStore:
    """Solve one of the paper's test sets (``distance_groups`` or ``previous_work``) for ``system``
    into the trajectory store at ``out`` (resumable; ``torchtraj testset`` is this function).

    The worker processes rebuild the system from its name or class path, so a system of the user's
    module must be importable there (``PYTHONPATH``).  The store records the system as given: an
    instance (or ``{class_path, init_args}``) by its class path and ``config()``, a name by that
    name and ``system_config``; a store made with other settings is refused, not mixed.

    Args:
        system: the control system: an instance, ``{class_path, init_args}``, an alias
            (``manutec_r3``) or a class path (``mypkg.MyArm``, importable in the worker processes too).
        out: the trajectory-store directory.
        name: the set's name (the prefix of its keys); also its design unless ``design`` is given.
        design: how the starts are drawn: ``distance_groups`` (starts at distances 0.05, ..., 0.3
            from the problem's start) or ``previous_work`` (starts drawn as in the previous work);
            default: ``name``.  A report set is the same design under another name and seed.
        n_per_group: starts per distance group (``distance_groups``).
        n_total: number of starts (``previous_work``).
        seed: seed of the start states' draw.
        system_config: constructor arguments of a system given by name.
        solver: the transcription (``torchtraj.learning.HermiteSimpson``, ``Trapezoidal``, ``Radau``;
            default ``HermiteSimpson()``); or give it as ``method``, ``intervals``, ``degree`` and
            ``ipopt_options``, as the test-set configs do.
        executor: how solves run side by side: ``serial``, ``process`` or ``ray`` (or class_path/init_args).
        workers: worker processes (default: one per CPU).
        progress: show a progress bar.
        transcription: the transcription as test-set configs spell it (``method``, ``intervals``,
            ``degree``, ``ipopt_options`` of :func:`torchtraj.ocp.testsets.generate_testset`), instead of ``solver``.
    """
    from torchtraj.ocp.testsets import generate_testset

    if solver is not None:
        if transcription:
            raise ConfigError(f"the transcription is given twice: as solver and as {sorted(transcription)}; "
                              "give one of them")
        transcription = dict(method=solver.method, intervals=solver.intervals, degree=solver.degree,
                             ipopt_options=solver.ipopt_options or None)
    if isinstance(system, dict):  # class_path/init_args: recorded as an instance is
        system = as_system(system, **dict(system_config or {}))
        system_config = None
    return generate_testset(name=name, out=Path(out), design=design, n_per_group=n_per_group, n_total=n_total,
                            seed=seed, system=system, system_config=system_config, executor=executor,
                            workers=workers, progress=progress, **transcription)


def evaluate_run(policy: str | Policy, testset: Path | str, out_dir: Path | str = Path("evaluation"),
                 **settings) -> dict:
    """Evaluate ``policy`` on the stored ``testset`` and write the table, the summary and the
    figures to ``out_dir`` (``torchtraj evaluate`` is this function); returns the summary.

    Args:
        policy: a run directory (its system, problem and hand-over come from ``run.json``; pick an
            earlier approximator with ``attempt`` or ``budget``), an entry point
            ``package.module:name`` (a Policy, an approximator with ``predict_mean``, a trained
            policy or a factory of one, with ``system``) or a Policy.
        testset: a trajectory-store directory (e.g. from ``torchtraj testset``).
        out_dir: where ``per_trajectory.csv``, ``summary.json`` and the figures go.
        settings: the evaluation's settings (those of :func:`torchtraj.evaluation.evaluate`:
            ``handover``, ``system``, ``limit``, ``rtol``, ...).
    """
    from torchtraj.evaluation import evaluate

    return evaluate(policy, testset, out_dir, **settings)


def export_run(policy, out, overwrite: bool = False, *, attempt: int | None = None,
               budget: int | None = None, fused: bool = False) -> Path:
    """Export the policy of the run directory ``policy`` (after ``attempt`` or ``budget``, default its
    last) to the torch-only file ``out`` (:func:`torchtraj.export.export_policy`; ``fused``: the RBF
    exact GP's law in seven operations); returns the path.

    An :class:`~torchtraj.errors.ExportError` for a run without a trained approximator, an
    unbounded control box or an existing ``out`` without ``overwrite``."""
    from torchtraj.errors import ExportError, StoreError
    from torchtraj.export import export_policy
    from torchtraj.policy import load_policy
    from torchtraj.run import RunDirectory

    run = RunDirectory(policy)
    if Path(out).exists() and not overwrite:
        raise ExportError(f"{out} exists; pass --overwrite to replace it")
    if not run.info.is_file():
        raise ExportError(f"{run.root} is not a torchtraj run directory (no {run.info.name})")
    if attempt is None and budget is None and not run.latest_approximator.is_file():
        raise ExportError(f"{run.root} has no trained approximator ({run.latest_approximator.name} missing): "
                          "the run stopped before its first fit; continue it with torchtraj fit")
    try:
        trained = load_policy(run.root, attempt, budget=budget)
    except StoreError as exc:
        raise ExportError(f"{run.root}: no trained approximator to export ({exc})") from exc
    return export_policy(trained, out, overwrite, source=str(run.root), fused=fused)


# --- configs: the objects of a fit config, without the command line ------------------------
def fit_settings(
    system: ControlSystem | None = None,
    problem: dict | None = None,
    solver: Transcription | None = None,
    strategies: list[Strategy] | None = None,
    data_filter: DataFilter | None = None,
    budget: int = 30,
    points_per_trajectory: int = 40,
    point_spacing: Literal["uniform", "control"] = "uniform",
    max_failures: int | None = None,
    simulation: StrategySimulation | None = None,
    handover: Handover | str | None = None,
    validation: ValidationSettings | None = None,
) -> dict:
    """The settings of a fit config besides ``model``, ``run`` and ``seed_everything`` (the schema
    :func:`load_fit_config` and ``torchtraj fit`` parse; the arguments of :func:`fit`).

    Args:
        system: the control system (``class_path``: ``torchtraj.systems.ManutecR3``, ...).
        problem: overrides of the system's default point-to-point problem (keys of ``PointToPointProblem``).
        solver: the transcription (``torchtraj.learning.HermiteSimpson``, ``Trapezoidal``, ``Radau``).
        strategies: start-state strategies, taking turns in this order.
        data_filter: training-data filter (default: the approximator's own).
        budget: number of successful trajectories.
        points_per_trajectory: data points per trajectory.
        point_spacing: ``uniform`` in time (the paper) or ``control`` (denser where the control changes).
        max_failures: failed solves tolerated before stopping (default: ``budget``).
        simulation: integrator settings of the simulation and sensitivity strategies.
        handover: the hand-over settings evaluations of this run use (a mapping or a YAML file,
            e.g. ``configs/handover/manutec_r3_paper.yaml``; default: scaled to the system).
        validation: evaluate the current policy every ``every`` attempts on the first ``limit``
            starts of ``testset`` and log the success rate (off by default).
    """
    return dict(system=system, problem=problem, solver=solver, strategies=strategies, data_filter=data_filter,
                budget=budget, points_per_trajectory=points_per_trajectory, point_spacing=point_spacing,
                max_failures=max_failures, simulation=simulation, handover=handover, validation=validation)


@dataclass
class FitConfig:
    """The instantiated objects of a fit config, and the resolved config (``text``, YAML)."""

    approximator: Approximator
    settings: dict
    seed: int | None
    run: dict = field(default_factory=dict)
    text: str = ""


def _fit_parser():
    from jsonargparse import ArgumentParser

    parser = ArgumentParser(exit_on_error=False)
    parser.add_argument("--seed_everything", type=int | bool | None, default=0)
    parser.add_argument("--run", type=dict, default={})
    parser.add_subclass_arguments(Approximator, "model", required=False, fail_untyped=False)
    parser.add_function_arguments(fit_settings, as_group=False)
    return parser


def _merge(base: dict, overlay: dict) -> dict:
    """``overlay`` on ``base``: mappings merge key by key, anything else (lists too) is replaced."""
    out = copy.deepcopy(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and "class_path" not in value:
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _dotted(overrides: dict) -> dict:
    """``{"model.init_args.max_iter": 5}`` -> ``{"model": {"init_args": {"max_iter": 5}}}``."""
    out: dict = {}
    for key, value in overrides.items():
        node = out
        *parents, last = str(key).split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return out


def _resolve_handover(data: dict, base: Path | None) -> dict:
    """``data`` with a hand-over settings file it names replaced by the settings it holds (looked up
    next to the config, in the working directory, among the shipped configs), so the resolved config
    replays from any directory."""
    ref = data.get("handover")
    if not isinstance(ref, (str, Path)):
        return data
    from torchtraj.configfiles import resolve_reference
    from torchtraj.simulation.handover import read_settings_file

    found = resolve_reference(ref, [base] if base is not None else [])
    if found is None:
        raise ConfigError(f"handover: {ref} does not exist (looked next to the config, in the working directory "
                          "and among the configs shipped with torchtraj)")
    return {**data, "handover": read_settings_file(found)}


def _accepts_seed(class_path: str) -> bool:
    klass = import_subclass(class_path, Approximator, ConfigError)
    return "seed" in inspect.signature(klass.__init__).parameters


def load_fit_config(configs: list[str | Path | dict], overrides: dict | None = None,
                    seed: int | None = None) -> FitConfig:
    """Instantiate the objects of fit configs (files or dicts, later ones overriding earlier ones,
    lists replaced whole) with ``overrides`` (dotted keys allowed: ``{"budget": 2}``).

    ``seed`` replaces ``seed_everything`` and reaches the approximator's own ``seed`` where its class
    takes one.  The global RNGs are seeded (Lightning's ``seed_everything``) before the objects are built.
    """
    merged: dict = {}
    for config in configs:
        data = config if isinstance(config, dict) else read_yaml(config, "fit config")
        if not isinstance(data, dict):
            raise ConfigError(f"{config}: a fit config is a mapping")
        data = _resolve_handover(data, None if isinstance(config, dict) else Path(config).parent)
        if "trainer" in data:  # the run group's name before 0.2.0
            import warnings

            warnings.warn(f"{config if not isinstance(config, dict) else 'a fit config'}: the `trainer:` section is "
                          "now called `run:`; rename it", FutureWarning, stacklevel=2)
            data = {**data, "run": _merge(data.get("run") or {}, data["trainer"] or {})}
            del data["trainer"]
        merged = _merge(merged, data)
    merged = _merge(merged, _dotted(dict(overrides or {})))
    if seed is not None:
        merged["seed_everything"] = int(seed)
    parser = _fit_parser()
    try:
        cfg = parser.parse_object(merged)
    except Exception as exc:  # noqa: BLE001 - jsonargparse reports bad configs in several exception types
        raise ConfigError(f"invalid fit config {[str(c) for c in configs if not isinstance(c, dict)]}: {exc}") \
            from exc
    if cfg.model is None:
        raise ConfigError("the fit config has no model (the approximator's class_path)")
    if seed is not None and _accepts_seed(cfg.model.class_path):
        cfg.model.init_args.seed = int(seed)
    text = parser.dump(cfg, skip_none=False)
    chosen = cfg.seed_everything
    if chosen is not None and chosen is not False:
        from lightning.fabric.utilities.seed import seed_everything

        seed_everything(int(chosen), verbose=False)
    init = parser.instantiate_classes(cfg)
    settings = {k: init[k] for k in inspect.signature(fit_settings).parameters}
    return FitConfig(approximator=init.model, settings=settings,
                     seed=None if chosen is None or chosen is False else int(chosen),
                     run=dict(cfg.run or {}), text=text)


def fit_config(config: FitConfig, run_dir: str | Path, *, progress: bool = False, logger: str = "none") -> LoopResult:
    """:func:`fit` of a loaded config into ``run_dir``; writes the resolved config as ``config.yaml``."""
    settings = dict(config.settings)
    return fit(settings.pop("system"), config.approximator, settings.pop("strategies"), Path(run_dir),
               progress=progress, logger=logger, seed=config.seed or 0, config_text=config.text, **settings)
