"""The ``torchtraj`` command line, built on Lightning's ``LightningCLI`` (jsonargparse).

    torchtraj fit --config configs/manutec_r3_gp.yaml          # the learning loop
    torchtraj fit --config configs/manutec_r3_gp.yaml --config configs/scenarios/noAdj.yaml
    torchtraj evaluate --config configs/evaluate/quickstart.yaml
    torchtraj testset --config configs/testsets/distance_groups.yaml
    torchtraj study --config configs/study/paper.yaml              # the paper's experiments
    torchtraj report --config configs/study/paper_report.yaml
    torchtraj fit --config ... --print_config                   # the full resolved config

Each subcommand is a method of :class:`Workbench` (LightningCLI's "trainer" slot);
its arguments, and the ``trainer`` and ``model`` groups, form the config.  The methods only
parse: the work is done by :mod:`torchtraj.experiment` (``fit``), the test-set generation,
the evaluation, the study and the report.  The
approximator (``model``), system, transcription (``solver``), strategies, filter and
executor are chosen with ``class_path``/``init_args``; unknown keys and wrong types
fail before any work starts.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Literal

from lightning.pytorch.cli import LightningCLI

from approximators import Approximator, DataFilter
from torchtraj.io import atomic_write_bytes
from torchtraj.learning.rundir import RunDirectory
from torchtraj.learning.settings import StrategySimulation, Transcription
from torchtraj.runtime import configure_threads
from torchtraj.simulation.handover import Handover
from torchtraj.strategies import Strategy
from torchtraj.systems import ControlSystem


class Workbench:
    """What the subcommands run.  Its arguments are the ``trainer`` group of every config."""

    def __init__(self, run_dir: Path = Path("runs/default"), progress: bool = True,
                 logger: Literal["csv", "tensorboard", "none"] = "csv", log_level: str = "INFO"):
        self.run_dir = Path(run_dir)
        self.seed = 0  # the run's seed: set from `seed_everything` by the CLI
        self.progress = progress
        self.logger = logger
        logging.basicConfig(level=getattr(logging, log_level.upper(), logging.INFO),
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")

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
    ) -> Path:
        """Run the learning loop (paper Fig. 1) into ``trainer.run_dir``; resumes an interrupted run.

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

        Arguments: those of :func:`torchtraj.experiment.fit` (``model`` is its ``approximator``).
        """
        from torchtraj import experiment

        result = experiment.fit(system, model, strategies or [], self.run_dir, problem=problem, solver=solver,
                                data_filter=data_filter, budget=budget,
                                points_per_trajectory=points_per_trajectory, point_spacing=point_spacing,
                                max_failures=max_failures, simulation=simulation, handover=handover,
                                progress=self.progress, logger=self.logger, seed=self.seed)
        print(f"{result.successes} successful trajectories in {result.attempts} attempts "
              f"({result.stopped_because}); run directory: {result.run_dir}")
        return result.run_dir


    def testset(self, model: None = None, datamodule: None = None, **kwargs) -> Path:
        """Generate one of the paper's test sets into a trajectory store (resumable).

        Arguments: those of :func:`torchtraj.ocp.testsets.generate_testset`.
        """
        from torchtraj.ocp.testsets import generate_testset

        store = generate_testset(**kwargs)
        print(f"{store}")
        return store.root


    def evaluate(self, model: None = None, datamodule: None = None, **kwargs) -> dict:
        """Simulate a policy (a run directory or an entry point) on a stored test set; write the
        per-trajectory table, the summary and the paper's figures.

        Arguments: those of :func:`torchtraj.evaluation.evaluate`.
        """
        from torchtraj.evaluation import evaluate

        summary = evaluate(**kwargs)
        overall = summary.get("overall", {})
        print(json.dumps({k: overall[k] for k in list(overall)[:8]}, indent=1, default=str))
        return summary


    def study(self, model: None = None, datamodule: None = None, **kwargs) -> list:
        """Run a scenario x approximator x seed grid of learning runs and their evaluations
        through an executor (resumable).

        Arguments: those of :func:`torchtraj.study.run_study`.
        """
        from torchtraj.study import run_study

        records = run_study(**kwargs)
        failed = [r["name"] for r in records if "error" in r]
        print(f"{len(records)} cells finished, {len(failed)} failed {failed if failed else ''}")
        return records

    def report(self, model: None = None, datamodule: None = None, **kwargs) -> Path:
        """Tables (report.md) and the paper's figures from a study directory.

        Arguments: those of :func:`torchtraj.study.write_report`.
        """
        from torchtraj.study import write_report

        path = write_report(**kwargs)
        print(f"report written to {path}")
        return path


class TorchTrajCLI(LightningCLI):
    """LightningCLI with torchtraj's subcommands and an approximator in the ``model`` slot.

    ``instantiate_only=True`` parses and instantiates everything (so a config is checked)
    without running the subcommand.
    """

    def __init__(self, args=None, run: bool = True, instantiate_only: bool = False):
        self.instantiate_only = instantiate_only
        super().__init__(trainer_class=Workbench, save_config_callback=None, seed_everything_default=0,
                         auto_configure_optimizers=False, args=args, run=run)

    @staticmethod
    def subcommands() -> dict[str, set[str]]:
        return {name: {"model", "datamodule"} for name in ("fit", "evaluate", "testset", "study", "report")}

    def add_core_arguments_to_parser(self, parser) -> None:
        parser.add_class_arguments(Workbench, "trainer", instantiate=False, sub_configs=True)
        parser.add_subclass_arguments(Approximator, "model", required=False, fail_untyped=False)

    def instantiate_trainer(self, **kwargs):
        bench = Workbench(**{**self._get(self.config_init, "trainer", default={}), **kwargs})
        seed = self._get(self.config, "seed_everything", default=None)
        bench.seed = 0 if seed is None or isinstance(seed, bool) else int(seed)
        return bench

    def _run_subcommand(self, subcommand: str) -> None:
        if not self.instantiate_only:
            super()._run_subcommand(subcommand)

    def before_fit(self) -> None:
        run_dir = Path(self._get(self.config, "trainer")["run_dir"])
        run_dir.mkdir(parents=True, exist_ok=True)
        # the resolved fit config: `torchtraj fit --config run_dir/config.yaml` repeats the run
        text = self._parser("fit").dump(self.config["fit"], skip_none=False)
        atomic_write_bytes(RunDirectory(run_dir).config, text.encode())


def main(args=None) -> None:
    """The command line (the console script is :func:`torchtraj.console.main`, which applies the
    thread settings before torch loads)."""
    configure_threads()
    TorchTrajCLI(args=args)


if __name__ == "__main__":
    main()
