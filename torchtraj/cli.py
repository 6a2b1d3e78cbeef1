"""The ``torchtraj`` command line, built on Lightning's ``LightningCLI`` (jsonargparse).

    torchtraj fit --config configs/manutec_r3_gp.yaml          # the learning loop
    torchtraj fit --config configs/manutec_r3_gp.yaml --config configs/scenarios/noAdj.yaml
    torchtraj evaluate --config configs/evaluate/quickstart.yaml
    torchtraj curve --policy runs/quickstart --testset data/cache/testsets/quickstart --budgets [5,10,20,30]
    torchtraj testset --config configs/testsets/distance_groups.yaml
    torchtraj study --config configs/study/paper.yaml              # the paper's experiments
    torchtraj report --config configs/study/paper_report.yaml
    torchtraj export --policy runs/quickstart --out policy.pt2      # a torch-only file of the learned law
    torchtraj forget_history --run_dir results/curves/halton__ensemble__seed0/run   # resume without approximators/
    torchtraj fit --config ... --print_config                   # the full resolved config

Each subcommand is a method of :class:`Workbench` (it fills LightningCLI's trainer slot, but it
is not Lightning's ``Trainer``); its arguments form the config, and ``fit`` adds the ``run``
group (run directory, progress bar, logger, log level) and the approximator (``model``).  Old
configs with a ``trainer:`` section still load (a deprecation warning names the new ``run:``).
The methods only parse: the work is done by :mod:`torchtraj.experiment` (``fit``), the test-set
generation, the evaluation, the study and the report.  The
approximator (``model``), system, transcription (``solver``), strategies, filter and
executor are chosen with ``class_path``/``init_args``; unknown keys and wrong types
fail before any work starts.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import logging
import os
import sys
import warnings
from pathlib import Path
from typing import Literal

import docstring_parser
from jsonargparse import ActionConfigFile
from lightning.pytorch.cli import LightningCLI

from approximators import Approximator, DataFilter
from torchtraj.learning.progress import ValidationSettings
from torchtraj.learning.settings import StrategySimulation, Transcription
from torchtraj.runtime import configure_threads
from torchtraj.simulation.handover import Handover
from torchtraj.strategies import Strategy
from torchtraj.systems import ControlSystem

DESCRIPTION = """torchtraj: learn near-optimal state-feedback control policies from optimal trajectories.

