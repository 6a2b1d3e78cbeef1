"""`torchtraj --help` and every subcommand's help read correctly: torchtraj described, each
subcommand's description in full, only the options a subcommand uses, no Lightning Trainer."""

from __future__ import annotations

import inspect
import warnings
from pathlib import Path

import docstring_parser
import pytest

from torchtraj.cli import TorchTrajCLI, Workbench

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SUBCOMMANDS = ["fit", "evaluate", "curve", "testset", "study", "report", "robustness"]


def _help(capsys, *args) -> str:
    with pytest.raises(SystemExit) as exc:
        TorchTrajCLI(args=[*args, "--help"], run=True)
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())  # help text with the line breaks undone


def test_main_help_describes_torchtraj(capsys):
    text = _help(capsys)
    assert text.startswith("usage: torchtraj")
    assert "torchtraj: learn near-optimal state-feedback control policies from optimal trajectories." in text
    assert "Lightning Trainer" not in text
    for name in SUBCOMMANDS:  # each summary complete: one full sentence
        summary = docstring_parser.parse(inspect.getdoc(getattr(Workbench, name))).short_description
        assert summary.endswith(".") and summary in text, name


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_subcommand_help_in_full_without_ignored_options(capsys, name):
    text = _help(capsys, name)
    doc = docstring_parser.parse(inspect.getdoc(getattr(Workbench, name)))
    assert " ".join(doc.short_description.split()) in text
    assert doc.long_description and " ".join(doc.long_description.split()) in text
    assert "--trainer" not in text and "Lightning Trainer" not in text and "max_epochs" not in text.replace(
        "model.init_args", "")
    signature = inspect.signature(getattr(Workbench, name))
    own = [p for p in signature.parameters if p not in ("self", "model", "datamodule", "kwargs")]
    for param in own:
        assert f"--{param}" in text, param
    if name == "fit":
        for option in ("--run.run_dir", "--run.logger", "--model", "--validation", "--seed_everything"):
            assert option in text
    else:
        for option in ("--run.", "--model", "--seed_everything", "--datamodule"):
            assert option not in text, option


def test_every_documented_option_has_help(capsys):
    text = _help(capsys, "curve")
    for option, words in (("--budgets", "numbers of successful trajectories"), ("--rtol", "relative tolerance")):
        assert words in text.split(option, 2)[-1][:200], option


def test_old_trainer_section_still_loads_with_a_future_warning(tmp_path):
    old = tmp_path / "old.yaml"
    old.write_text("trainer:\n  run_dir: runs/old_name\n  progress: false\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cli = TorchTrajCLI(args=["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--config", str(old)],
                           instantiate_only=True)
    assert cli.trainer.run_dir == Path("runs/old_name") and cli.trainer.progress is False
    assert any(issubclass(w.category, FutureWarning) and "run:" in str(w.message) for w in caught)
    from torchtraj.experiment import load_fit_config

    with pytest.warns(FutureWarning, match="run:"):
        config = load_fit_config([CONFIGS / "double_integrator_gp.yaml", {"trainer": {"run_dir": "x"}}])
    assert config.run["run_dir"] == "x"
