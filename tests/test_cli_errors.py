"""The CLI's edges: a torchtraj error is one line on stderr and exit status 2 (the traceback with
TORCHTRAJ_DEBUG=1), a missing path says so, every option has a help line, the old `trainer` name is
mapped to `run` with a FutureWarning in --print_config and in a run alike, and `evaluate --budget`
writes beside the default evaluation."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import yaml

from torchtraj.cli import TorchTrajCLI
from torchtraj.console import main
from torchtraj.errors import ConfigError, StoreError

ROOT = Path(__file__).resolve().parents[1]
SUBCOMMANDS = ["fit", "evaluate", "curve", "testset", "study", "report", "export", "forget_history", "robustness"]


def _error_line(capsys, args) -> str:
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("torchtraj: error: ")
    return err[0]


def test_a_missing_run_is_one_line_that_says_it_does_not_exist(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("TORCHTRAJ_DEBUG", raising=False)
    line = _error_line(capsys, ["evaluate", "--policy", str(tmp_path / "runs" / "nonexistent"),
                                "--testset", str(tmp_path), "--progress", "false"])
    assert "runs/nonexistent': does not exist" in line and "run directory" in line
    (tmp_path / "empty").mkdir()
    assert "is a folder without run.json" in _error_line(
        capsys, ["evaluate", "--policy", str(tmp_path / "empty"), "--testset", str(tmp_path)])


def test_torchtraj_debug_shows_the_traceback(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHTRAJ_DEBUG", "1")
    with pytest.raises(ConfigError, match="does not exist"):
        main(["evaluate", "--policy", str(tmp_path / "nonexistent"), "--testset", str(tmp_path)])
    from torchtraj.evaluation.testset import load_testset

    with pytest.raises(StoreError, match="does not exist"):
        load_testset(tmp_path / "nope")


def test_the_console_script_prints_one_line_and_exits_2(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "TORCHTRAJ_DEBUG"}
    done = subprocess.run([sys.executable, "-m", "torchtraj", "evaluate", "--policy", "runs/nonexistent",
                           "--testset", "data/nonexistent"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1
    assert lines[0].startswith("torchtraj: error: ConfigError: policy 'runs/nonexistent': does not exist")


def _parsers():
    cli = TorchTrajCLI(args=["fit", "--config", str(ROOT / "configs" / "double_integrator_gp.yaml")],
                       instantiate_only=True)
    return cli.subcommand_parsers


def test_every_option_of_every_subcommand_has_a_help_line():
    parsers = _parsers()
    for name in SUBCOMMANDS:
        missing = [a.option_strings[-1] for a in parsers[name]._actions
                   if a.option_strings and a.help != argparse.SUPPRESS and not (a.help or "").strip()]
        assert not missing, (name, missing)


def test_old_trainer_options_map_to_run_with_a_future_warning(tmp_path, capsys):
    base = str(ROOT / "configs" / "double_integrator_gp.yaml")
    with pytest.warns(FutureWarning, match="--run"):
        with pytest.raises(SystemExit):
            TorchTrajCLI(args=["fit", "--config", base, "--trainer.run_dir", "runs/old", "--print_config"])
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["run"]["run_dir"] == "runs/old" and "trainer" not in printed
    with pytest.warns(FutureWarning, match="--run"):
        cli = TorchTrajCLI(args=["fit", "--config", base, "--trainer.run_dir", "runs/old"], instantiate_only=True)
    assert cli.trainer.run_dir == Path("runs/old")
    for extra in ([], ["--print_config"]):  # an unknown key is refused the same way, naming run
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            with pytest.raises(SystemExit) as exc:
                TorchTrajCLI(args=["fit", "--config", base, "--trainer.max_epochs", "3", *extra])
        assert exc.value.code == 2
        assert "run.max_epochs" in capsys.readouterr().err


def test_budget_and_attempt_write_beside_the_default_evaluation():
    config = str(ROOT / "configs" / "evaluate" / "quickstart.yaml")

    def out_dir(*args):
        cli = TorchTrajCLI(args=["evaluate", "--config", config, *args], instantiate_only=True)
        return Path(cli.config["evaluate"]["out_dir"])

    assert out_dir() == Path("runs/quickstart/evaluation")
    assert out_dir("--budget", "10") == Path("runs/quickstart/evaluation_budget_10")
    assert out_dir("--attempt", "3") == Path("runs/quickstart/evaluation_attempt_3")
    assert out_dir("--budget", "10", "--out_dir", "elsewhere") == Path("elsewhere")
    assert out_dir("--out_dir=elsewhere", "--budget", "10") == Path("elsewhere")