The learning loop solves optimal control problems (CasADi/IPOPT direct collocation) from start
states chosen by strategies (adjoint, sensitivity, simulation, Halton), trains an uncertainty-aware
approximator (exact GP, MC-dropout MLP, deep ensemble) on the trajectories and evaluates the
learned policy in closed loop.  Every subcommand takes YAML configs (--config, repeatable; later
ones override earlier ones) and dotted options; --print_config shows the resolved config.
Start with `bash scripts/quickstart.sh` or `torchtraj fit --config configs/manutec_r3.yaml`."""


class Workbench:
    """The run's settings (the ``run`` group of a fit config) and the subcommands that use them."""

    def __init__(self, run_dir: str = "runs/default", progress: bool = True,
                 logger: Literal["csv", "tensorboard", "none"] | dict = "csv", log_level: str = "INFO"):
        """The run's settings.

        Args:
            run_dir: the run directory (run.json, trajectories, approximators, checkpoint, log.csv,
                lightning_logs/); an interrupted run started again continues there.
            progress: show a progress bar of the successful trajectories.
            logger: the run's Lightning logger: csv, tensorboard, none, or a mapping
                {class_path: lightning.pytorch.loggers.MLFlowLogger, init_args: {...}} of any
                Lightning logger (save_dir, name and version default to the run directory,
                lightning_logs and 0: one log across resumes).
            log_level: level of torchtraj's log messages (DEBUG, INFO, WARNING, ...).
        """
        if not str(run_dir).strip():  # Path("") is the working directory
            from torchtraj.errors import ConfigError

            raise ConfigError("run.run_dir must name a directory, got an empty string (the run would write into "
                              "the working directory); give e.g. --run.run_dir runs/mine")
        self.run_dir = Path(run_dir)
        self.seed = 0  # the run's seed: set from `seed_everything` by the CLI
        self.progress = progress
        self.logger = logger
        # torchtraj's messages at log_level; other libraries' (fontTools, ...) from WARNING up
        logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
        for name in ("torchtraj", "approximators"):
            logging.getLogger(name).setLevel(getattr(logging, log_level.upper(), logging.INFO))

    def fit(
        self,
        model: Approximator | None = None,
        datamodule: None = None,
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
    ) -> Path:
        """Run the learning loop (the paper's Fig. 1) into run.run_dir, resuming an interrupted run.

        Each attempt solves the optimal control problem from the next start state, adds the
        trajectory's points to the approximator and lets the strategies propose the next start,
        until budget successful trajectories.  The run directory keeps the resolved config
        (config.yaml), run.json, the trajectories, the approximator after every attempt, log.csv
        and the logger's files; evaluate the result with `torchtraj evaluate --policy RUN_DIR`.

        Args:
            model: the approximator (``class_path``: ``approximators.ExactGP``, ``MCDropoutMLP``, ...).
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
        from tqdm.contrib.logging import logging_redirect_tqdm

        from torchtraj import experiment

        with logging_redirect_tqdm():  # log lines above the progress bar, not glued onto it
            result = experiment.fit(system, model, strategies or [], self.run_dir, problem=problem, solver=solver,
                                data_filter=data_filter, budget=budget,
                                points_per_trajectory=points_per_trajectory, point_spacing=point_spacing,
                                max_failures=max_failures, simulation=simulation, handover=handover,
                                validation=validation, progress=self.progress, logger=self.logger,
                                seed=self.seed, config_text=getattr(self, "config_text", None))
        print(f"{result.successes} successful trajectories in {result.attempts} attempts "
              f"({result.stopped_because}); run directory: {result.run_dir}")
        return result.run_dir


    def testset(self, model: None = None, datamodule: None = None, **kwargs) -> Path:
        """Solve one of the paper's test sets of optimal trajectories into a trajectory store.

        distance_groups: n_per_group random starts at each distance 0.05, 0.1, ..., 0.3 from the
        problem's start; previous_work: n_total starts drawn as in the previous work.  Solves run in
        worker processes; rerunning skips the trajectories already stored.  The store is the
        testset of `torchtraj evaluate`.
        """
        from torchtraj.ocp.testsets import generate_testset

        store = generate_testset(**kwargs)
        print(f"{store}")
        return store.root


    def evaluate(self, model: None = None, datamodule: None = None, **kwargs) -> dict:
        """Simulate a learned policy in closed loop from every start of a stored test set.

        The policy is a run directory (its system, problem and hand-over come from run.json; pick an
        earlier approximator with --attempt N or --budget K) or an entry point package.module:name.
        Writes per_trajectory.csv, summary.json and the paper's figures (PNG and PDF) to out_dir and
        prints the overall success rate and distances.
        """
        from torchtraj.evaluation import evaluate

        summary = evaluate(**kwargs)
        overall = summary.get("overall", {})
        print(json.dumps({k: overall[k] for k in list(overall)[:8]}, indent=1, default=str))
        return summary


    def curve(self, model: None = None, datamodule: None = None, *, policy: Path, testset: Path,
              budgets: list[int], out_dir: Path | None = None, handover: bool = False, limit: int | None = None,
              metric: Literal["success", "reached"] = "success", rtol: float = 1e-8, atol: float = 1e-9) -> Path:
        """Draw the learning curve of one run: success against the number of trajectories.

        For each budget k the approximator the run held after its k-th successful trajectory is
        evaluated on the test set (nothing is retrained) into out_dir/budget_k; the curve is
        written as learning_curve.png, .pdf and .csv in out_dir (default: RUN_DIR/learning_curve).
        Evaluations already there are reused.

        Args:
            policy: the run directory.
            testset: a trajectory-store directory (`torchtraj testset`).
            budgets: numbers of successful trajectories, e.g. [5, 10, 20, 30].
            out_dir: where the evaluations and the figure go.
            handover: evaluate with the run's LQR-PI hand-over near the goal.
            limit: evaluate only the first limit test starts.
            metric: success (final distance below c_succ) or reached (inside the goal ball).
            rtol: relative tolerance of the simulations' integrator.
            atol: absolute tolerance of the simulations' integrator.
        """
        from torchtraj.evaluation.curve import learning_curve

        table, path = learning_curve(policy, testset, budgets, out_dir, handover=handover, metric=metric,
                                     limit=limit, rtol=rtol, atol=atol)
        print(table[["budget", "n", "success", "reached", "median_final_distance"]].to_string(index=False))
        print(f"learning curve written to {path}")
        return path

    def export(self, model: None = None, datamodule: None = None, *, policy: Path, out: Path,
               overwrite: bool = False, attempt: int | None = None, budget: int | None = None) -> Path:
        """Export a run's learned policy as a file that runs with torch alone.

        The file (a torch.export program with a JSON record) computes u = clip(mean(x)) for states
        x (B, n_x): the approximator's mean with its input and output scaling, clipped to the control
        box; it also records the state and control names, the boxes, the LQR-PI hand-over gains, the
        torchtraj version and commit and probe states to verify on load.  Load it with
        torchtraj.exported.load_exported (or Controller.from_file for a control loop).

        Args:
            policy: the run directory.
            out: the file to write (e.g. policy.pt2).
            overwrite: replace out if it exists.
            attempt: export the approximator after this (0-based) attempt instead of the last.
            budget: export the approximator after the attempt that completed budget successful trajectories.
        """
        from torchtraj.experiment import export_run

        path = export_run(policy, out, overwrite, attempt=attempt, budget=budget)
        print(f"exported {policy} to {path}")
        return path

    def forget_history(self, model: None = None, datamodule: None = None, *, run_dir: Path) -> list[str]:
        """Let a run continue without the per-attempt approximators it no longer has.

        A run directory kept or copied without its approximators/ folder (large; results/ keeps
        only approximator.pt and checkpoint.pt) refuses to resume, because checkpoint.pt lists those
        files.  This removes the missing ones from the listing (existing files are still verified);
        continuing stays exact, but the run can no longer be evaluated at those attempts.

        Args:
            run_dir: the run directory.
        """
        from torchtraj.learning import RunDirectory

        gone = RunDirectory(run_dir).forget_history()
        print(f"{run_dir}: forgot {len(gone)} per-attempt approximator(s)" + (f" ({gone[0]} ... {gone[-1]})"
                                                                              if gone else ""))
        return gone

    def study(self, model: None = None, datamodule: None = None, **kwargs) -> list:
        """Run a grid of learning runs (scenario x approximator x seed) and evaluate each.

        Cells run through an executor (serial, process or ray) and resume where they stopped; with
        budgets each run is also evaluated after its k-th trajectory (learning curves).  Summarise
        the study with `torchtraj report`.
        """
        from torchtraj.study import run_study

        records = run_study(**kwargs)
        failed = [r["name"] for r in records if "error" in r]
        print(f"{len(records)} cells finished, {len(failed)} failed {failed if failed else ''}")
        return records

    def report(self, model: None = None, datamodule: None = None, **kwargs) -> Path:
        """Write a study's tables (report.md) and figures (Fig. 2, Fig. 3, learning curves).

        Reads the per-trajectory tables of every cell of a study directory made by `torchtraj
        study`; writes report.md and the figures (PNG and PDF) into the study directory.
        """
        from torchtraj.study import write_report

        path = write_report(**kwargs)
        print(f"report written to {path}")
        return path

    def robustness(self, model: None = None, datamodule: None = None, **kwargs) -> dict:
        """Sweep one perturbation's magnitude for one or several policies on the same test-set starts.

        The perturbation is the plant (another load mass, link scale, friction: a system by class_path
        with init_args and the parameter swept), the control sample time, the delay, the measurement
        noise or an input disturbance, on top of base conditions of the same kinds.  Writes
        robustness.csv, per_trajectory.csv, summary.json (every setting and seed, the margins) and
        robustness.png to out_dir and prints each policy's margin: the largest magnitude with reach
        (with the hand-over; success without) at or above margin_level.
        """
        from torchtraj.evaluation.robustness import robustness

        summary = robustness(**kwargs)
        print(json.dumps({"margin": summary["margins"], "metric": summary["metric"]}, indent=1))
        return summary


def _typed_cause(exc: BaseException):
    """The first torchtraj error in the chain of ``exc`` (causes and contexts), or None."""
    from torchtraj.errors import TorchTrajError

    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, TorchTrajError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


class ConfigFileOrName(ActionConfigFile):
    """``--config``: a file, a YAML string, or the name of a configuration shipped with torchtraj."""

    def __call__(self, parser, cfg, values, option_string=None):
        from torchtraj.configfiles import find_config

        if isinstance(values, str) and "\n" not in values and not values.lstrip().startswith("{"):
            found = find_config(values)
            if found is not None:
                values = str(found)
        super().__call__(parser, cfg, values, option_string)


def _description(method) -> str:
    """A subcommand's description: its docstring without the argument list."""
    doc = docstring_parser.parse(inspect.getdoc(method) or "")
    return "\n\n".join(part for part in (doc.short_description, doc.long_description) if part)


