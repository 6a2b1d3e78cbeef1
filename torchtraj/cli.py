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
The methods only parse: the work is done by the composition root :mod:`torchtraj.experiment`
(``fit``, ``make_testset``, ``evaluate_run``, ``export_run``), the learning curve, the study, the
report and the robustness sweep.  The approximator (``model``), system, transcription
(``solver``), strategies, filter and executor are chosen with ``class_path``/``init_args``;
unknown keys and wrong types fail before any work starts.

:class:`TorchTrajCLI` uses LightningCLI's public interface only.  LightningCLI's own subcommand
runner (``run=True``) passes every subcommand a ``model`` (and a ``datamodule``), which only
``fit`` has; so the CLI is a ``LightningCLI(run=False)`` that builds its subcommands with
jsonargparse's public API in :meth:`TorchTrajCLI.setup_parser` and runs the chosen one itself
(:meth:`TorchTrajCLI.run_subcommand`).  Logging is configured by :func:`main`.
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

from approximators import Approximator
from torchtraj.runtime import configure_threads
from torchtraj.simulation.handover import Handover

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
        self.log_level = log_level  # applied by `main` (configure_logging)
        self.config_text: str | None = None  # the resolved fit config, set by the CLI before `fit`

    def fit(self, model: Approximator | None = None, **kwargs) -> Path:
        """Run the learning loop (the paper's Fig. 1) into run.run_dir, resuming an interrupted run.

        Each attempt solves the optimal control problem from the next start state, adds the
        trajectory's points to the approximator and lets the strategies propose the next start,
        until budget successful trajectories.  The run directory keeps the resolved config
        (config.yaml), run.json, the trajectories, the approximator after every attempt, log.csv
        and the logger's files; evaluate the result with `torchtraj evaluate --policy RUN_DIR`.

        Args:
            model: the approximator (``class_path``: ``approximators.ExactGP``, ``MCDropoutMLP``, ...).
            kwargs: the fit settings (:func:`torchtraj.experiment.fit_settings`: system, problem, solver,
                strategies, budget, ...).
        """
        from tqdm.contrib.logging import logging_redirect_tqdm

        from torchtraj.experiment import fit, fit_settings

        chosen = fit_settings(**kwargs)
        with logging_redirect_tqdm():  # log lines above the progress bar, not glued onto it
            result = fit(chosen.pop("system"), model, chosen.pop("strategies") or [], self.run_dir,
                         progress=self.progress, logger=self.logger, seed=self.seed, config_text=self.config_text,
                         **chosen)
        print(f"{result.successes} successful trajectories in {result.attempts} attempts "
              f"({result.stopped_because}); run directory: {result.run_dir}")
        return result.run_dir

    def testset(self, **kwargs) -> Path:
        """Solve one of the paper's test sets of optimal trajectories into a trajectory store.

        distance_groups: n_per_group random starts at each distance 0.05, 0.1, ..., 0.3 from the
        problem's start; previous_work: n_total starts drawn as in the previous work.  Solves run in
        worker processes; rerunning skips the trajectories already stored.  The store is the
        testset of `torchtraj evaluate`.  The transcription is ``solver`` (class_path/init_args) or
        method, intervals, degree and ipopt_options.
        """
        from torchtraj.experiment import make_testset

        store = make_testset(**kwargs)
        print(f"{store}")
        return store.root

    def evaluate(self, **kwargs) -> dict:
        """Simulate a learned policy in closed loop from every start of a stored test set.

        The policy is a run directory (its system, problem and hand-over come from run.json; pick an
        earlier approximator with --attempt N or --budget K) or an entry point package.module:name.
        Writes per_trajectory.csv, summary.json and the paper's figures (PNG and PDF) to out_dir and
        prints the overall success rate and distances.
        """
        from torchtraj.experiment import evaluate_run

        summary = evaluate_run(**kwargs)
        overall = summary.get("overall", {})
        print(json.dumps({k: overall[k] for k in list(overall)[:8]}, indent=1, default=str))
        return summary

    def curve(self, *, policy: Path, testset: Path,
              budgets: list[int], out_dir: Path | None = None, handover: bool = False, limit: int | None = None,
              metric: Literal["success", "reached"] = "success", rtol: float = 1e-8, atol: float = 1e-9) -> Path:
        """Draw the learning curve of one run: success against the number of trajectories.

        For each budget k the approximator the run held after its k-th successful trajectory is
        evaluated on the test set (nothing is retrained) into out_dir/budget_<k> (budget_005); the curve is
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
        print(table.drop(columns=["scenario", "approximator", "seed"]).to_string(index=False))  # budget, metrics
        print(f"learning curve written to {path}")
        return path

    def export(self, *, policy: Path, out: Path, overwrite: bool = False, attempt: int | None = None,
               budget: int | None = None, fused: bool = False) -> Path:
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
            fused: an exact GP with an RBF kernel in seven operations (about twice as fast at one
                state; equal to the library's controls to 1e-10 instead of bit for bit).
        """
        from torchtraj.experiment import export_run

        path = export_run(policy, out, overwrite, attempt=attempt, budget=budget, fused=fused)
        print(f"exported {policy} to {path}")
        return path

    def forget_history(self, *, run_dir: Path) -> list[str]:
        """Let a run continue without the per-attempt approximators it no longer has.

        A run directory kept or copied without its approximators/ folder (large; results/ keeps
        only approximator.pt and checkpoint.pt) refuses to resume, because checkpoint.pt lists those
        files.  This removes the missing ones from the listing (existing files are still verified);
        continuing stays exact, but the run can no longer be evaluated at those attempts.

        Args:
            run_dir: the run directory.
        """
        from torchtraj.run import RunDirectory

        gone = RunDirectory(run_dir).forget_history()
        print(f"{run_dir}: forgot {len(gone)} per-attempt approximator(s)" + (f" ({gone[0]} ... {gone[-1]})"
                                                                              if gone else ""))
        return gone

    def study(self, **kwargs) -> list:
        """Run a grid of learning runs (scenario x approximator x seed) and evaluate each.

        Cells run through an executor (serial, process or ray) and resume where they stopped; with
        budgets each run is also evaluated after its k-th trajectory (learning curves).  Summarise
        the study with `torchtraj report`.  If any cell fails, the command ends with an error (a
        non-zero exit) naming the failed cells; their errors are in OUT/cells.json.
        """
        from torchtraj.errors import CellsFailedError
        from torchtraj.study import run_study

        records = run_study(**kwargs)
        failed = [r["name"] for r in records if "error" in r]
        print(f"{len(records)} cells finished, {len(failed)} failed {failed if failed else ''}")
        if failed:
            out = kwargs.get("out") or inspect.signature(run_study).parameters["out"].default
            index = Path(out) / "cells.json"
            first = next(r for r in records if "error" in r)
            reason = str(first["error"]).strip().splitlines()
            raise CellsFailedError(f"{len(failed)} of {len(records)} cells of the study failed: "
                                   f"{', '.join(failed[:10])}{' ...' if len(failed) > 10 else ''}; their errors are "
                                   f"in {index} (the first: {reason[0] if reason else '?'}); the other cells "
                                   "finished, and the study continues where it stopped when run again", records)
        return records

    def report(self, **kwargs) -> Path:
        """Write a study's tables (report.md) and figures (Fig. 2, Fig. 3, learning curves).

        Reads the per-trajectory tables of every cell of a study directory made by `torchtraj
        study`; writes report.md and the figures (PNG and PDF) into the study directory.
        """
        from torchtraj.study import write_report

        path = write_report(**kwargs)
        print(f"report written to {path}")
        return path

    def robustness(self, **kwargs) -> dict:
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

    ``TorchTrajCLI(args)`` parses, instantiates and runs the subcommand; ``run=False`` (or
    ``instantiate_only=True``) parses and instantiates everything (so a config is checked) without
    running it: :meth:`run_subcommand` runs it then.
    """

    def __init__(self, args=None, run: bool = True, instantiate_only: bool = False):
        from torchtraj.strict_yaml import check_config_args

        check_config_args(sys.argv[1:] if args is None else args)  # UTF-8, no key twice: naming file and key
        args = self._old_trainer_options(args)
        self.command_line = list(sys.argv[1:] if args is None else args) if not isinstance(args, dict) else []
        self.subcommand_parsers: dict = {}  # subcommand -> its parser
        self.subcommand_arguments: dict[str, list[str]] = {}  # subcommand -> the arguments its method takes
        kwargs = {"prog": "torchtraj", "description": DESCRIPTION,
                  "formatter_class": argparse.RawDescriptionHelpFormatter}
        for name in self.subcommands():
            kwargs[name] = {"description": _description(getattr(Workbench, name)),
                            "formatter_class": argparse.RawDescriptionHelpFormatter}
        # run=False: LightningCLI parses and instantiates; the subcommand is run here, without the
        # model argument LightningCLI's runner would pass (see setup_parser)
        super().__init__(trainer_class=Workbench, save_config_callback=None, seed_everything_default=0,
                         auto_configure_optimizers=False, load_from_checkpoint_support=False, args=args,
                         run=False, parser_kwargs=kwargs)
        self.subcommand = self.config["subcommand"]  # None during LightningCLI's __init__, which runs it otherwise
        self.result = None
        if run and not instantiate_only:
            self.run_subcommand()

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
        """The subcommands (methods of :class:`Workbench`) and the arguments of each method that are not
        read from its signature: fit's approximator fills LightningCLI's model slot."""
        return {"fit": {"model"}, **{name: set() for name in ("evaluate", "curve", "testset", "study", "report",
                                                              "export", "forget_history", "robustness")}}

    def init_parser(self, **kwargs):
        import lightning.pytorch as pl

        kwargs.setdefault("dump_header", [f"lightning.pytorch=={pl.__version__}"])
        parser = self.parser_class(**kwargs)
        parser.add_argument("-c", "--config", action=ConfigFileOrName,
                            help="a YAML config file, or the name of one shipped with torchtraj (`torchtraj configs "
                                 "list`, e.g. manutec_r3_fast); repeatable, later ones override earlier ones")
        return parser

    def setup_parser(self, add_subcommands: bool, main_kwargs: dict, subparser_kwargs: dict) -> None:
        """The main parser and one parser per subcommand, with jsonargparse's public API.

        LightningCLI's own subcommand parsers (``run=True``) cannot express a subcommand without a
        model: its runner calls every subcommand's method with ``model=`` (and ``datamodule=``).  So
        torchtraj always builds its subcommands here, whatever ``add_subcommands`` says: ``fit`` gets
        LightningCLI's default and core arguments (``seed_everything``; ``run``, ``model``), every
        subcommand :meth:`add_arguments_to_parser` and its method's arguments
        (``ArgumentParser.add_method_arguments``, which follows ``**kwargs`` into the composition root).
        """
        from torchtraj.version import __version__

        self.parser = self.init_parser(**main_kwargs)
        self.parser.add_argument("--version", action="version", version=f"torchtraj {__version__}",
                                 help="print torchtraj's version and exit")
        # LightningCLI(run=False) seeds from the main parser's seed_everything before instantiating:
        # False (no seeding) here; fit seeds from its own in before_instantiate_classes
        self.parser.add_argument("--seed_everything", type=bool | int, default=False, help=argparse.SUPPRESS)
        subcommands = self.parser.add_subcommands()
        for name, skip in self.subcommands().items():
            parser = self.init_parser(**subparser_kwargs.get(name, {}))
            if name == "fit":
                self.add_default_arguments_to_parser(parser)
                self.add_core_arguments_to_parser(parser)
            self.add_arguments_to_parser(parser)
            added = parser.add_method_arguments(self.trainer_class, name, skip=set(skip))
            self.subcommand_arguments[name] = [*added, *sorted(skip)]
            self.subcommand_parsers[name] = parser
            summary = docstring_parser.parse(inspect.getdoc(getattr(self.trainer_class, name)) or "")
            subcommands.add_subcommand(name, parser, help=summary.short_description)

    def parse_arguments(self, parser, args) -> None:
        super().parse_arguments(parser, args)
        if self.config.get("seed_everything") is not False:
            parser.error("--seed_everything goes after the subcommand: torchtraj fit --seed_everything N ...")

    def add_core_arguments_to_parser(self, parser) -> None:
        """fit's core arguments: the ``run`` group (the trainer slot) and the approximator (the model slot)."""
        parser.add_class_arguments(Workbench, "run", instantiate=False, sub_configs=True)
        parser.add_subclass_arguments(Approximator, "model", required=False, fail_untyped=False)
        # the name of the run group before 0.2.0; read, with a FutureWarning, never advertised
        parser.add_argument("--trainer", type=dict | None, default=None, help=argparse.SUPPRESS)

    def before_instantiate_classes(self) -> None:
        name = self.config["subcommand"]
        self._resolve_references(name)
        if name == "evaluate":
            self._beside_the_default_evaluation()
        if name != "fit":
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
        self._seed_the_run(config)

    @staticmethod
    def _seed_the_run(config) -> None:
        """fit's ``seed_everything`` (True: Lightning's choice) seeds the global RNGs and reaches the
        approximator's own ``seed``, as in a study cell; False seeds nothing."""
        from lightning.fabric.utilities.seed import seed_everything

        seed = config.get("seed_everything")
        if seed is False:
            return
        seed = config["seed_everything"] = seed_everything(None if seed is True else seed, workers=True)
        init_args = getattr(config.get("model"), "init_args", None)
        if init_args is not None and "seed" in init_args:
            init_args.seed = int(seed)

    def _beside_the_default_evaluation(self) -> None:
        """``evaluate --budget K`` (or ``--attempt N``) without ``--out_dir`` on the command line writes to
        ``<out_dir>_budget_K`` (``_attempt_N``) beside the config's evaluation, not over it."""
        config = self.config["evaluate"]
        if any(a == "--out_dir" or str(a).startswith("--out_dir=") for a in self.command_line):
            return
        for key in ("budget", "attempt"):
            if config.get(key) is not None:
                out = Path(config.get("out_dir") or "evaluation")
                config["out_dir"] = str(out.with_name(f"{out.name}_{key}_{int(config[key])}"))
                return

    #: settings files a subcommand's config may name, read against the config's folder (fit: stored
    #: resolved, as the settings themselves, in RUN_DIR/config.yaml)
    REFERENCES = {"fit": ("handover",), "evaluate": ("handover_settings",)}

    def _resolve_references(self, name: str) -> None:
        """Each settings file a config names, looked up next to the configs given (the latest first),
        in the working directory and among the shipped configs (:func:`torchtraj.configfiles.resolve_reference`)."""
        from torchtraj.configfiles import resolve_reference
        from torchtraj.errors import ConfigError
        from torchtraj.simulation.handover import read_settings_file

        config = self.config[name]
        bases = [Path(getattr(p, "absolute", p)).parent for p in reversed(config.get("config") or [])]
        for key in self.REFERENCES.get(name, ()):
            value = config.get(key)
            if not isinstance(value, (str, Path)):
                continue
            found = resolve_reference(value, bases)
            if found is None:
                raise ConfigError(f"{key}: {value} does not exist (looked next to the config, in the working "
                                  "directory and among the configs shipped with torchtraj)")
            if name == "fit":  # the settings themselves: config.yaml replays from anywhere
                from jsonargparse import Namespace

                config[key] = Namespace(**Handover.from_dict(read_settings_file(found)).to_dict())
            else:
                config[key] = str(found)

    def instantiate_classes(self) -> None:
        try:
            self.config_init = self.parser.instantiate(self.config)
        except (ValueError, TypeError) as exc:
            # jsonargparse reports a settings class that refuses its values (a ConfigError from its own
            # checks) as a ValueError of the union type; raise the settings' own error
            cause = _typed_cause(exc)
            if cause is None:
                raise
            raise type(cause)(str(cause)) from exc
        settings = self.config_init[self.config["subcommand"]]
        self.model = settings.get("model")  # fit's approximator
        self.datamodule = None
        self.trainer = self.instantiate_trainer()

    def instantiate_trainer(self, **kwargs) -> Workbench:
        """The :class:`Workbench` of the run settings (fit's ``run`` group) and fit's seed."""
        settings = self.config_init[self.config["subcommand"]]
        bench = Workbench(**{**dict(settings.get("run") or {}), **kwargs})
        seed = settings.get("seed_everything")
        bench.seed = 0 if seed is None or isinstance(seed, bool) else int(seed)
        return bench

    def run_subcommand(self):
        """Call the subcommand's :class:`Workbench` method with its instantiated arguments, between the
        ``before_<subcommand>`` and ``after_<subcommand>`` hooks (as LightningCLI does); returns its result."""
        name = self.subcommand
        before, after = getattr(self, f"before_{name}", None), getattr(self, f"after_{name}", None)
        if callable(before):
            before()
        settings = self.config_init[name]
        self.result = getattr(self.trainer, name)(**{key: settings[key] for key in self.subcommand_arguments[name]
                                                     if key in settings})
        if callable(after):
            after()
        return self.result

    def before_fit(self) -> None:
        # the resolved fit config: `torchtraj fit --config run_dir/config.yaml` repeats the run; the loop
        # writes it into the run directory only after checking the settings and the directory
        self.trainer.config_text = self.subcommand_parsers["fit"].dump(self.config["fit"], skip_none=False)


def configure_logging(level: str = "INFO") -> None:
    """torchtraj's (and the approximators') messages at ``level`` (DEBUG, INFO, WARNING, ...), other
    libraries' (fontTools, ...) from WARNING up, with time and logger name."""
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    for name in ("torchtraj", "approximators"):
        logging.getLogger(name).setLevel(getattr(logging, str(level).upper(), logging.INFO))


def main(args=None) -> None:
    """The command line (the console script is :func:`torchtraj.console.main`, which applies the
    thread settings before torch loads): parse and check the config, configure logging at the run's
    ``log_level``, run the subcommand."""
    configure_threads()
    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] == ["configs"]:  # the shipped configurations: not a LightningCLI subcommand
        from torchtraj.configfiles import main as configs_main

        configs_main(argv[1:])
        return
    cli = TorchTrajCLI(args=args, run=False)
    configure_logging(cli.trainer.log_level)
    cli.run_subcommand()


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
