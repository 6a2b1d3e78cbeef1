"""The CLI on public API only (issue 29, item 5): ``torchtraj/cli.py`` touches no private member of
LightningCLI or of its parser, no subcommand carries a dead ``model``/``datamodule`` parameter,
logging is configured by ``main`` (not by a constructor), and ``testset`` and ``evaluate`` go through
the composition root (:mod:`torchtraj.experiment`)."""

from __future__ import annotations

import ast
import inspect
import logging
from pathlib import Path

import pytest

import torchtraj.cli as cli
from torchtraj.cli import TorchTrajCLI, Workbench

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _private_members_of_lightning() -> set[str]:
    """The ``_``-prefixed members of LightningCLI and of its parser: methods and class attributes
    along their MROs, the attributes LightningCLI's module assigns or reads (``self._x``), and the
    attributes of a parser instance with subcommands."""
    import lightning.pytorch.cli as lightning_cli
    from jsonargparse import ArgumentParser

    names = set()
    for klass in (lightning_cli.LightningCLI, lightning_cli.LightningArgumentParser):
        for base in klass.__mro__:
            names |= {name for name in vars(base) if _private(name)}
    tree = ast.parse(Path(lightning_cli.__file__).read_text())
    names |= {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute) and _private(node.attr)}
    parser = lightning_cli.LightningArgumentParser()
    parser.add_subcommands().add_subcommand("x", ArgumentParser())
    names |= {name for name in vars(parser) if _private(name)}
    return names


def _attributes_used_by(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}


def test_cli_uses_no_private_member_of_lightning_cli_or_its_parser():
    lightning = _private_members_of_lightning()
    for name in ("_prepare_subcommand_parser", "_set_seed", "_run_subcommand", "_get", "_parser",
                 "_subcommand_parsers", "_subcommands_action"):
        assert name in lightning  # the check sees the members the CLI once used
    used = {name for name in _attributes_used_by(Path(cli.__file__)) if _private(name)}
    assert not used & lightning, sorted(used & lightning)
    assert issubclass(TorchTrajCLI, cli.LightningCLI)  # LightningCLI stays the entry point


def test_no_subcommand_carries_dead_parameters():
    for name in TorchTrajCLI.subcommands():
        parameters = set(inspect.signature(getattr(Workbench, name)).parameters)
        assert "datamodule" not in parameters, name
        assert ("model" in parameters) == (name == "fit"), name  # fit's model is the approximator it trains


def test_logging_is_configured_by_main_not_by_a_constructor():
    root = logging.getLogger()
    before = list(root.handlers), logging.getLogger("torchtraj").level
    Workbench(log_level="DEBUG")
    TorchTrajCLI(args=["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--run.log_level", "DEBUG"],
                 instantiate_only=True)
    assert (list(root.handlers), logging.getLogger("torchtraj").level) == before
    source = inspect.getsource(cli.main)
    assert "configure_logging(cli.trainer.log_level)" in source
    assert "basicConfig" not in inspect.getsource(Workbench) and "setLevel" not in inspect.getsource(Workbench)


def test_testset_and_evaluate_go_through_the_composition_root():
    for name, root in (("testset", "make_testset"), ("evaluate", "evaluate_run")):
        source = inspect.getsource(getattr(Workbench, name))
        assert f"from torchtraj.experiment import {root}" in source, name
    imports = {node.module for node in ast.walk(ast.parse(Path(cli.__file__).read_text()))
               if isinstance(node, ast.ImportFrom)}
    assert "torchtraj.ocp.testsets" not in imports and "torchtraj.evaluation" not in imports


def test_testset_takes_the_transcription_as_a_solver_or_flat_keys(tmp_path):
    from torchtraj.errors import ConfigError
    from torchtraj.experiment import make_testset
    from torchtraj.learning import HermiteSimpson, Radau
    from torchtraj.systems import DoubleIntegrator

    base = ["testset", "--config", str(CONFIGS / "testsets" / "double_integrator_tiny.yaml")]
    flat = TorchTrajCLI(args=base, instantiate_only=True).config_init["testset"]
    assert (flat["system"], flat["method"], flat["intervals"], flat["solver"]) == (
        "double_integrator", "hermite_simpson", 20, None)
    solver = TorchTrajCLI(args=["testset", "--system", "double_integrator", "--solver", "torchtraj.learning.Radau",
                                "--solver.init_args.intervals", "7"], instantiate_only=True).config_init["testset"]
    assert isinstance(solver["solver"], Radau) and solver["solver"].intervals == 7
    with pytest.raises(ConfigError, match="given twice"):
        make_testset(DoubleIntegrator(), tmp_path / "set", solver=HermiteSimpson(), intervals=8)
    assert not (tmp_path / "set").exists()


def test_a_store_made_in_python_resumes_from_the_command_line(tmp_path, capsys):
    """The same test set through experiment.make_testset and `torchtraj testset`: one provenance."""
    from torchtraj.experiment import make_testset
    from torchtraj.learning import HermiteSimpson

    out = tmp_path / "set"
    make_testset("double_integrator", out, n_per_group=1, solver=HermiteSimpson(intervals=20), executor="serial",
                 progress=False)
    before = (out / "manifest.json").read_text(), {p.name: p.stat().st_mtime_ns for p in out.glob("*.npz")}
    # another provenance would be a StoreError; the same one solves nothing again
    cli.main(["testset", "--config", str(CONFIGS / "testsets" / "double_integrator_tiny.yaml"), "--out", str(out)])
    assert ((out / "manifest.json").read_text(), {p.name: p.stat().st_mtime_ns for p in out.glob("*.npz")}) == before
    assert len(before[1]) == 6 and str(out) in capsys.readouterr().out


def test_seed_everything_belongs_to_fit(capsys):
    with pytest.raises(SystemExit) as exc:
        TorchTrajCLI(args=["--seed_everything", "3", "fit", "--config", str(CONFIGS / "double_integrator_gp.yaml")])
    assert exc.value.code == 2
    assert "--seed_everything goes after the subcommand" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        TorchTrajCLI(args=["--help"])
    assert "--seed_everything" not in capsys.readouterr().out  # the main parser's is LightningCLI's, kept False