class TorchTrajCLI(LightningCLI):
    """LightningCLI with torchtraj's subcommands; ``fit`` has the ``run`` group and an approximator
    in the ``model`` slot, the other subcommands only their own arguments.

    ``instantiate_only=True`` parses and instantiates everything (so a config is checked)
    without running the subcommand.
    """

    def __init__(self, args=None, run: bool = True, instantiate_only: bool = False):
        self.instantiate_only = instantiate_only
        self._building: str | None = None
        from torchtraj.strict_yaml import check_config_args

        check_config_args(sys.argv[1:] if args is None else args)  # UTF-8, no key twice: naming file and key
        args = self._old_trainer_options(args)
        self._argv = list(sys.argv[1:] if args is None else args) if not isinstance(args, dict) else []
        kwargs = {"prog": "torchtraj", "description": DESCRIPTION,
                  "formatter_class": argparse.RawDescriptionHelpFormatter}
        for name in self.subcommands():
            kwargs[name] = {"description": _description(getattr(Workbench, name)),
                            "formatter_class": argparse.RawDescriptionHelpFormatter}
        super().__init__(trainer_class=Workbench, save_config_callback=None, seed_everything_default=0,
                         auto_configure_optimizers=False, args=args, run=run, parser_kwargs=kwargs)

    @staticmethod
    def _old_trainer_options(args):
        """``--trainer.KEY`` on the command line, the run group's name before 0.2.0, becomes
        ``--run.KEY`` with a FutureWarning (so --print_config and the run agree; an unknown key is
        refused naming run)."""
        argv = sys.argv[1:] if args is None else args
        if isinstance(argv, dict) or not any(str(a).startswith("--trainer") for a in argv):
            return args
        warnings.warn("`--trainer.*` options are now `--run.*` (the fit config's `run:` section); rename them",
                      FutureWarning, stacklevel=3)
        renamed = ["--run" + str(a)[len("--trainer"):] if str(a).startswith("--trainer") else a for a in argv]
        if args is None:
            sys.argv[1:] = renamed
            return None
        return renamed

    @staticmethod
    def subcommands() -> dict[str, set[str]]:
        return {name: {"model", "datamodule"} for name in ("fit", "evaluate", "curve", "testset", "study",
                                                                   "report", "export", "forget_history", "robustness")}

    def init_parser(self, **kwargs):
        import lightning.pytorch as pl

        kwargs.setdefault("dump_header", [f"lightning.pytorch=={pl.__version__}"])
        parser = self.parser_class(**kwargs)
        parser.add_argument("-c", "--config", action=ConfigFileOrName,
                            help="a YAML config file, or the name of one shipped with torchtraj (`torchtraj configs "
                                 "list`, e.g. manutec_r3_fast); repeatable, later ones override earlier ones")
        if self._building is None:  # the main parser: `torchtraj --version`
            from torchtraj.version import __version__

            parser.add_argument("--version", action="version", version=f"torchtraj {__version__}",
                                help="print torchtraj's version and exit")
        return parser

    def _prepare_subcommand_parser(self, klass, subcommand: str, **kwargs):
        self._building = subcommand
        try:
            return super()._prepare_subcommand_parser(klass, subcommand, **kwargs)
        finally:
            self._building = None

    def add_default_arguments_to_parser(self, parser) -> None:
        if self._building == "fit":  # the other subcommands take their seeds as their own arguments
            super().add_default_arguments_to_parser(parser)

    def add_core_arguments_to_parser(self, parser) -> None:
        if self._building != "fit":
            return
        parser.add_class_arguments(Workbench, "run", instantiate=False, sub_configs=True)
        parser.add_subclass_arguments(Approximator, "model", required=False, fail_untyped=False)
        # the name of the run group before 0.2.0; read, with a FutureWarning, never advertised
        parser.add_argument("--trainer", type=dict | None, default=None, help=argparse.SUPPRESS)

    def before_instantiate_classes(self) -> None:
        self._resolve_references()
        if self.subcommand == "evaluate":
            self._beside_the_default_evaluation()
        if self.subcommand != "fit":
            return
        config = self.config["fit"]
        old = config.get("trainer")
        if old:
            warnings.warn("the fit config's `trainer:` section is now called `run:` (trainer is Lightning's "
                          "Trainer, which torchtraj's run settings are not); rename it", FutureWarning,
                          stacklevel=2)
            unknown = set(old) - set(inspect.signature(Workbench).parameters)
            if unknown:
                from torchtraj.errors import ConfigError

                raise ConfigError(f"trainer (now run): unknown keys {sorted(unknown)}")
            for key, value in old.items():
                config["run"][key] = value
        if "trainer" in config:
            del config["trainer"]

    def _beside_the_default_evaluation(self) -> None:
        """``evaluate --budget K`` (or ``--attempt N``) without ``--out_dir`` on the command line writes to
        ``<out_dir>_budget_K`` (``_attempt_N``) beside the config's evaluation, not over it."""
        config = self.config["evaluate"]
        if any(a == "--out_dir" or str(a).startswith("--out_dir=") for a in self._argv):
            return
        for key in ("budget", "attempt"):
            if config.get(key) is not None:
                out = Path(config.get("out_dir") or "evaluation")
                config["out_dir"] = str(out.with_name(f"{out.name}_{key}_{int(config[key])}"))
                return

    #: settings files a subcommand's config may name, read against the config's folder (fit: stored
    #: resolved, as the settings themselves, in RUN_DIR/config.yaml)
    REFERENCES = {"fit": ("handover",), "evaluate": ("handover_settings",)}

    def _resolve_references(self) -> None:
        """Each settings file a config names, looked up next to the configs given (the latest first),
        in the working directory and among the shipped configs (:func:`torchtraj.configfiles.resolve_reference`)."""
        from torchtraj.configfiles import resolve_reference
        from torchtraj.errors import ConfigError
        from torchtraj.simulation.handover import read_settings_file

        config = self.config[self.subcommand]
        bases = [Path(getattr(p, "absolute", p)).parent for p in reversed(config.get("config") or [])]
        for key in self.REFERENCES.get(self.subcommand, ()):
            value = config.get(key)
            if not isinstance(value, (str, Path)):
                continue
            found = resolve_reference(value, bases)
            if found is None:
                raise ConfigError(f"{key}: {value} does not exist (looked next to the config, in the working "
                                  "directory and among the configs shipped with torchtraj)")
            if self.subcommand == "fit":  # the settings themselves: config.yaml replays from anywhere
                from jsonargparse import Namespace

                config[key] = Namespace(**Handover.from_dict(read_settings_file(found)).to_dict())
            else:
                config[key] = str(found)

    def instantiate_trainer(self, **kwargs):
        run = self._get(self.config_init, "run", default=None) if self.subcommand == "fit" else None
        bench = Workbench(**{**dict(run or {}), **kwargs})
        seed = self._get(self.config, "seed_everything", default=None)
        bench.seed = 0 if seed is None or isinstance(seed, bool) else int(seed)
        return bench

    def instantiate_classes(self) -> None:
        # jsonargparse reports a settings class that refuses its values (a ConfigError from its own
        # checks) as a ValueError of the union type; raise the settings' own error
        if self.subcommand == "fit":  # the run's seed reaches the approximator, as in a study cell
            seed = self._get(self.config, "seed_everything", default=None)
            model = self._get(self.config, "model", default=None)
            init_args = getattr(model, "init_args", None)
            if seed is not None and not isinstance(seed, bool) and init_args is not None and "seed" in init_args:
                init_args.seed = int(seed)
        try:
            super().instantiate_classes()
        except (ValueError, TypeError) as exc:
            cause = _typed_cause(exc)
            if cause is None:
                raise
            raise type(cause)(str(cause)) from exc

    def _set_seed(self) -> None:
        if self.subcommand == "fit":
            super()._set_seed()

    def _run_subcommand(self, subcommand: str) -> None:
        if not self.instantiate_only:
            super()._run_subcommand(subcommand)

    def before_fit(self) -> None:
        # the resolved fit config: `torchtraj fit --config run_dir/config.yaml` repeats the run; the loop
        # writes it into the run directory only after checking the settings and the directory
        self.trainer.config_text = self._parser("fit").dump(self.config["fit"], skip_none=False)


def main(args=None) -> None:
    """The command line (the console script is :func:`torchtraj.console.main`, which applies the
    thread settings before torch loads)."""
    configure_threads()
    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] == ["configs"]:  # the shipped configurations: not a LightningCLI subcommand
        from torchtraj.configfiles import main as configs_main

        configs_main(argv[1:])
        return
    TorchTrajCLI(args=args)


@contextlib.contextmanager
def domain_errors():
    """The console script's handling of a torchtraj error (bad input: a config, a path, a damaged
    file): one line, ``torchtraj: error: KIND: ...``, and exit status 2 (argparse's for bad arguments);
    ``TORCHTRAJ_DEBUG=1`` shows the traceback instead.  (:func:`main` itself raises, for callers in
    Python.)"""
    from torchtraj.errors import TorchTrajError

    try:
        yield
    except TorchTrajError as exc:
        if os.environ.get("TORCHTRAJ_DEBUG", "").strip() not in ("", "0"):
            raise
        message = " ".join(str(exc).split())
        print(f"torchtraj: error: {type(exc).__name__}: {message} (TORCHTRAJ_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
